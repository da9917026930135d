"""Driver configuration: the robot's axes (names, units, limits, mapping) and the RSI link.

Everything the driver enforces lives here, in KUKA units (degrees for A1..A6, millimetres for
the linear unit E1), because that is what the controller's own configuration (AXISCORR limits,
machine data) is written in. The robot model's side of each axis (URDF joint name, radians or
metres, sign and offset) is described by the same record, so one table says it all.

The bundled robot's axis limits are not written here: ``kr120_r2700_axes`` converts those of
the robot cell the planner is handed (``robot/``: the robot TOML and its URDF), so the driver
refuses exactly what the planner would never command.

Both records are frozen :class:`~hrcc_server.config.ConfigModel` s: a wrong value is refused
when one is built, whether from code, the ``[driver]`` TOML section or a JSON file.
"""

from __future__ import annotations

import ipaddress
import math
from typing import Annotated, Any, Literal, Mapping, Optional, Sequence, Tuple

from hrcc.errors import HrccError
from pydantic import AfterValidator, ConfigDict, Field, create_model, model_validator

from ..config import LIST_OR_TUPLE, ConfigModel, parse_section
from ..robot import RSI_CYCLES_S as CYCLES_S
from ..robot import AxisLimit, RobotCell

Cycle = Literal["ipo_fast", "ipo"]
Override = Annotated[float, Field(gt=0.0, le=1.0)]  # share of every axis speed limit
KUKA_AXES = tuple(prefix + str(i) for prefix in "AE" for i in range(1, 7))


def _kuka_axis_name(name: str) -> str:
    if name not in KUKA_AXES:
        raise ValueError("expected A1..A6 or E1..E6, got {!r}".format(name))
    return name


KukaAxisName = Annotated[str, AfterValidator(_kuka_axis_name)]


class AxisConfig(ConfigModel):
    """One controller axis and the robot-model joint it drives.

    ``kuka = sign * model * scale + offset`` with ``scale`` = 180/pi for revolute joints
    (radians -> degrees) and 1000 for prismatic ones (metres -> millimetres).
    Limits are in KUKA units: degrees (mm) for positions, degrees (mm) per second for speed,
    degrees (mm) per second squared for acceleration, per second cubed for jerk.
    """

    model_config = ConfigDict(frozen=True)

    kuka_name: KukaAxisName  # "A1".."A6" (robot axes) or "E1".."E6" (external axes)
    joint_name: str  # the URDF joint it maps to
    prismatic: bool = False
    minimum: float = -math.inf
    maximum: float = math.inf
    max_speed: float = math.inf
    max_acceleration: float = math.inf
    max_jerk: float = math.inf
    correction_min: float = -math.inf  # must equal the AXISCORR limits on the controller
    correction_max: float = math.inf
    sign: float = 1.0
    offset: float = 0.0

    @property
    def external(self) -> bool:
        return self.kuka_name.startswith("E")

    @property
    def unit(self) -> str:
        return "mm" if self.prismatic else "deg"

    @property
    def scale(self) -> float:
        return 1000.0 if self.prismatic else 180.0 / math.pi


# A config file's axis entry changes only the keys it gives (of the default axis of its name).
AxisOverride = create_model(
    "AxisOverride",
    __base__=ConfigModel,
    kuka_name=(KukaAxisName, ...),
    **{name: (Optional[field.annotation], None)  # type: ignore[misc]
       for name, field in AxisConfig.model_fields.items() if name != "kuka_name"},
)


def _new_axes_name_their_joint(entries: list) -> list:
    known = {axis.kuka_name for axis in kr120_r2700_axes()}
    for entry in entries:
        if entry.kuka_name not in known and entry.joint_name is None:
            raise ValueError("expected joint_name for the new axis {}, got only {}".format(
                entry.kuka_name, ", ".join(sorted(entry.model_fields_set))))
    return entries


AxisOverrides = Annotated[list[AxisOverride], LIST_OR_TUPLE,  # type: ignore[valid-type]
                          AfterValidator(_new_axes_name_their_joint)]


def merge_axes(entries: Sequence[Any], defaults: Sequence[AxisConfig]) -> Tuple[AxisConfig, ...]:
    """Entries change the default axis of the same name; a new name adds an axis."""
    axes = {axis.kuka_name: axis for axis in defaults}
    for entry in entries:
        changes = entry.model_dump(exclude_unset=True)
        base = axes.get(entry.kuka_name)
        axes[entry.kuka_name] = AxisConfig.model_validate({**(base.__dict__ if base else {}),
                                                           **changes})
    return tuple(axes.values())


def _kuka_axis(limit: AxisLimit) -> AxisConfig:
    """One axis of the robot configuration in KUKA units (deg or mm), correction limits at its
    full span so AXISCORR never clamps a motion the axis range allows."""
    scale = 1000.0 if limit.prismatic else 180.0 / math.pi
    span = (limit.upper - limit.lower) * scale
    return AxisConfig(
        kuka_name=limit.rsi_axis,
        joint_name=limit.joint,
        prismatic=limit.prismatic,
        minimum=limit.lower * scale,
        maximum=limit.upper * scale,
        max_speed=limit.velocity * scale,
        max_acceleration=limit.acceleration * scale,
        max_jerk=limit.jerk * scale,
        correction_min=-span,
        correction_max=span,
    )


def kr120_r2700_axes(rail_length_mm: float = 4500.0) -> Tuple[AxisConfig, ...]:
    """The bundled KR 120 R2700-2 on a KL 4000 linear unit, E1 first, from the planner's robot
    configuration (URDF limits as in REFERENCE.md; the KL 4000's speed, acceleration and every
    jerk are that file's assumptions: set them from the data sheet and machine data).

    Tighten the correction limits both here and on the controller for a smaller work cell.
    """
    limits = RobotCell.load(rail_travel=rail_length_mm / 1000.0).axes
    return tuple(_kuka_axis(limit) for limit in sorted(limits, key=lambda a: a.rsi_axis[0] != "E"))


