"""The robot cell, read and validated once: the robot TOML (``planning/robots/``) and its URDF.

A :class:`RobotCell` is what planning, timing, the drivers, the simulated site and the
URDF/SRDF writer are handed: the joints in planning order with their limits, the frames
(flange, tool0, TCP, camera mount), the tool, the collision settings and the RSI cycle. The
TOML is checked section by section with the server configuration's pydantic rules
(``hrcc_server.config``), so a bad robot file gets the same located message as a bad server
file — ``robot config FILE: [joints] max_jerk: expected 7 items, got …`` — exit code 2.

Only the standard library, numpy and pydantic: the RSI driver imports this without pinocchio.
Model units: rad, rad/s, rad/s^2, rad/s^3 (m for the rail).
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Annotated, Dict, Optional, Tuple

from hrcc.errors import HrccError
from pydantic import Field

from ..config import LIST_OR_TUPLE, ConfigError, ConfigModel, load_config, report

ROBOTS_DIR = Path(__file__).parents[1] / "planning" / "robots"
DEFAULT_CONFIG = ROBOTS_DIR / "kr120_r2700_2_kl4000.toml"

RSI_CYCLES_S = {"ipo_fast": 0.004, "ipo": 0.012}
"""RSI sensor cycle per mode: ``#IPO_FAST`` (4 ms) and ``#IPO`` (12 ms)."""
CYCLE_S = RSI_CYCLES_S["ipo_fast"]
"""The interpolation cycle every trajectory is sampled and streamed at (``#IPO_FAST``)."""

Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Name = Annotated[str, Field(min_length=1)]
Triple = Annotated[list[float], LIST_OR_TUPLE, Field(min_length=3, max_length=3)]


class RobotConfigError(ConfigError):
    """The robot's TOML or URDF cannot be used; the message names the file, table and key."""


class RobotSection(ConfigModel):
    name: str = ""
    urdf: Name  # next to the TOML
    flange_frame: Name  # KUKA flange: what RIst reports with no tool
    tool0_frame: Name  # ROS-Industrial tool0: the TCP is given in it
    tcp_frame: Name
    camera_frame: Optional[Name] = None  # the nominal camera mount (hand-eye gives the real one)
    arm_base_frame: Name


class JointsSection(ConfigModel):
    names: Annotated[list[Name], LIST_OR_TUPLE, Field(min_length=1)]  # the planning order
    max_acceleration: Annotated[list[Positive], LIST_OR_TUPLE]
    max_jerk: Annotated[list[Positive], LIST_OR_TUPLE]
    rsi_axis: Dict[str, Name] = Field(default_factory=dict)  # joint -> KUKA axis ("A1", "E1")


class RailSection(ConfigModel):
    joint: Name
    travel: Positive  # m
    max_velocity: Optional[Positive] = None  # m/s; none: the URDF's
    bed_geometry: Optional[Name] = None
    bed_overhang: NonNegative = 0.5


class ToolSection(ConfigModel):
    name: str = ""
    tcp_xyz: Triple = Field(default_factory=lambda: [0.0, 0.0, 0.0])  # in tool0
    tcp_rpy: Triple = Field(default_factory=lambda: [0.0, 0.0, 0.0])
    links: Annotated[list[Name], LIST_OR_TUPLE] = Field(default_factory=list)
    grasp_links: Annotated[list[Name], LIST_OR_TUPLE] = Field(default_factory=list)
    gripper_dwell: NonNegative = 0.5  # s


class CollisionSection(ConfigModel):
    padding: NonNegative = 0.0
    tool_padding: Optional[NonNegative] = None  # none: padding
    disabled_pairs: Annotated[list[Annotated[list[Name], LIST_OR_TUPLE, Field(
        min_length=2, max_length=2)]], LIST_OR_TUPLE] = Field(default_factory=list)


class SpeedSection(ConfigModel):
    tcp_speed_cap: Positive = 0.25  # m/s


SECTIONS = {"robot": RobotSection, "joints": JointsSection, "rail": RailSection,
            "tool": ToolSection, "collision": CollisionSection, "speed": SpeedSection}


@dataclass(frozen=True)
class AxisLimit:
    """One joint's limits in model units, and the controller axis it is."""

    joint: str
    rsi_axis: str  # KUKA axis name ("A1", "E1"); "" when the config names none
    prismatic: bool
    lower: float
    upper: float
    velocity: float
    acceleration: float
    jerk: float


