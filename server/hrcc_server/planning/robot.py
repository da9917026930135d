"""The robot: a URDF plus a TOML config, loaded into pinocchio (kinematics) and coal (geometry).

``RobotModel.load()`` gives the KUKA KR 120 R2700-2 on a 4.5 m linear unit with the paper's
gripper (docs/robot.md). Everything robot-specific comes from the two files, so another robot is
another URDF and config, not new code. Units: metres and radians; poses are 4x4 numpy arrays in
the world (BIM) frame.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple

import coal
import numpy as np
import pinocchio as pin
from hrcc.errors import HrccError
from hrcc.frames import as_rigid

from ..collision import se3
from ..robot import DEFAULT_CONFIG, ROBOTS_DIR, RobotCell, RobotConfigError

__all__ = ["DEFAULT_CONFIG", "ROBOTS_DIR", "JointLimits", "RobotConfigError", "RobotModel"]


def rpy_matrix(xyz: Sequence[float], rpy: Sequence[float]) -> np.ndarray:
    """4x4 from a URDF-style translation and roll-pitch-yaw (fixed axes x, y, z)."""
    out = np.eye(4)
    out[:3, :3] = pin.rpy.rpyToMatrix(*[float(v) for v in rpy])
    out[:3, 3] = [float(v) for v in xyz]
    return out


@dataclass(frozen=True)
class JointLimits:
    lower: np.ndarray
    upper: np.ndarray
    max_velocity: np.ndarray
    max_acceleration: np.ndarray
    max_jerk: np.ndarray


class RobotModel:
    """Kinematics and collision geometry of one robot cell (arm, linear unit, tool)."""

    def __init__(self, cell: RobotCell, tcp: Optional[np.ndarray] = None) -> None:
        self.cell = cell
        self.config_path = cell.path
        urdf = cell.urdf_path
        try:
            self.model, self.collision_model, _ = pin.buildModelsFromUrdf(str(urdf))
        except (RuntimeError, ValueError) as exc:
            raise RobotConfigError(f"{urdf}: not a usable URDF ({exc})") from None
        self.name: str = cell.robot.name or urdf.stem
        self._thread_data = threading.local()
        self.joint_names: List[str] = list(cell.joint_names)
        actual = [self.model.names[i] for i in range(1, self.model.njoints)]
        if actual != self.joint_names:
            raise RobotConfigError(
                f"robot config {cell.path}: [joints] names: {self.joint_names} differ from "
                f"the URDF's movable joints {actual}"
            )
        self.rsi_axis: Dict[str, str] = dict(cell.joints.rsi_axis)
        self.frame_ids = {
            role: self._frame_id(getattr(cell.robot, f"{role}_frame"), f"{role}_frame")
            for role in ("flange", "tool0", "tcp", "arm_base")
        }
        if cell.robot.camera_frame:
            self.frame_ids["camera"] = self._frame_id(cell.robot.camera_frame, "camera_frame")
        self.limits = self._limits()
        tool = cell.tool
        self.tool_links: Tuple[str, ...] = tuple(tool.links)
        self.grasp_links: Tuple[str, ...] = tuple(tool.grasp_links)
        self.gripper_dwell = tool.gripper_dwell
        self.tcp_speed_cap = cell.speed.tcp_speed_cap
        default_tcp = rpy_matrix(tool.tcp_xyz, tool.tcp_rpy)
        self.set_tcp(default_tcp if tcp is None else tcp)
        self._prepare_geometry()
        self.reach = self._reach()

    # -- loading -----------------------------------------------------------------------------

    @classmethod
    def load(
        cls,
        config_path: Optional[Path | str] = None,
        rail_travel: Optional[float] = None,
        tcp: Optional[np.ndarray] = None,
    ) -> "RobotModel":
        """Load a robot config (default: the KR 120 cell); optionally change travel or TCP."""
        return cls(RobotCell.load(config_path, rail_travel), tcp=tcp)

    def _frame_id(self, name: str, key: str = "") -> int:
        """The frame's id; ``key``: the [robot] key that names it (for the message)."""
        if not self.model.existFrame(name):
            where = f"robot config {self.config_path}: [robot] {key}: " if key else ""
            raise RobotConfigError(f"{where}frame {name!r} is not in the URDF")
        return self.model.getFrameId(name)

    def _limits(self) -> JointLimits:
        """The cell's limits (the driver enforces the same), the rail's travel also set on the
        pinocchio model."""
        axes = self.cell.axes
        self.rail_index: Optional[int] = self.cell.rail_index
        if self.rail_index is not None:
            self.model.lowerPositionLimit[self.rail_index] = axes[self.rail_index].lower
            self.model.upperPositionLimit[self.rail_index] = axes[self.rail_index].upper

        def column(field: str) -> np.ndarray:
            return np.array([getattr(axis, field) for axis in axes], dtype=float)

        return JointLimits(column("lower"), column("upper"), column("velocity"),
                           column("acceleration"), column("jerk"))

    @property
    def rail_travel(self) -> float:
        return float(self.limits.upper[self.rail_index]) if self.rail_index is not None else 0.0

    def _prepare_geometry(self) -> None:
        """Pad the primitives, size the rail bed to the travel, list the self-collision pairs."""
        collision = self.cell.collision
        padding = collision.padding
        tool_padding = padding if collision.tool_padding is None else collision.tool_padding
        rail = self.cell.rail
        bed = rail.bed_geometry if rail is not None else None
        self.link_of_geometry: List[str] = []
        for geom in self.collision_model.geometryObjects:
            link = self.model.frames[geom.parentFrame].name
            self.link_of_geometry.append(link)
            if bed and geom.name == bed:
                self._resize_rail_bed(geom, rail.bed_overhang)  # type: ignore[union-attr]
            pad = tool_padding if link in self.tool_links else padding
            geom.geometry = _inflated(geom.geometry, pad, geom.name)
        disabled = {frozenset(pair) for pair in collision.disabled_pairs}
        self.self_pairs: List[Tuple[int, int]] = []
        geoms = self.collision_model.geometryObjects
        for i in range(len(geoms)):
            for j in range(i + 1, len(geoms)):
                ji, jj = geoms[i].parentJoint, geoms[j].parentJoint
                links = frozenset((self.link_of_geometry[i], self.link_of_geometry[j]))
                if abs(ji - jj) >= 2 and links not in disabled:
                    self.self_pairs.append((i, j))

    def _resize_rail_bed(self, geom, overhang: float) -> None:
        shape = geom.geometry
        if not isinstance(shape, coal.Box):
            raise RobotConfigError(f"{self.config_path}: rail bed {geom.name} must be a box")
        half = shape.halfSide.copy()
        half[0] = self.rail_travel / 2 + overhang
        geom.geometry = coal.Box(*(2 * half))
        placement = geom.placement.copy()
        placement.translation = np.array([self.rail_travel / 2, *placement.translation[1:]])
        geom.placement = placement

    def _reach(self) -> "ReachModel":
        """Shoulder circle and an upper bound of the arm's reach, from the zero pose."""
        q = self.neutral()
        pin.framesForwardKinematics(self.model, self.data, q)
        joints = [self.data.oMi[i].translation.copy() for i in range(1, self.model.njoints)]
        tcp = self.data.oMf[self.frame_ids["tcp"]].translation
        arm_base = self.data.oMf[self.frame_ids["arm_base"]].translation
        shoulder_index = 2 if self.rail_index is not None else 1  # the joint after A1
        shoulder = joints[shoulder_index]
        chain = joints[shoulder_index:] + [tcp]
        length = sum(float(np.linalg.norm(b - a)) for a, b in zip(chain, chain[1:]))
        radial = float(np.hypot(*(shoulder - arm_base)[:2]))
        return ReachModel(
            shoulder_height=float(shoulder[2]), shoulder_radius=radial, length=length,
            rail_travel=self.rail_travel,
        )

    # -- kinematics --------------------------------------------------------------------------

    @property
    def nq(self) -> int:
        return self.model.nq

    def neutral(self) -> np.ndarray:
        """Every joint at 0, clipped into its limits (A2's range excludes 0)."""
        return np.clip(np.zeros(self.nq), self.limits.lower, self.limits.upper)

    def home(self, rail: float = 0.0) -> np.ndarray:
        """KUKA's usual home: A2 -90 deg, A3 +90 deg, the rest 0."""
        q = np.zeros(self.nq)
        offset = 0 if self.rail_index is None else 1
        if self.rail_index is not None:
            q[self.rail_index] = rail
        q[offset + 1], q[offset + 2] = -math.pi / 2, math.pi / 2
        return q

    def set_tcp(self, tool0_T_tcp: np.ndarray) -> None:
        """Move the TCP (given in the tool0 frame: z out of the flange)."""
        matrix = as_rigid(tool0_T_tcp, "TCP (in the tool0 frame)", HrccError)
        self.tool0_T_tcp = matrix
        frame = self.model.frames[self.frame_ids["tcp"]]
        tool0 = self.model.frames[self.frame_ids["tool0"]]
        # Frame placements are relative to the parent joint, which tcp and tool0 share.
        frame.placement = tool0.placement * se3(matrix)
        self.model.frames[self.frame_ids["tcp"]] = frame
        self._thread_data = threading.local()  # every thread's Data afresh

    def check_q(self, q: Sequence[float], context: str = "joint state") -> np.ndarray:
        """``q`` as an array of nq finite numbers, else an HrccError naming what is wrong."""
        arr = np.asarray(q, dtype=float).reshape(-1)
        if arr.shape != (self.nq,):
            raise HrccError(f"{context}: expected {self.nq} joint values {self.joint_names}, "
                            f"got {arr.size}")
        if not np.all(np.isfinite(arr)):
            raise HrccError(f"{context}: non-finite joint value in {arr.tolist()}")
        return arr

    def limit_violation(self, q: np.ndarray, tolerance: float = 1e-9) -> Optional[str]:
        """A message naming the first joint outside its limits, or None."""
        for i, name in enumerate(self.joint_names):
            lo, hi = self.limits.lower[i], self.limits.upper[i]
            if q[i] < lo - tolerance or q[i] > hi + tolerance:
                unit = "m" if i == self.rail_index else "rad"
                return f"{name} = {q[i]:.4f} {unit} outside [{lo:.4f}, {hi:.4f}]"
        return None

    def within_limits(self, q: np.ndarray, tolerance: float = 1e-9) -> bool:
        lower, upper = self.limits.lower - tolerance, self.limits.upper + tolerance
        return bool(np.all(q >= lower) and np.all(q <= upper))

    @property
    def data(self) -> pin.Data:
        """This thread's pinocchio Data. Kinematics writes poses into it that a second call
        reads back, so threads sharing one (the planner's, the served physics' feed, the
        MoveIt façade's) could read each other's poses."""
        data = getattr(self._thread_data, "data", None)
        if data is None:
            data = self._thread_data.data = self.model.createData()
        return data

    def frame_pose(self, q: Sequence[float], frame: str = "tcp") -> np.ndarray:
        """World pose (4x4) of a frame: "tcp", "flange", "tool0", "arm_base", "camera" or a URDF
        frame name."""
        fid = self.frame_ids.get(frame)
        if fid is None:
            fid = self._frame_id(frame)
        data = self.data
        pin.framesForwardKinematics(self.model, data, np.asarray(q, dtype=float))
        return data.oMf[fid].homogeneous.copy()

    def fk(self, q: Sequence[float]) -> np.ndarray:
        """World pose of the TCP."""
        return self.frame_pose(q, "tcp")

    def base_T_flange(self, q: Sequence[float]) -> np.ndarray:
        """World (BIM, = robot base on the rail's start) pose of the KUKA flange frame; the
        pose hand-eye calibration pairs with camera observations."""
        return self.frame_pose(q, "flange")

    def jacobian(self, q: Sequence[float], frame: str = "tcp") -> np.ndarray:
        """6 x nq Jacobian of ``frame`` (linear rows first), expressed in world axes at the
        frame's origin."""
        fid = self.frame_ids.get(frame)
        if fid is None:
            fid = self._frame_id(frame)
        q = np.asarray(q, dtype=float)
        return pin.computeFrameJacobian(
            self.model, self.data, q, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )

    def tcp_positions(self, qs: np.ndarray) -> np.ndarray:
        """TCP positions (N, 3) of N configurations."""
        fid = self.frame_ids["tcp"]
        out, data = np.empty((len(qs), 3)), self.data
        for k, q in enumerate(qs):  # the joints' placements, then the one frame (not all)
            pin.forwardKinematics(self.model, data, q)
            out[k] = pin.updateFramePlacement(self.model, data, fid).translation
        return out

    def __repr__(self) -> str:
        return f"RobotModel({self.name!r}, joints={self.joint_names}, travel={self.rail_travel})"


