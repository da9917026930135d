"""The guarded, orientation-compliant place: the robot side of KUKA's "pressing with
orientation compensation", run once per RSI cycle on the force/torque values the controller
sends in the ``<FT>`` element of its ``<Rob>`` datagram (``rsi_protocol``; docs/kuka-rsi.md).

The plan's place ends :meth:`GuardLimits.standoff` short of the believed face (at least 3 σ
of the face's uncertainty along its normal). From there :class:`GuardedPlace`, cycle by cycle:

1. **tare check** (``tare_cycles``, standing): the sensor must read near zero in free air
   (the controller compensates the load's weight) and must be alive (a reading that never
   changes is a dead channel): else :data:`SENSOR_BIAS` or :data:`SENSOR_DEAD`;
2. **approach** along the normal at ``speed_m_s`` (at most 10 mm/s) until the pressing force
   passes ``contact_n``; past ``distance`` (the standoff and as far again beyond the believed
   face) without contact it stops with :data:`NO_CONTACT` — it never pushes on;
3. **press**: an admittance (the scheme of KUKA.ForceTorqueControl's pressing and of
   ros2_control's admittance controller, here as a per-cycle position offset on the RSI
   correction): along the normal the TCP moves a share (``loop_gain``) of the force error
   over the contact's stiffness each cycle toward ``force_n``; sideways it yields to the
   force (set 0 N, within ``max_lateral_m``); about the in-plane axes it yields to the torque
   by rotations about the TCP (set 0 N m, within ``max_rotation_rad``): the panel turns flat
   onto the frame. **Stiffness-aware**: both stiffnesses are measured as it goes (the force's
   change over the motion's, remembered for a while) and the speed is limited so that the
   latency lets through at most ``overshoot_n`` (``overshoot_nm``): a board pivoting on an
   edge or drawn on by the magnets moves at up to ``press_speed_m_s``, one meeting its last
   patches (~10x stiffer) at a few hundredths of a mm/s, without the magnets' snap; an
   excess beyond the window is backed off at ``relief_gain``. Held within ``window_n`` and
   ``torque_window_nm`` for ``hold_cycles`` it is **seated**: the caller releases it. Not
   within ``settle_s``: :data:`NOT_SETTLED`;
4. at any time a force beyond ``max_force_n`` pressing the item on, or ``max_lateral_n``
   sideways (an edge's friction), for ``over_cycles`` stops it with :data:`OVER_FORCE`. The
   frame's magnets pull the item on as it nears them (hundreds of N in contact): that pull is
   no harm and no contact, so it is not limited.

Every fault stops the robot where it stands (the command is held). The loop needs nothing but
each cycle's datagram, so it runs where the datagrams are answered (the RSI loop): a force
loop that waited on a round trip through the workflow (~120 ms) would press the panel on for
30 cycles before it heard of the contact.

Robot side: no import of the physics (a test checks it).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Deque, List, Optional, Protocol, Sequence, Tuple

import numpy as np

from ..robot import CYCLE_S

if TYPE_CHECKING:
    from .rsi_protocol import RobPacket

NO_CONTACT = "guard_no_contact"
OVER_FORCE = "guard_over_force"
NO_SENSOR = "guard_no_sensor"
SENSOR_BIAS = "guard_sensor_bias"
SENSOR_DEAD = "guard_sensor_dead"
NOT_SETTLED = "guard_not_settled"
FAULTS = (NO_CONTACT, OVER_FORCE, NO_SENSOR, SENSOR_BIAS, SENSOR_DEAD, NOT_SETTLED)
"""The guarded place's named faults (an execution's ``kind``)."""

TARING, APPROACHING, PRESSING, SEATED, FAULTED = (
    "taring", "approaching", "pressing", "seated", "faulted")
MAX_SPEED = 0.010  # m/s: the approach's ceiling (issue 21)
FORCE_RANGE = (20.0, 50.0)  # N: where the set force may be


class Kinematics(Protocol):
    """What the guard needs of the robot model (``planning.robot.RobotModel``)."""

    rail_index: Optional[int]

    def fk(self, q: Sequence[float]) -> np.ndarray: ...

    def jacobian(self, q: Sequence[float], frame: str = "tcp") -> np.ndarray: ...


@dataclass(frozen=True)
class GuardLimits:
    """The guarded place's limits (``[guard]`` of the server's TOML); safe defaults."""

    sigma_m: float = 0.004  # σ of the face along its normal, used when perception gives none
    # and as its floor (a detection's covariance leaves out hand-eye and robot errors)
    sigmas: float = 3.0  # the place starts this many σ short of the believed face
    max_standoff_m: float = 0.025
    speed_m_s: float = 0.008
    # The frame's magnets pull the item on as it nears them: past near_n of pull the face is
    # a millimetre or so away, and the approach slows to seat_speed_m_s.
    near_n: float = 150.0
    seat_speed_m_s: float = 0.001
    contact_n: float = 4.0  # the pressing force rising this far above its least: contact
    force_n: float = 30.0  # the set force
    window_n: float = 6.0  # held within force_n ± window_n
    max_force_n: float = 80.0  # pressing on beyond it: OVER_FORCE (the frame takes 100 N)
    max_lateral_n: float = 60.0  # sideways beyond it (an edge's friction): OVER_FORCE
    over_cycles: int = 5  # for this many cycles in a row (20 ms: not the seating's knock)
    # The force loop (an admittance, as KUKA.ForceTorqueControl's and ros2_control's): each
    # cycle the TCP moves by loop_gain of the force error over the contact's stiffness, so
    # the loop closes that share of the error a cycle (stable with a cycle or two of latency
    # below ~0.5). Stiffness-aware: the stiffness is measured as it goes (the pressing
    # force's change over the travel's, the last estimate_cycles), at least
    # contact_stiffness_n_per_m, and the speed is limited so that what the latency lets
    # through (response_s at that stiffness) stays within overshoot_n: a board at an edge
    # or pulled on by the magnets (~3e6 N/m or less in the physics) goes at press_speed_m_s,
    # one meeting its last patches (~2.5e7 N/m) at ~0.07 mm/s, so it meets them without
    # the snap. The sideways yield and the turn slow by the same share.
    contact_stiffness_n_per_m: float = 3e6
    loop_gain: float = 0.15
    relief_gain: float = 0.5  # backing off an excess (a knock) takes half of it a cycle
    press_speed_m_s: float = 0.001
    overshoot_n: float = 20.0
    response_s: float = 0.012  # the sensor's cycle, the filter's and the command's
    estimate_cycles: int = 4
    estimate_m: float = 1e-6  # the least travel (turn) across them that measures a stiffness
    estimate_rad: float = 1e-6
    stiffness_decay: float = 0.99  # a cycle: a stiff contact met is remembered ~0.4 s
    # Sideways the TCP yields to the force (set 0 N: an edge's friction or a neighbour's
    # edge pushes it aside instead of building up), at most lateral_speed_m_s and
    # max_lateral_m from the plan's line in all.
    lateral_stiffness_n_per_m: float = 5e7
    lateral_speed_m_s: float = 0.0005
    max_lateral_m: float = 0.002
    # The in-plane torques are zeroed the same way about the TCP: loop_gain of the torque
    # over the rotational stiffness a cycle, at most turn_speed_rad_s (the board's far edge
    # then closes at ~1 mm/s) and max_rotation_rad in all.
    rotational_stiffness_nm_per_rad: float = 1e5
    turn_speed_rad_s: float = 0.002
    overshoot_nm: float = 5.0  # the turn's speed limit as the force's (overshoot_n)
    max_rotation_rad: float = 0.017  # orientation corrections within ±1°
    torque_window_nm: float = 0.6  # in-plane torques within ± this count as zeroed
    filter_cycles: float = 1.5  # the wrench is low-passed over about this many cycles
    hold_cycles: int = 50  # cycles within both windows before the release (0.2 s)
    settle_s: float = 10.0  # from contact to seated at most
    tare_cycles: int = 25  # free-air readings checked before moving (0.1 s)
    tare_limit_n: float = 25.0  # a free-air force beyond it: SENSOR_BIAS
    retract_speed_m_s: float = 0.02  # back to the place's start after the release

    def __post_init__(self) -> None:
        problems = []
        if not 0.0 < self.speed_m_s <= MAX_SPEED:
            problems.append(f"speed_m_s = {self.speed_m_s} (0 < speed <= {MAX_SPEED})")
        if not FORCE_RANGE[0] <= self.force_n <= FORCE_RANGE[1]:
            problems.append(f"force_n = {self.force_n} (between {FORCE_RANGE[0]:.0f} and "
                            f"{FORCE_RANGE[1]:.0f} N)")
        if not self.contact_n < self.force_n - self.window_n:
            problems.append(f"contact_n = {self.contact_n} (below force_n - window_n)")
        if not self.force_n + self.window_n < self.max_force_n <= 100.0:
            problems.append(f"max_force_n = {self.max_force_n} (above force_n + window_n, "
                            "at most 100 N)")
        if not 0.0 < self.press_speed_m_s <= self.speed_m_s or \
                not 0.0 < self.seat_speed_m_s <= self.speed_m_s:
            problems.append(f"press_speed_m_s = {self.press_speed_m_s}, seat_speed_m_s = "
                            f"{self.seat_speed_m_s} (0 < speed <= speed_m_s)")
        if not 0.0 < self.loop_gain <= self.relief_gain <= 0.5:
            problems.append(f"loop_gain = {self.loop_gain}, relief_gain = {self.relief_gain} "
                            "(0 < loop_gain <= relief_gain <= 0.5: stable with a cycle's "
                            "latency)")
        if not 0.0 < self.max_lateral_n <= 100.0 or not 0.0 <= self.max_lateral_m <= 0.005:
            problems.append(f"max_lateral_n = {self.max_lateral_n} (0 to 100 N), max_lateral_m"
                            f" = {self.max_lateral_m} (0 to 5 mm)")
        if min(self.contact_stiffness_n_per_m, self.lateral_stiffness_n_per_m,
               self.rotational_stiffness_nm_per_rad, self.overshoot_n, self.overshoot_nm,
               self.response_s, self.estimate_cycles) <= 0 or \
                not 0.0 < self.stiffness_decay <= 1.0:
            problems.append("the stiffnesses, overshoots, response_s and estimate_cycles must "
                            "be positive, stiffness_decay within (0, 1]")
        if not 0.0 <= self.max_rotation_rad <= 0.05:
            problems.append(f"max_rotation_rad = {self.max_rotation_rad} (0 to 0.05)")
        if self.sigma_m <= 0 or self.sigmas < 3.0 or self.max_standoff_m <= 0:
            problems.append("sigma_m > 0, sigmas >= 3 and max_standoff_m > 0 are required")
        if min(self.hold_cycles, self.tare_cycles) < 1 or self.settle_s <= 0:
            problems.append("hold_cycles, tare_cycles and settle_s must be positive")
        if problems:
            raise ValueError("guard limits: " + "; ".join(problems))

    def standoff(self, sigma_m: Optional[float] = None) -> float:
        """How far short of the believed face the guarded approach starts (m): ``sigmas``
        times the face's σ along its normal (perception's, floored by ``sigma_m``)."""
        sigma = self.sigma_m if sigma_m is None or not math.isfinite(sigma_m) \
            else max(sigma_m, self.sigma_m)
        return min(self.sigmas * sigma, self.max_standoff_m)


@dataclass
class GuardResult:
    """How a guarded place ended: seated, or the fault (:data:`FAULTS`) and why."""

    state: str
    fault: Optional[str] = None
    reason: str = ""
    travel_m: float = 0.0  # along the normal from the start
    gap_m: float = 0.0  # what remained to the believed face (negative: beyond it)
    force_n: float = 0.0  # the last pressing force measured
    peak_force_n: float = 0.0
    rotation_rad: float = 0.0  # the orientation correction applied
    cycles: int = 0

    @property
    def seated(self) -> bool:
        return self.state == SEATED


@dataclass
class GuardedPlace:
    """One guarded place, stepped once per RSI cycle (:meth:`step`)."""

    kinematics: Kinematics
    q_start: np.ndarray  # where the plan's place ended (standoff short of the believed face)
    direction: np.ndarray  # world unit vector toward the face
    standoff_m: float
    limits: GuardLimits = field(default_factory=GuardLimits)
    cycle_s: float = CYCLE_S

    def __post_init__(self) -> None:
        self.q_start = np.asarray(self.q_start, float)
        direction = np.asarray(self.direction, float)
        self.direction = direction / np.linalg.norm(direction)
        self.start = self.kinematics.fk(self.q_start)
        self.distance_m = 2.0 * self.standoff_m  # the standoff, and as far beyond the face
        self.state = TARING
        self.q = self.q_start.copy()
        self.travel = 0.0
        self.rotation = np.zeros(3)  # rotation vector about the TCP (world)
        self.lateral = np.zeros(3)  # the TCP's yield in the face's plane (world)
        self.press = 0.0
        self.peak = 0.0
        self.cycles = 0
        self._tare: List[np.ndarray] = []
        self._offset = np.zeros(6)
        self._filtered = np.zeros(6)
        self._rotation_now = self.start[:3, :3]
        self._over = 0  # cycles in a row above max_force_n
        self._slow = 1.0  # the speed limits' share the contact's stiffness allows now
        self._k = self.limits.contact_stiffness_n_per_m  # the contact's, as measured
        self._k_turn = self.limits.rotational_stiffness_nm_per_rad
        self._turns: Deque[Tuple[np.ndarray, np.ndarray]] = deque()  # (rotation, torque)
        self._history: Deque[Tuple[float, float]] = deque()  # (travel, press) of late
        self._mean = 0.0  # the pressing force averaged over about hold_cycles
        self._least = 0.0  # the least pressing force of the approach (the magnets pull: < 0)
        self._contact_cycle: Optional[int] = None
        self._held = 0
        self.fault: Optional[str] = None
        self.reason = ""
        columns = list(range(len(self.q_start)))
        if self.kinematics.rail_index is not None:  # the arm turns; the rail stands
            columns.remove(self.kinematics.rail_index)
        self._columns = columns

    @property
    def done(self) -> bool:
        return self.state in (SEATED, FAULTED)

    @property
    def gap_m(self) -> float:
        """What remains to the believed face along the normal (negative: beyond it)."""
        return self.standoff_m - self.travel

    def result(self) -> GuardResult:
        return GuardResult(self.state, self.fault, self.reason, self.travel, self.gap_m,
                           self.press, self.peak, float(np.linalg.norm(self.rotation)),
                           self.cycles)

    def step(self, wrench: Optional[Sequence[float]]) -> np.ndarray:
        """This cycle's datagram's wrench (``RobPacket.wrench``: the tool's, in TCP axes) in;
        the next joint command out (held where it is once done)."""
        self.cycles += 1
        if self.done:
            return self.q
        if wrench is None:
            return self._fail(NO_SENSOR, "the controller's datagram carries no <FT> element: "
                              "no force/torque sensor is configured in its ETHERNET object")
        raw = np.asarray(wrench, float)
        if self.state == TARING:
            return self._taring(raw)
        alpha = 1.0 / self.limits.filter_cycles  # a first-order low pass: impacts' spikes out
        self._filtered = (1 - alpha) * self._filtered + alpha * (raw - self._offset)
        measured = self._filtered
        rotation = self._rotation_now  # the commanded TCP's axes
        force, torque = rotation @ measured[:3], rotation @ measured[3:]
        self.press = float(-force @ self.direction)  # the face pushes back against the normal
        self.peak = max(self.peak, self.press)
        sideways = force + self.press * self.direction  # in the face's plane
        lateral = float(np.linalg.norm(sideways))
        # the magnets' pull (a negative press) is no harm and is not limited
        if self.press > self.limits.max_force_n or lateral > self.limits.max_lateral_n:
            self._over += 1
        else:
            self._over = 0
        if self._over >= self.limits.over_cycles:
            what, limit = ("pressing on", self.limits.max_force_n) \
                if self.press > self.limits.max_force_n else \
                ("sideways", self.limits.max_lateral_n)
            return self._fail(OVER_FORCE, f"{max(self.press, lateral):.0f} N {what} the "
                              f"tool, above the limit of {limit:.0f} N: stopped")
        self._comply(sideways, torque)
        if self.state == APPROACHING:
            # Contact: the pressing force rises above the least it was (the magnets' pull
            # only grows on the way in; a contact reverses it).
            self._least = min(self._least, self.press)
            if self.press >= self._least + self.limits.contact_n:
                self.state, self._contact_cycle = PRESSING, self.cycles
                self._mean = self.press
            else:
                speed = self.limits.seat_speed_m_s \
                    if -self.press >= self.limits.near_n else self.limits.speed_m_s
                return self._advance(speed * self.cycle_s)
        # pressing: the admittance's normal step toward the set force; seated on the force
        # averaged over about hold_cycles (a board on magnets chatters on them) with the
        # in-plane torques zeroed
        self._mean += (self.press - self._mean) / self.limits.hold_cycles
        error = self.limits.force_n - self.press
        stiffness = self._stiffness()
        limit = self.limits.press_speed_m_s * self.cycle_s * self._slow
        if error < -self.limits.window_n:  # pressed beyond the window: relieve it quickly
            gain, limit = self.limits.relief_gain, self.limits.press_speed_m_s * self.cycle_s
        else:
            gain = self.limits.loop_gain
        advance = float(np.clip(gain * error / stiffness, -limit, limit))
        in_plane = torque - (torque @ self.direction) * self.direction
        within = abs(self.limits.force_n - self._mean) <= self.limits.window_n and \
            float(np.linalg.norm(in_plane)) <= self.limits.torque_window_nm
        self._held = self._held + 1 if within else 0
        if self._held >= self.limits.hold_cycles:
            self.state = SEATED
            return self.q
        assert self._contact_cycle is not None
        if (self.cycles - self._contact_cycle) * self.cycle_s > self.limits.settle_s:
            return self._fail(NOT_SETTLED, f"not settled within {self.limits.settle_s:.1f} s "
                              f"of the contact: {self._mean:.1f} N (set {self.limits.force_n:.0f}"
                              f" N), in-plane torque {np.linalg.norm(in_plane):.2f} N m")
        return self._advance(advance)

    def _stiffness(self) -> float:
        """The contact's stiffness along the normal (N/m): the pressing force's change over
        the travel's across the last estimate_cycles, kept (decaying by stiffness_decay a
        cycle) when it was higher or the travel too short to tell, at least
        contact_stiffness_n_per_m; and the share of the speed limits it allows (``_slow``)."""
        self._history.append((self.travel, self.press))
        floor = self.limits.contact_stiffness_n_per_m
        measured = floor
        if len(self._history) > self.limits.estimate_cycles:
            travel, press = self._history.popleft()
            # over a micrometre at least: the noise over less would read as a stiff face and
            # slow the loop further (a deadlock); below it the last estimate decays
            if abs(self.travel - travel) >= self.limits.estimate_m:
                measured = (self.press - press) / (self.travel - travel)
        self._k = max(floor, measured, self._k * self.limits.stiffness_decay)
        allowed = self.limits.overshoot_n / (self._k * self.limits.response_s)
        self._slow = min(1.0, allowed / self.limits.press_speed_m_s)
        return self._k

    def _rotational_stiffness(self, in_plane: np.ndarray) -> float:
        """The contact's stiffness against the turn (N m/rad), measured as
        :meth:`_stiffness` is: the in-plane torque's fall over the turn's angle."""
        self._turns.append((self.rotation.copy(), in_plane))
        measured = floor = self.limits.rotational_stiffness_nm_per_rad
        if len(self._turns) > self.limits.estimate_cycles:
            rotation, torque = self._turns.popleft()
            turned = self.rotation - rotation
            angle = float(turned @ turned)
            if angle >= self.limits.estimate_rad ** 2:
                measured = -float((in_plane - torque) @ turned) / angle
        self._k_turn = max(floor, measured, self._k_turn * self.limits.stiffness_decay)
        return self._k_turn

    def _comply(self, sideways: np.ndarray, torque: np.ndarray) -> None:
        """The admittance's other axes, set to zero: the TCP yields to the force in the
        face's plane and to the torques about the in-plane axes (the panel turns flat onto
        the frame), each a loop_gain share a cycle, within its speed and its limit."""
        gain, cycle = self.limits.loop_gain, self.cycle_s
        step = _clip_norm(gain * sideways / self.limits.lateral_stiffness_n_per_m,
                          self.limits.lateral_speed_m_s * cycle * self._slow)
        self.lateral = _clip_norm(self.lateral + step, self.limits.max_lateral_m)
        in_plane = torque - (torque @ self.direction) * self.direction
        stiffness = self._rotational_stiffness(in_plane)
        allowed = self.limits.overshoot_nm / (stiffness * self.limits.response_s)
        turn = _clip_norm(gain * in_plane / stiffness,
                          min(self.limits.turn_speed_rad_s, allowed) * cycle)
        self.rotation = _clip_norm(self.rotation + turn, self.limits.max_rotation_rad)

    def _taring(self, raw: np.ndarray) -> np.ndarray:
        self._tare.append(raw)
        if len(self._tare) < self.limits.tare_cycles:
            return self.q
        readings = np.array(self._tare)
        mean = readings.mean(axis=0)
        if float(np.ptp(readings, axis=0).max()) == 0.0:
            return self._fail(SENSOR_DEAD, f"the F/T sensor read {mean.round(3).tolist()} "
                              f"unchanged for {len(readings)} cycles: a dead or zeroed channel")
        force = float(np.linalg.norm(mean[:3]))
        if force > self.limits.tare_limit_n:
            return self._fail(SENSOR_BIAS, f"the F/T sensor reads {force:.1f} N standing "
                              f"before the approach (limit {self.limits.tare_limit_n:.0f} N): "
                              "biased, its load data wrong, or the item already touches "
                              "something (a neighbour's edge)")
        self._offset = mean  # what is left of the load's weight and the drift: tared
        self.state = APPROACHING
        return self.q

    def _advance(self, along: float) -> np.ndarray:
        if self.travel + along > self.distance_m:
            return self._fail(NO_CONTACT, f"no contact within {self.distance_m * 1000:.1f} mm "
                              f"({self.standoff_m * 1000:.1f} mm short of the believed face "
                              "and as far beyond it): stopped, not pushing on")
        self.travel += along
        self.q = self._solve(self._target())
        return self.q

    def _target(self) -> np.ndarray:
        """The TCP pose commanded now: the start moved along the normal and turned about the
        TCP by the orientation correction."""
        pose = self.start.copy()
        pose[:3, :3] = _rotation(self.rotation) @ self.start[:3, :3]
        pose[:3, 3] = self.start[:3, 3] + self.travel * self.direction + self.lateral
        return pose

    def _solve(self, target: np.ndarray) -> np.ndarray:
        """Joints at ``target``: a Newton step on the arm's joints from the last command (the
        steps are micrometres: one converges; the next cycle's step takes what is left)."""
        q = self.q.copy()
        pose = self.kinematics.fk(q)
        error = np.concatenate([target[:3, 3] - pose[:3, 3],
                                _rotation_vector(target[:3, :3] @ pose[:3, :3].T)])
        jacobian = self.kinematics.jacobian(q)[:, self._columns]
        q[self._columns] += np.linalg.lstsq(jacobian, error, rcond=None)[0]
        self._rotation_now = _rotation(self.rotation) @ self.start[:3, :3]
        return q

    def _fail(self, fault: str, reason: str) -> np.ndarray:
        self.state, self.fault, self.reason = FAULTED, fault, reason
        return self.q

    def retract(self, q_now: np.ndarray) -> Tuple[np.ndarray, float]:
        """Joint points from ``q_now`` back to where the guarded place started (the plan's
        retreat begins there), one RSI cycle apart, and their duration (s)."""
        q_now = np.asarray(q_now, float)
        travel = float(np.linalg.norm(self.kinematics.fk(q_now)[:3, 3] - self.start[:3, 3]))
        cycles = max(2, int(math.ceil(travel / self.limits.retract_speed_m_s / self.cycle_s)))
        s = 0.5 - 0.5 * np.cos(np.linspace(0.0, math.pi, cycles + 1))  # from rest to rest
        return q_now + s[:, None] * (self.q_start - q_now), cycles * self.cycle_s