class RobotCell(ConfigModel):
    """One robot cell, validated: build it with :meth:`load`."""

    model_config = {"frozen": True, "arbitrary_types_allowed": True}

    path: Path  # the robot TOML
    robot: RobotSection
    joints: JointsSection
    rail: Optional[RailSection]
    tool: ToolSection
    collision: CollisionSection
    speed: SpeedSection
    axes: Tuple[AxisLimit, ...]  # in planning order, rail travel applied

    @classmethod
    def load(cls, path: Optional[Path | str] = None,
             rail_travel: Optional[float] = None) -> RobotCell:
        """The cell of the robot TOML at ``path`` (default: the bundled KR 120 cell)."""
        return _load(Path(path) if path else DEFAULT_CONFIG, rail_travel)

    @property
    def joint_names(self) -> Tuple[str, ...]:
        return tuple(self.joints.names)

    @property
    def urdf_path(self) -> Path:
        return self.path.with_name(self.robot.urdf)

    @property
    def cycle_s(self) -> float:
        return CYCLE_S

    @property
    def rail_index(self) -> Optional[int]:
        return self.joint_names.index(self.rail.joint) if self.rail else None

    @property
    def rail_travel(self) -> float:
        index = self.rail_index
        return self.axes[index].upper if index is not None else 0.0


@lru_cache(maxsize=1)
def default_cell() -> RobotCell:
    """The bundled KR 120 cell, read once (a file given by path is read at each load: it may
    have been edited)."""
    return _load(DEFAULT_CONFIG, None)


def _load(path: Path, rail_travel: Optional[float]) -> RobotCell:
    where = f"robot config {path}"
    try:
        raw = load_config(SECTIONS, path, what="robot config", optional=("rail",))
    except HrccError as exc:  # unreadable, not TOML, or a section's values
        raise RobotConfigError(str(exc)) from None
    joints: JointsSection = raw["joints"]
    lines = _cross_checks(joints, raw["rail"], raw["tool"])
    if lines:
        raise RobotConfigError(str(report(where, lines)))
    urdf = path.with_name(raw["robot"].urdf)
    axes = _axes(joints, raw["rail"], _urdf_joints(urdf, where), urdf, where, rail_travel)
    return RobotCell(path=path, axes=axes, **raw)


def _cross_checks(joints: JointsSection, rail: Optional[RailSection],
                  tool: ToolSection) -> list[str]:
    """What one table says about another's names."""
    names, lines = joints.names, []
    if len(set(names)) != len(names):
        lines.append(f"[joints] names: expected each joint once, got {names}")
    for key in ("max_acceleration", "max_jerk"):
        if len(getattr(joints, key)) != len(names):
            lines.append(f"[joints] {key}: expected {len(names)} values (one per joint in "
                         f"names), got {len(getattr(joints, key))}")
    unknown = sorted(set(joints.rsi_axis) - set(names))
    if unknown:
        lines.append(f"[joints.rsi_axis] {', '.join(unknown)}: not in [joints] names")
    if rail is not None and rail.joint not in names:
        lines.append(f"[rail] joint: {rail.joint!r} is not in [joints] names")
    stray = sorted(set(tool.grasp_links) - set(tool.links))
    if stray:
        lines.append(f"[tool] grasp_links: {', '.join(stray)} not in [tool] links")
    return lines


def _axes(joints: JointsSection, rail: Optional[RailSection],
          described: Dict[str, Tuple[bool, float, float, float]], urdf: Path, where: str,
          rail_travel: Optional[float]) -> Tuple[AxisLimit, ...]:
    missing = [n for n in joints.names if n not in described]
    if missing:
        raise RobotConfigError(f"{where}: [joints] names: {missing} are not movable joints "
                               f"of {urdf.name}")
    out = []
    for i, name in enumerate(joints.names):
        prismatic, lower, upper, velocity = described[name]
        if rail is not None and name == rail.joint:
            travel = float(rail.travel if rail_travel is None else rail_travel)
            if not math.isfinite(travel) or travel <= 0:
                raise HrccError(f"rail travel must be a positive length in metres, got {travel}")
            lower, upper = 0.0, travel
            velocity = rail.max_velocity if rail.max_velocity is not None else velocity
        out.append(AxisLimit(name, joints.rsi_axis.get(name, ""), prismatic, lower, upper,
                             velocity, joints.max_acceleration[i], joints.max_jerk[i]))
    return tuple(out)


def _urdf_joints(urdf: Path, where: str) -> Dict[str, Tuple[bool, float, float, float]]:
    """name -> (prismatic, lower, upper, velocity) of every movable joint."""
    if not urdf.is_file():
        raise RobotConfigError(f"{where}: [robot] urdf: {urdf.name} not found next to it")
    try:
        root = ElementTree.parse(urdf).getroot()
    except ElementTree.ParseError as exc:
        raise RobotConfigError(f"{urdf}: not a usable URDF ({exc})") from None
    joints = {}
    for joint in root.iter("joint"):
        kind = joint.get("type")
        if kind not in ("revolute", "prismatic"):
            continue
        limit = joint.find("limit")
        if limit is None:
            raise RobotConfigError(f"{urdf}: joint {joint.get('name')} has no <limit>")
        try:
            values = [float(limit.get(key, "nan")) for key in ("lower", "upper", "velocity")]
        except ValueError:
            raise RobotConfigError(f"{urdf}: joint {joint.get('name')}: a <limit> value is "
                                   "not a number") from None
        joints[str(joint.get("name"))] = (kind == "prismatic", *values)
    return joints