def ip_address(text: Optional[str]) -> Optional[str]:
    """An IP address as the socket reports a sender's (``10.0.0.5``, not a host name)."""
    if text is None:
        return None
    try:
        return str(ipaddress.ip_address(text))
    except ValueError:
        raise ValueError("expected the controller's IP address, e.g. 192.168.1.10, got "
                         "{!r}".format(text)) from None


class DriverConfig(ConfigModel):
    """Everything the RSI (and ADS) driver needs; defaults fit the bundled KR 120 R2700."""

    model_config = ConfigDict(frozen=True)

    axes: Annotated[Tuple[AxisConfig, ...], LIST_OR_TUPLE] = Field(
        default_factory=kr120_r2700_axes)
    host: str = "127.0.0.1"
    port: Annotated[int, Field(ge=0, le=65535)] = 0  # 0: ephemeral (tests, the simulated
    # robot); 59152 or 49152 on a cell
    # the KRC's IP: datagrams from any other address are ignored (counted in ``foreign``);
    # None: any sender (the simulated controller on loopback, field tools)
    controller_host: Annotated[Optional[str], AfterValidator(ip_address)] = None
    cycle: Cycle = "ipo_fast"
    sentype: str = "ImFree"  # must equal SENTYPE in the controller's Ethernet config XML
    override: Override = 1.0  # speed override applied to every axis speed limit
    start_tolerance_deg: float = 0.01
    start_tolerance_mm: float = 0.01
    comm_timeout_s: float = 0.5  # no datagram for this long while moving: fault
    new_session_gap_s: float = 0.05  # silence after <Stop>1</Stop> that marks a new RSI_ON
    # the controller's RSI Timeout (late packets before it ends RSI): it may still be in its
    # session after a silence shorter than this many cycles
    controller_timeout_packets: Annotated[int, Field(ge=1)] = 100
    settle_cycles: int = 5  # cycles the final correction is held before <Stop>1</Stop>
    stop_acceleration_fraction: float = 0.8  # share of each axis' acceleration a stop may use
    joint_state_rate_hz: float = 62.5
    connect_timeout_s: float = 10.0
    realtime_priority: Optional[int] = 80  # SCHED_FIFO priority for the RSI thread; None: off
    cpu: Optional[int] = None  # pin the RSI thread to this CPU; None: leave it to the OS
    switch_interval_s: Optional[float] = 0.0005  # GIL hand-over time; None: Python's default
    disable_gc_while_moving: bool = True

    @model_validator(mode="after")
    def _axis_names_once(self) -> "DriverConfig":
        names = [a.kuka_name for a in self.axes]
        if len(set(names)) != len(names):
            raise ValueError("axes: expected each axis once, got {}".format(names))
        return self

    @property
    def cycle_s(self) -> float:
        return CYCLES_S[self.cycle]

    @property
    def kuka_names(self) -> Tuple[str, ...]:
        return tuple(a.kuka_name for a in self.axes)

    @property
    def joint_names(self) -> Tuple[str, ...]:
        return tuple(a.joint_name for a in self.axes)

    def axis(self, kuka_name: str) -> AxisConfig:
        for axis in self.axes:
            if axis.kuka_name == kuka_name:
                return axis
        raise HrccError("no axis {!r} in the driver config".format(kuka_name))

    def start_tolerance(self, axis: AxisConfig) -> float:
        return self.start_tolerance_mm if axis.prismatic else self.start_tolerance_deg

    def with_changes(self, **changes: Any) -> "DriverConfig":
        """A copy with ``changes``, validated like the original."""
        return type(self).model_validate({**self.__dict__, **changes})

    def with_axis_order(self, kuka_names: Sequence[str]) -> "DriverConfig":
        """The same config restricted to (and ordered as) ``kuka_names``."""
        return self.with_changes(axes=tuple(self.axis(n) for n in kuka_names))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], where: str = "driver config") -> "DriverConfig":
        """Build from JSON-like data; ``axes`` entries override the defaults per axis."""
        given = parse_section(_DriverFile, data, where)
        return cls.model_validate({**given.__dict__,
                                   "axes": merge_axes(given.axes, kr120_r2700_axes())})


class _DriverFile(DriverConfig):
    """A driver file as written: its ``axes`` are per-axis changes to the defaults."""

    axes: AxisOverrides = []  # type: ignore[valid-type,assignment]


def _guard_fields() -> dict[str, Any]:
    from dataclasses import fields

    from .guarded import GuardLimits

    types = {"float": float, "int": int}
    return {f.name: (types[f.type] if isinstance(f.type, str) else f.type, f.default)
            for f in fields(GuardLimits)}


class _GuardChecks(ConfigModel):
    """The figures' own checks (``GuardLimits``), each broken one named in the message."""

    @model_validator(mode="after")
    def _safe(self) -> "_GuardChecks":
        self.limits()  # raises ValueError naming every figure out of its safe range
        return self

    def limits(self) -> Any:
        """The ``drivers.guarded.GuardLimits`` these values are."""
        from .guarded import GuardLimits

        return GuardLimits(**self.model_dump())


GuardConfig = create_model("GuardConfig", __base__=_GuardChecks, **_guard_fields())
"""The ``[guard]`` section: the guarded place's limits (``drivers.guarded.GuardLimits``), each
key one of its fields with the same safe default; docs/configuration.md lists them."""