def _clip_norm(vector: np.ndarray, limit: float) -> np.ndarray:
    norm = float(np.linalg.norm(vector))
    return vector * (limit / norm) if norm > limit else vector


def _rotation(vector: np.ndarray) -> np.ndarray:
    angle = float(np.linalg.norm(vector))
    if angle < 1e-15:
        return np.eye(3)
    k = vector / angle
    cross = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(angle) * cross + (1 - math.cos(angle)) * cross @ cross


def _rotation_vector(rotation: np.ndarray) -> np.ndarray:
    angle = math.acos(max(-1.0, min(1.0, (float(np.trace(rotation)) - 1.0) / 2.0)))
    if angle < 1e-12:
        return np.zeros(3)
    axis = np.array([rotation[2, 1] - rotation[1, 2], rotation[0, 2] - rotation[2, 0],
                     rotation[1, 0] - rotation[0, 1]]) / (2 * math.sin(angle))
    return axis * angle



def run_guarded(guard: GuardedPlace, exchange: Callable[[np.ndarray], Optional[bytes]],
                parse: Callable[[bytes], "RobPacket"],
                on_cycle: Optional[Callable[[GuardedPlace, Sequence[float]], None]] = None,
                ) -> GuardResult:
    """Step ``guard`` until it is seated or faulted: each cycle the command goes out and the
    controller's next ``<Rob>`` datagram comes back (``exchange``; None: the controller
    stopped the robot), read by ``parse`` (``RobParser.parse``) — the force comes from the
    datagram only. ``on_cycle`` sees each cycle's guard and wrench (the published wrench)."""
    command = guard.q
    while not guard.done:
        datagram = exchange(command)
        if datagram is None:
            break
        packet = parse(datagram)
        command = guard.step(packet.wrench)
        if on_cycle is not None and packet.wrench is not None:
            on_cycle(guard, packet.wrench)
    return guard.result()