@dataclass(frozen=True)
class ReachModel:
    """Where the shoulder (A2) can be and how far the arm can stretch from it."""

    shoulder_height: float
    shoulder_radius: float
    length: float
    rail_travel: float

    def excess(self, point: np.ndarray) -> Tuple[float, float]:
        """(distance from the nearest possible shoulder position, how far beyond reach)."""
        x = float(np.clip(point[0], 0.0, self.rail_travel))
        horizontal = float(np.hypot(point[0] - x, point[1]))
        horizontal = max(horizontal - self.shoulder_radius, 0.0)
        distance = float(np.hypot(horizontal, point[2] - self.shoulder_height))
        return distance, distance - self.length


def _inflated(shape, padding: float, name: str):
    if padding <= 0:
        return shape
    if isinstance(shape, coal.Box):
        return coal.Box(*(2 * (shape.halfSide + padding)))
    if isinstance(shape, coal.Cylinder):
        return coal.Cylinder(shape.radius + padding, 2 * (shape.halfLength + padding))
    if isinstance(shape, coal.Sphere):
        return coal.Sphere(shape.radius + padding)
    if isinstance(shape, coal.Capsule):
        return coal.Capsule(shape.radius + padding, 2 * shape.halfLength)
    raise RobotConfigError(f"collision geometry {name}: only boxes, cylinders, spheres and "
                           "capsules can be padded; use primitives for robot links")
