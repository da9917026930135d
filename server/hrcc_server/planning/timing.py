"""Time parameterization of joint paths under velocity, acceleration and jerk limits.

``time_parameterize(robot, path, options, checker)`` smooths the validated waypoint path
(``smoothing.py``: corner blends kept only where the scene says they are collision-free; without
a ``checker`` every corner stays sharp and the robot stops there) and times each rest-to-rest
curve in two steps:

1. **toppra** (TOPP-RA, the time-optimal path parameterization MoveIt uses) gives the fastest
   speed profile along the curve within ``override x max velocity`` and
   ``override x max acceleration`` per axis (KUKA's program override scales both; the paper ran
   at 3 % and 7 %) and the TCP speed cap (0.25 m/s reduced speed; the paper's 0.06 and
   0.14 m/s), optionally also on the held item's farthest point;
2. a **moving-average (FIR) filter** on the path parameter ``s(t)`` of that profile, sampled on
   the 4 ms RSI cycle, bounds the jerk: averaging over a window ``T`` turns every step of
   acceleration into a ramp of length ``T`` (the jerk filter CNC and robot controllers put on
   the position command), costs exactly ``T`` of time per motion, keeps the robot on the curve
   and at rest at both ends.

The stream is then checked the way the driver and the tests see it, by finite differences of
the 4 ms samples: every axis within its velocity, acceleration and ``override x max jerk``
limit, the TCP within its cap. A motion that is not (the filter also meets the curve's own
bends) is timed again with a longer window or lower limits, and at last slowed down uniformly,
until it is: no trajectory leaves here outside the limits. ``Trajectory.sample(period)`` gives
the 4 ms stream or a preview (20-50 ms); the JointTrajectory shape is unchanged.
``piecewise_time_parameterize`` is the timing before (straight pieces, unbounded jerk), kept as
the benchmark's baseline.
"""

from __future__ import annotations

import functools
import logging
import math
import weakref
from dataclasses import dataclass, field
from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
from hrcc.ros_messages import trajectory_point

from ..robot import CYCLE_S
from .robot import RobotModel
from .smoothing import Curve, distinct, sharp_curves, smooth_path

STREAM_PERIOD = CYCLE_S  # s: the RSI interpolation cycle (#IPO_FAST)
PREVIEW_PERIOD = 0.05  # s
GRID_STEP = 0.004  # rad (or m) of path parameter between grid points (the baseline's grid)
TOPPRA_STEP = 0.02  # rad (or m) of joint-space arc length between toppra's grid points
TOPPRA_POINTS = (24, 600)  # fewest and most grid points per curve by arc length
SPAN_POINTS = 8  # grid points per spline span at least
TCP_CAP_MARGIN = 0.97  # chords underestimate the TCP's arc speed a little
# The baseline's share of each axis's acceleration for the profile; the rest absorbs the
# velocity change at corners.
PROFILE_SHARE = 0.8
# Samples a motion stays at rest at its end, so that no finite difference of the stream spans
# the end of one motion and the start of the next (their jerks would add up).
REST_SAMPLES = 2
# Paths of at most this many pieces are also timed stopping at every corner; the faster wins.
SHARP_RIVALS = 6
REPAIRS = 4  # times a curve is timed again, each SLOWER, before slowing down uniformly
SLOWER = 0.8  # share of the speed limits kept at each repair
VELOCITY_SHARE = 0.995  # toppra rides the limit exactly; the stream's chords a hair above
ACCELERATION_SHARES = (0.95, 0.75, 0.55)  # of the acceleration limits, tried by toppra
SHORT_MOTION = 1.5  # s: only motions shorter than this try the lower shares
MAX_WINDOW = 0.6  # s: the longest jerk filter tried
LOCAL_REPAIRS = 6  # times a curve is timed again slower only where its stream broke a limit
# m: how near the TCP passes the validated end of a segment it does not stop at (like KUKA's
# approximation distance, $APO.CDIS).
JUNCTION_TOLERANCE = 0.05
OVERLAP_SHRINK = 0.7  # an overlap that breaks a limit or collides is shortened by this ...
MIN_OVERLAP = 3  # ... down to this many samples; below, the robot stops at the junction
JERK_GAIN = 0.95  # a longer filter window that lowers the jerk less than this does not help
LOCAL_SLOWER = 0.9  # at most this share of the speed kept there at each local repair


@dataclass
class TimingOptions:
    speed_override: float = 1.0  # 0 < override <= 1
    tcp_speed_cap: Optional[float] = None  # m/s; None: the robot's configured cap
    corner_period: float = STREAM_PERIOD  # the baseline's corner allowance
    # Points in the TCP frame (m) that the cap holds for too: a held item's corners.
    tcp_points: Optional[np.ndarray] = None
    # The task planner caps the held item's farthest points too (tcp_points from its mesh).
    cap_held_item: bool = False
    # False: today's (before jerk limits) piecewise timing, as a 4 ms stream: the baseline.
    jerk_limited: bool = True


@dataclass
class StreamLimits:
    """Per-axis limits of one timing and the TCP cap, as the 4 ms stream must keep them."""

    velocity: np.ndarray
    acceleration: np.ndarray
    jerk: np.ndarray
    tcp_cap: float

    @classmethod
    def of(cls, robot: RobotModel, options: TimingOptions) -> "StreamLimits":
        override, cap = _checked(robot, options)
        limits = robot.limits
        return cls(limits.max_velocity * override, limits.max_acceleration * override,
                   limits.max_jerk * override, cap)


@dataclass
class Trajectory:
    """A timed joint path: positions every ``period`` s from rest to rest (the 4 ms stream)."""

    joint_names: List[str]
    positions: np.ndarray  # (N + 1, nq)
    period: float = STREAM_PERIOD
    curves: List[Curve] = field(default_factory=list)  # the smoothed path it follows
    window: float = 0.0  # s: the jerk filter's window (the longest of its curves)

    def __post_init__(self) -> None:
        q = np.asarray(self.positions, dtype=float)
        self.positions = q
        self.velocities = np.zeros_like(q)
        self.accelerations = np.zeros_like(q)
        if len(q) > 2:  # both ends at rest
            # Velocities of the monotone (PCHIP) interpolation: the driver's Hermite curve
            # between two samples then never leaves their range (a sample on a joint limit
            # with an outward central difference would put it a hair beyond the limit).
            from scipy.interpolate import PchipInterpolator

            self.velocities[1:-1] = PchipInterpolator(self.times, q, axis=0).derivative()(
                self.times[1:-1])
            self.accelerations[1:-1] = (q[2:] - 2 * q[1:-1] + q[:-2]) / self.period**2

    @property
    def duration(self) -> float:
        return (len(self.positions) - 1) * self.period

    @property
    def times(self) -> np.ndarray:
        return np.arange(len(self.positions)) * self.period

    def sample(self, period: float = STREAM_PERIOD) -> Tuple[np.ndarray, ...]:
        """(times, positions, velocities, accelerations) every ``period`` s, end included;
        exactly the stream's samples at its own period, interpolated between them else."""
        if len(self.positions) < 2:
            q = self.positions[:1]
            return np.zeros(1), q.copy(), np.zeros_like(q), np.zeros_like(q)
        count = int(math.floor(self.duration / period + 1e-9))
        times = np.arange(count + 1) * period
        if times[-1] < self.duration - 1e-12:
            times = np.append(times, self.duration)
        if abs(period - self.period) < 1e-12:
            index = np.minimum(np.round(times / self.period).astype(int),
                               len(self.positions) - 1)
            return (times, self.positions[index], self.velocities[index],
                    self.accelerations[index])
        return (times, *(_interpolated(self.times, table, times) for table in
                         (self.positions, self.velocities, self.accelerations)))

    def to_joint_trajectory(self, period: float = STREAM_PERIOD) -> Dict[str, Any]:
        return joint_trajectory_message(self.joint_names, *self.sample(period))

    def part(self, first: int, last: int) -> "Trajectory":
        """Samples ``first`` to ``last`` (both included) of this stream with their velocities
        and accelerations: a share of a motion, at rest only where the motion is."""
        share = Trajectory(self.joint_names, self.positions[first:last + 1], self.period,
                           [], self.window)
        share.velocities = self.velocities[first:last + 1].copy()
        share.accelerations = self.accelerations[first:last + 1].copy()
        return share


def time_curves(robot: RobotModel, curves: Sequence[Curve],
                options: Optional[TimingOptions] = None) -> Trajectory:
    """Already smoothed ``curves`` (each from rest to rest, one where the last ended) timed
    within the limits above as one 4 ms stream."""
    options = options or TimingOptions()
    return _timed(robot, list(robot.joint_names), list(curves),
                  StreamLimits.of(robot, options), options)


def time_parameterize(
    robot: RobotModel,
    path: Sequence[Sequence[float]],
    options: Optional[TimingOptions] = None,
    checker=None,
) -> Trajectory:
    """The validated ``path`` (waypoints, (K, nq)) smoothed where ``checker`` (a
    ``motion.MotionChecker`` of the scene it was validated in) allows, timed within the limits
    above as one 4 ms stream."""
    options = options or TimingOptions()
    limits = StreamLimits.of(robot, options)
    waypoints = np.asarray(path, dtype=float)
    names = list(robot.joint_names)
    pieces = len(distinct(waypoints)) - 1
    if pieces < 1:
        return Trajectory(names, distinct(waypoints)[:1])
    if not options.jerk_limited:
        baseline = piecewise_time_parameterize(robot, waypoints, options)
        times, positions, _, _ = baseline.sample(STREAM_PERIOD)
        return Trajectory(names, positions, STREAM_PERIOD, sharp_curves(waypoints))
    if checker is None:
        return _timed(robot, names, sharp_curves(waypoints), limits, options)
    smooth = smooth_path(checker, waypoints)
    timed = _timed(robot, names, smooth, limits, options)
    if len(smooth) < pieces <= SHARP_RIVALS:
        # A blend's own bends can cost more (jerk) than stopping at a few corners saves.
        stopping = _timed(robot, names, sharp_curves(waypoints), limits, options)
        timed = stopping if stopping.duration < timed.duration else timed
    return timed


def _timed(robot: RobotModel, names: List[str], curves: List[Curve], limits: StreamLimits,
           options: TimingOptions) -> Trajectory:
    parts = [time_curve(robot, curve, limits, options.tcp_points) for curve in curves]
    positions = np.vstack([parts[0][0]] + [q[1:] for q, _ in parts[1:]])
    # The curves stay within the limits (convex hull); this removes the rounding of a curve
    # that runs along one (the rail at 0: -1e-17 m, which the driver refuses as outside).
    positions = np.clip(positions, robot.limits.lower, robot.limits.upper)
    return Trajectory(names, positions, STREAM_PERIOD, curves, max(w for _, w in parts))


def time_curve(robot: RobotModel, curve: Curve, limits: StreamLimits,
               tcp_points: Optional[np.ndarray] = None) -> Tuple[np.ndarray, float]:
    """(positions every 4 ms, the jerk filter's window in s) of one rest-to-rest curve, ending
    with ``REST_SAMPLES`` at rest."""
    q, window = _timed_curve(robot, curve, limits, tcp_points)
    return np.vstack([q, np.repeat(q[-1:], REST_SAMPLES, axis=0)]), window


def _timed_curve(robot: RobotModel, curve: Curve, limits: StreamLimits,
                 tcp_points: Optional[np.ndarray]) -> Tuple[np.ndarray, float]:
    """The fastest stream found that keeps every limit: Ruckig's jerk-limited profile of s, or
    toppra's at a few shares of the acceleration limits (a lower one needs a shorter jerk
    window, which wins on short motions), each filtered with the shortest window that works;
    slower where the filtered stream broke a limit (the filter carries the speed before a
    tight bend into it), then with lower speed limits everywhere; at last uniformly slower."""
    dt, speed = STREAM_PERIOD, VELOCITY_SHARE
    slow, local = SlowDowns(), LOCAL_REPAIRS
    raw = np.zeros(1)
    for _ in range(REPAIRS + LOCAL_REPAIRS):
        raw = sample_profile(*toppra_profile(robot, curve, limits, tcp_points, speed,
                                             ACCELERATION_SHARES[0], slow), dt)
        short = len(raw) * dt <= SHORT_MOTION
        # Short: Ruckig first, its duration bounds which toppra profiles are worth filtering.
        jerk_limited = _ruckig_stream(robot, curve, limits, tcp_points, speed) if short \
            else None
        best = None if jerk_limited is None else (jerk_limited, 0.0)
        broken: Optional[Broken] = None
        for k, share in enumerate(ACCELERATION_SHARES):
            if k:
                raw = sample_profile(*toppra_profile(robot, curve, limits, tcp_points, speed,
                                                     share, slow), dt)
            if best is not None and len(raw) >= len(best[0]):
                break  # a slower profile cannot be filtered into a faster motion
            found = _filtered(robot, curve, raw, limits, tcp_points)
            if isinstance(found, Broken):
                broken = broken or found
            elif found is not None and (best is None or len(found[0]) < len(best[0])):
                best = found
            if best is not None and not short:
                break  # the window is a small share of a long motion: no lower share
        if best is not None:
            return best
        if broken is not None and local > 0:
            slow.add(broken)
            local -= 1
        else:
            speed *= SLOWER
    window = _window(raw, curve, limits, dt)
    return _slowed(robot, curve, moving_average(raw, window), limits, tcp_points), window * dt


@dataclass
class Broken:
    """Where a filtered stream broke a velocity or acceleration limit: the path parameters,
    by how much (ratio to the limit, velocity squared), the path speed there and the stretch
    of the unfiltered profile averaged into each."""

    s: np.ndarray
    ratio: np.ndarray
    sdot: np.ndarray
    lower: np.ndarray  # path parameters the filter averaged into each: from
    upper: np.ndarray  # ... to


class SlowDowns:
    """Caps of the path speed along a curve: around where a filtered stream broke a limit
    (``add``), its speed there by the square root of the excess (acceleration grows with the
    square of the speed), so that no speed the filter averages in is faster."""

    def __init__(self, points: int = 2001) -> None:
        self.s = np.linspace(0.0, 1.0, points)
        self.cap = np.full(points, np.inf)

    def add(self, broken: Broken) -> None:
        for ratio, sdot, lower, upper in zip(broken.ratio, broken.sdot, broken.lower,
                                             broken.upper):
            near = (self.s >= lower) & (self.s <= upper)
            self.cap[near] = np.minimum(self.cap[near],
                                        sdot * min(LOCAL_SLOWER, 1.0 / math.sqrt(ratio)))

    def __call__(self, s: np.ndarray) -> np.ndarray:
        return np.interp(s, self.s, np.minimum(self.cap, 1e9))


def _filtered(robot: RobotModel, curve: Curve, raw: np.ndarray, limits: StreamLimits,
              tcp_points: Optional[np.ndarray]
              ) -> Union[Tuple[np.ndarray, float], Broken, None]:
    """(positions, window in s): ``raw`` filtered with the shortest window found that keeps
    every limit; where it broke a velocity or acceleration limit, or a jerk limit no longer
    window helps with, ``Broken``; None when the TCP cap is broken."""
    dt = STREAM_PERIOD
    window, failed, jerk = _window(raw, curve, limits, dt), 0, math.inf
    while True:
        s = moving_average(raw, window)
        q = curve(s)
        excess = stream_excess(robot, q, dt, limits)  # joints only: no FK yet
        if excess["velocity"] > 1.0 or excess["acceleration"] > 1.0:
            return _broken(q, s, raw, window, limits)
        if excess["jerk"] <= 1.0:
            break
        longer = int(math.ceil(window * min(excess["jerk"], 1.5))) + 1
        if excess["jerk"] > JERK_GAIN * jerk or longer * dt > MAX_WINDOW:
            # A longer window no longer helps: the jerk is the curve's own (a tight bend).
            return _broken(q, s, raw, window, limits)
        failed, window, jerk = window, longer, excess["jerk"]
    while window - failed > 2:  # bisect between the longest failing and a passing window
        middle = (window + failed) // 2
        trial = curve(moving_average(raw, middle))
        if all(v <= 1.0 for v in stream_excess(robot, trial, dt, limits).values()):
            window, q = middle, trial
        else:
            failed = middle
    if stream_excess(robot, q, dt, limits, tcp_points, tcp=True)["tcp"] > 1.0:
        return None
    return q, window * dt


def _broken(q: np.ndarray, s: np.ndarray, raw: np.ndarray, window: int,
            limits: StreamLimits) -> Broken:
    """Where the stream ``q`` (at path parameters ``s``: ``raw`` filtered over ``window``
    samples) breaks a velocity, acceleration or jerk limit."""
    dt = STREAM_PERIOD
    padded = np.vstack([q[:1]] * 2 + [q] + [q[-1:]] * 2)
    velocity = (np.abs(np.diff(padded, 1, axis=0)) / dt / limits.velocity).max(axis=1)[1:-1]
    accel = (np.abs(np.diff(padded, 2, axis=0)) / dt**2 / limits.acceleration).max(axis=1)
    jerk = (np.abs(np.diff(padded, 3, axis=0)) / dt**3 / limits.jerk).max(axis=1)
    # As the square of the speed: velocity squared, acceleration, jerk to the 2/3.
    ratio = np.maximum.reduce([velocity[:len(q)] ** 2, accel[1:len(q) + 1],
                               np.maximum(jerk[1:len(q) + 1], jerk[:len(q)]) ** (2 / 3)])
    bad = np.flatnonzero(ratio > 1.0)
    sdot = np.abs(np.gradient(s)) / dt
    # Filtered sample i is the mean of raw samples i - window + 1 .. i (and a step more for
    # its finite differences).
    first = np.clip(bad - window - 1, 0, len(raw) - 1)
    last = np.clip(bad + 1, 0, len(raw) - 1)
    return Broken(s[bad], ratio[bad], sdot[bad], raw[first], raw[last])


def _ruckig_stream(robot: RobotModel, curve: Curve, limits: StreamLimits,
                   tcp_points: Optional[np.ndarray], speed: float) -> Optional[np.ndarray]:
    """Ruckig's time-optimal jerk-limited rest-to-rest motion of the path parameter under
    constant bounds that keep every axis within its limits all along the curve (its bends
    included), or None if it breaks a limit in the stream. Best on short, nearly straight
    motions, where a filter's window is a large share of the time."""
    from ruckig import InputParameter, Result, Ruckig
    from ruckig import Trajectory as RuckigTrajectory

    u, _ = curve.fine()
    d1, d2, d3 = (np.abs(curve(u, k)) for k in (1, 2, 3))
    rate = np.linalg.norm(np.gradient(_tracked_points(robot, curve(u), tcp_points), u, axis=0),
                          axis=2).max(axis=1)
    velocity = speed * min(float(np.min(limits.velocity / np.maximum(d1, 1e-12))),
                           float(np.min(limits.tcp_cap * TCP_CAP_MARGIN / rate)))
    for _ in range(8):  # the bends' share of acceleration and jerk must leave some for s
        accel = np.min((limits.acceleration - d2 * velocity**2) / np.maximum(d1, 1e-12))
        jerk = np.min((limits.jerk - 3 * d2 * velocity * accel - d3 * velocity**3)
                      / np.maximum(d1, 1e-12)) if accel > 0 else -1.0
        if accel > 0 and jerk > 0:
            break
        velocity *= 0.7
    else:
        return None
    for margin in (0.98, 0.9):
        problem = InputParameter(1)
        problem.current_position, problem.target_position = [0.0], [1.0]
        problem.max_velocity = [margin * velocity]
        problem.max_acceleration = [margin * float(accel)]
        problem.max_jerk = [margin * float(jerk)]
        plan = RuckigTrajectory(1)
        if Ruckig(1).calculate(problem, plan) not in (Result.Working, Result.Finished):
            return None
        times = np.minimum(np.arange(int(math.ceil(plan.duration / STREAM_PERIOD)) + 1)
                           * STREAM_PERIOD, plan.duration)
        s = np.array([plan.at_time(float(t))[0][0] for t in times])
        s[0], s[-1] = 0.0, 1.0
        q = curve(np.clip(s, 0.0, 1.0))
        excess = stream_excess(robot, q, STREAM_PERIOD, limits, tcp_points, tcp=True)
        if max(excess.values()) <= 1.0:
            return q
    return None


def _slowed(robot, curve: Curve, s: np.ndarray, limits: StreamLimits,
            tcp_points) -> np.ndarray:
    """The same motion stretched uniformly in time until the stream keeps every limit
    (velocity falls with the stretch, acceleration with its square, jerk with its cube)."""
    from scipy.interpolate import CubicSpline

    dt, stretch = STREAM_PERIOD, 1.0
    spline = CubicSpline(np.arange(len(s)), s, bc_type="clamped")
    while True:
        count = int(math.ceil((len(s) - 1) * stretch))
        stretched = spline(np.linspace(0.0, len(s) - 1, count + 1))
        q = curve(np.clip(stretched, 0.0, 1.0))
        excess = stream_excess(robot, q, dt, limits, tcp_points, tcp=True)
        worst = max(excess["velocity"], excess["tcp"], excess["acceleration"] ** 0.5,
                    excess["jerk"] ** (1 / 3))
        if worst <= 1.0:
            return q
        stretch *= max(worst, 1.01) * 1.01


def _window(raw: np.ndarray, curve: Curve, limits: StreamLimits, dt: float) -> int:
    """The shortest filter window (samples) over which no axis's acceleration along the
    unfiltered ``raw`` changes faster than its jerk limit allows: what averaging over the
    window would make of it, the curve's own bends aside."""
    q = curve(raw)
    padded = np.vstack([q[:1]] * 2 + [q] + [q[-1:]] * 2)
    accel = np.diff(padded, 2, axis=0) / dt**2
    for window in range(1, int(MAX_WINDOW / dt) + 1):
        change = np.abs(accel[window:] - accel[:-window]).max(axis=0) if window < len(accel) \
            else np.abs(accel).max(axis=0)
        if np.all(change <= limits.jerk * window * dt):
            return window
    return int(MAX_WINDOW / dt)


def moving_average(s: np.ndarray, window: int) -> np.ndarray:
    """``s`` (at rest at both ends) averaged over ``window`` samples: ``window - 1`` samples
    longer, starting and ending exactly where it did."""
    if window <= 1:
        return s.copy()
    padded = np.concatenate([np.full(window - 1, s[0]), s, np.full(window - 1, s[-1])])
    out = np.convolve(padded, np.full(window, 1.0 / window), mode="valid")
    out[0], out[-1] = s[0], s[-1]
    return out


def stream_excess(robot: RobotModel, q: np.ndarray, dt: float, limits: StreamLimits,
                  tcp_points: Optional[np.ndarray] = None, tcp: bool = False,
                  at_rest: bool = True) -> Dict[str, float]:
    """The worst ratio of finite-difference velocity, acceleration, jerk (per axis; with
    ``at_rest`` the stream at rest before and after, else a stretch of one as it is) and,
    with ``tcp``, TCP speed to their limits."""
    difference = np.vstack([q[:1]] * 3 + [q] + [q[-1:]] * 3) if at_rest else q
    ratios = {}
    for order, name in ((1, "velocity"), (2, "acceleration"), (3, "jerk")):
        difference = np.diff(difference, axis=0)  # of the last order: np.diff(q, order)
        ratios[name] = float(np.max(np.abs(difference) / dt**order / getattr(limits, name)))
    if not tcp:
        return ratios
    points = _tracked_points(robot, q, tcp_points)
    ratios["tcp"] = float(np.max(np.linalg.norm(np.diff(points, axis=0), axis=2)) / dt
                          / limits.tcp_cap) if len(q) > 1 else 0.0
    return ratios


def _tracked_points(robot: RobotModel, q: np.ndarray,
                    tcp_points: Optional[np.ndarray]) -> np.ndarray:
    """(N, P, 3): the TCP and each of ``tcp_points`` (in the TCP frame) in the world."""
    if tcp_points is None:
        return robot.tcp_positions(q)[:, None, :]
    local = np.zeros((1, 3)) if tcp_points is None else np.vstack(
        [np.zeros((1, 3)), np.asarray(tcp_points, dtype=float).reshape(-1, 3)])
    out = np.empty((len(q), len(local), 3))
    for k, qk in enumerate(q):
        pose = robot.fk(qk)
        out[k] = local @ pose[:3, :3].T + pose[:3, 3]
    return out


def toppra_profile(robot: RobotModel, curve: Curve, limits: StreamLimits,
                   tcp_points: Optional[np.ndarray] = None, speed: float = 1.0,
                   accel: float = 1.0, slow: Optional["SlowDowns"] = None
                   ) -> Tuple[np.ndarray, np.ndarray]:
    """(grid u, sdot): toppra's time-optimal profile along ``curve`` within ``speed`` and
    ``accel`` shares of the velocity and acceleration limits and the TCP cap, and the path
    speed caps of ``slow``."""
    import toppra.algorithm as algorithm
    import toppra.constraint as constraint

    # Not toppra.setup_logging: it adds a handler per call (each message printed once per
    # call so far). A badly conditioned problem is handled below; no warning for it.
    logging.getLogger("toppra").setLevel(logging.ERROR)
    grid, dq, rate = _grid_rates(robot, curve, tcp_points)
    cap = speed * limits.tcp_cap * TCP_CAP_MARGIN
    vmax = np.tile(speed * limits.velocity, (len(grid), 1))
    lead = np.argmax(np.abs(dq), axis=1)  # the TCP cap as a bound on the leading axis
    rows = np.arange(len(grid))
    vmax[rows, lead] = np.minimum(vmax[rows, lead], np.abs(dq[rows, lead]) * cap / rate)
    amax = accel * limits.acceleration
    if slow is not None:
        vmax[rows, lead] = np.minimum(vmax[rows, lead], np.abs(dq[rows, lead]) * slow(grid))
    table = {float(u): np.column_stack([-v, v]) for u, v in zip(grid, vmax)}
    instance = algorithm.TOPPRA(
        [constraint.JointVelocityConstraintVarying(lambda u: table.get(float(u), table[0.0])),
         _acceleration_constraint(tuple(amax))],
        _ToppraPath(curve), gridpoints=grid, parametrizer="ParametrizeConstAccel")
    _, sdot, _ = instance.compute_parameterization(0.0, 0.0)
    if sdot is None:  # badly conditioned (toppra logs a warning): a cautious profile instead
        return grid, _cautious_profile(grid, dq, vmax, amax)
    return grid, np.maximum(sdot, 0.0)


# curve -> {(robot, tcp_points): (grid, q'(grid), TCP rate)}: a curve is timed again and again
# (acceleration shares, repairs) on the same grid.
_GRID_RATES: "weakref.WeakKeyDictionary[Curve, Dict[tuple, tuple]]" = \
    weakref.WeakKeyDictionary()


def _grid_rates(robot: RobotModel, curve: Curve, tcp_points: Optional[np.ndarray]
                ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(toppra's grid, q' there, the fastest tracked point's speed per unit of s there) of
    ``curve``, computed once per curve, robot and tracked points."""
    key = (id(robot), None if tcp_points is None else np.asarray(tcp_points).tobytes())
    cached = _GRID_RATES.setdefault(curve, {})
    if key not in cached:
        grid = _toppra_grid(curve)
        world = _tracked_points(robot, curve(grid), tcp_points)
        rate = np.linalg.norm(np.gradient(world, grid, axis=0), axis=2).max(axis=1)
        cached[key] = (grid, curve(grid, 1), rate)
        for shared in cached[key]:  # shared by every caller: nobody may change it
            shared.setflags(write=False)
    return cached[key]


@functools.lru_cache(maxsize=32)
def _acceleration_constraint(amax: Tuple[float, ...]):
    """toppra's joint acceleration constraint within +-``amax`` (stateless, so shared: its
    constructor formats every limit into a string, a millisecond per call)."""
    import toppra.constraint as constraint

    amax_array = np.asarray(amax)
    return constraint.JointAccelerationConstraint(np.column_stack([-amax_array, amax_array]))


def _toppra_grid(curve: Curve) -> np.ndarray:
    """Path parameters where toppra holds the limits: every ``TOPPRA_STEP`` of arc length,
    and ``SPAN_POINTS`` in every spline span (a short corner blend bends fast: its bend must
    be seen by grid points within it, not stepped over)."""
    points = int(np.clip(math.ceil(curve.length() / TOPPRA_STEP), *TOPPRA_POINTS))
    starts = np.append(curve.span_starts, 1.0)
    spans = (starts[:-1, None] + np.diff(starts)[:, None]
             * np.arange(SPAN_POINTS) / SPAN_POINTS).ravel()
    grid = np.union1d(np.linspace(0.0, 1.0, points + 1), spans)
    grid = grid[np.concatenate([[True], np.diff(grid) > 1e-9])]
    grid[0], grid[-1] = 0.0, 1.0
    return grid


def _cautious_profile(grid: np.ndarray, dq: np.ndarray, vmax: np.ndarray,
                      amax: np.ndarray) -> np.ndarray:
    """sdot within the velocity bounds and a constant path acceleration each axis can give
    along the whole curve (its bends left to the stream check and repair)."""
    with np.errstate(divide="ignore"):
        bound = np.min(vmax / np.maximum(np.abs(dq), 1e-12), axis=1)
        a_path = 0.5 * float(np.min(amax / np.abs(dq).max(axis=0).clip(1e-12)))
    x_max = bound**2
    x_max[0] = x_max[-1] = 0.0
    return np.sqrt(np.maximum(_forward_backward(x_max, 2.0 * a_path * np.diff(grid)), 0.0))


def _forward_backward(x_max: np.ndarray, gain: np.ndarray) -> np.ndarray:
    """The largest x = sdot^2 <= x_max with x[j+1] <= x[j] + gain[j] both ways (running
    minima: the classic forward and backward passes, vectorized)."""
    c = np.concatenate([[0.0], np.cumsum(gain)])
    forward = c + np.minimum.accumulate(x_max - c)
    c_back = np.concatenate([np.cumsum(gain[::-1])[::-1], [0.0]])
    return np.minimum(forward, c_back + np.minimum.accumulate((forward - c_back)[::-1])[::-1])


class _ToppraPath:
    """A ``Curve`` as toppra's geometric path: ``__call__(u, order)``, ``dof``, the interval."""

    def __init__(self, curve: Curve) -> None:
        self.curve = curve
        self.dof = curve.control.shape[1]
        self.path_interval = np.array([0.0, 1.0])

    def __call__(self, u, order: int = 0) -> np.ndarray:
        return self.curve(u, order)

    def get_dof(self) -> int:
        return self.dof


def profile_duration(grid: np.ndarray, sdot: np.ndarray) -> float:
    """Seconds to run a (grid, sdot) profile (constant acceleration between grid points)."""
    return float(np.sum(2.0 * np.diff(grid) / np.maximum(sdot[:-1] + sdot[1:], 1e-12)))


def sample_profile(grid: np.ndarray, sdot: np.ndarray, dt: float) -> np.ndarray:
    """The path parameter every ``dt`` s along a (grid, sdot) profile, from rest to rest (the
    last sample at the end; the profile ends within its last cycle)."""
    t = np.concatenate([[0.0], np.cumsum(2.0 * np.diff(grid)
                                         / np.maximum(sdot[:-1] + sdot[1:], 1e-12))])
    times = np.arange(int(math.ceil(t[-1] / dt - 1e-9)) + 1) * dt
    s, _, _ = profile_at(grid, sdot, t, times)
    s[-1] = grid[-1]
    return s


def profile_at(s_grid: np.ndarray, sdot: np.ndarray, t: np.ndarray, times: np.ndarray
               ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(s, sdot, sddot) at ``times`` of a grid profile with constant sddot between points."""
    j = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 2)
    ds = s_grid[j + 1] - s_grid[j]
    # ds == 0: a dwell (standing still while the gripper works), no acceleration.
    with np.errstate(divide="ignore", invalid="ignore"):
        accel = np.where(ds > 0, (sdot[j + 1] ** 2 - sdot[j] ** 2) / (2.0 * ds), 0.0)
    tau = np.clip(times - t[j], 0.0, t[j + 1] - t[j])
    s = np.minimum(s_grid[j] + sdot[j] * tau + 0.5 * accel * tau**2, s_grid[j + 1])
    return s, np.maximum(sdot[j] + accel * tau, 0.0), accel


def overlapped(robot: RobotModel, parts: Sequence[Trajectory], options: TimingOptions,
               valid: Callable[[int, np.ndarray], bool]
               ) -> Tuple[Trajectory, List[int], List[int]]:
    """One stream through ``parts`` (each from rest to rest where the previous one ended)
    that does not stop between two of them where it need not: the next part starts while the
    previous one still slows down, the two streams added up (what a robot controller's
    approximate positioning does). The overlap at each junction is the longest tried (at most
    half of either part) that keeps the joint range and every limit of ``options`` on every
    4 ms sample, passes the TCP within ``JUNCTION_TOLERANCE`` of the junction and for which
    ``valid(k, states)`` says the blended states between parts k and k + 1 are
    collision-free; with none, the robot stops there. Returns the stream, the sample at
    which each part starts and the samples of each junction's overlap (the blended states
    are the first ones of the next part)."""
    limits = StreamLimits.of(robot, options)
    q, starts, overlaps = parts[0].positions, [0], []
    for k, part in enumerate(parts[1:]):
        n = _overlap(robot, q, part.positions, starts[-1], limits, options.tcp_points,
                     lambda states, k=k: valid(k, states))
        joint, p = q[-1], part.positions
        starts.append(len(q) - n)
        overlaps.append(n)
        q = np.vstack([q[:len(q) - n], q[len(q) - n:] + (p[:n] - joint), p[n:]])
    # (The blends are within the joint range: this removes rounding, as in ``_timed``.)
    q = np.clip(q, robot.limits.lower, robot.limits.upper)
    curves = [c for part in parts for c in part.curves]
    return (Trajectory(list(parts[0].joint_names), q, parts[0].period, curves,
                       max(p.window for p in parts)), starts, overlaps)


def _overlap(robot: RobotModel, q: np.ndarray, p: np.ndarray, since: int,
             limits: StreamLimits, tcp_points: Optional[np.ndarray],
             valid: Callable[[np.ndarray], bool]) -> int:
    """Samples the stream ``q`` (its last part starting at sample ``since``) and the next
    part ``p`` may overlap (0: the robot stops at the junction)."""
    n = min(len(q) - since - 1, len(p) - 1) // 2
    joint_tcp = _tracked_points(robot, q[-1:], None)[0, 0]
    while n >= MIN_OVERLAP:
        blend = q[len(q) - n:] + (p[:n] - q[-1])
        # The blend and three samples either side: every finite difference that spans it.
        stretch = np.vstack([q[max(0, len(q) - n - 3):len(q) - n], blend, p[n:n + 3]])
        excess = stream_excess(robot, stretch, STREAM_PERIOD, limits, tcp_points, tcp=True,
                               at_rest=False)
        near = np.min(np.linalg.norm(_tracked_points(robot, blend, None)[:, 0] - joint_tcp,
                                     axis=1))
        within = np.all(blend >= robot.limits.lower) and np.all(blend <= robot.limits.upper)
        if max(excess.values()) <= 1.0 and near <= JUNCTION_TOLERANCE and within and valid(
                np.vstack([q[len(q) - n - 1:len(q) - n], blend, p[n:n + 1]])):
            return n
        n = int(n * OVERLAP_SHRINK)
    return 0


def concatenate_trajectories(
    parts: Sequence[Trajectory], dwells: Optional[Sequence[float]] = None
) -> Trajectory:
    """One stream through ``parts`` (each starting and ending at rest where the previous one
    ended), standing still ``dwells[k]`` s after part k (the gripper closing, say; rounded up
    to whole cycles)."""
    if not parts:
        raise ValueError("no trajectories to concatenate")
    dwells = list(dwells) if dwells is not None else [0.0] * len(parts)
    period = parts[0].period
    rows, last = [parts[0].positions[:1]], parts[0].positions[0]
    for part, dwell in zip(parts, dwells):
        if not np.allclose(part.positions[0], last, atol=1e-6):
            raise ValueError("trajectories to concatenate must join where one ends")
        last = part.positions[-1]
        cycles = int(math.ceil(dwell / period - 1e-6)) if dwell > 0 else 0
        rows += [part.positions[1:], np.repeat(last[None, :], cycles, axis=0)]
    curves = [c for part in parts for c in part.curves]
    return Trajectory(list(parts[0].joint_names), np.vstack(rows), period, curves,
                      max(p.window for p in parts))


def _interpolated(times: np.ndarray, table: np.ndarray, at: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(at, times, table[:, j]) for j in range(table.shape[1])])


def _checked(robot: RobotModel, options: TimingOptions) -> Tuple[float, float]:
    """(override, TCP cap) of ``options``, else a ValueError naming the bad one."""
    override = float(options.speed_override)
    if not (0.0 < override <= 1.0):
        raise ValueError(f"speed override must be in (0, 1], got {override}")
    cap = robot.tcp_speed_cap if options.tcp_speed_cap is None else float(options.tcp_speed_cap)
    if not cap > 0:
        raise ValueError(f"TCP speed cap must be positive, got {cap}")
    return override, cap


@dataclass
class PiecewiseTrajectory:
    """Today's (before jerk limits) timing: a grid of (s, sdot) along straight pieces."""

    joint_names: List[str]
    waypoints: np.ndarray  # (K, nq)
    knots: np.ndarray  # (K,) path parameter at each waypoint
    s: np.ndarray  # (N,) grid
    sdot: np.ndarray  # (N,)
    t: np.ndarray  # (N,) time at each grid point

    @property
    def duration(self) -> float:
        return float(self.t[-1]) if len(self.t) else 0.0

    def sample(self, period: float = STREAM_PERIOD) -> Tuple[np.ndarray, ...]:
        """(times, positions, velocities, accelerations) every ``period`` s, end included."""
        if len(self.s) < 2:
            q = self.waypoints[:1]
            zero = np.zeros_like(q)
            return np.zeros(1), q.copy(), zero, zero.copy()
        count = int(math.floor(self.duration / period + 1e-9))
        times = np.arange(count + 1) * period
        if times[-1] < self.duration - 1e-12:
            times = np.append(times, self.duration)
        s, sdot, accel = profile_at(self.s, self.sdot, self.t, times)
        positions, directions = self._at(s)
        return times, positions, directions * sdot[:, None], directions * accel[:, None]

    def _at(self, s: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        piece = np.clip(np.searchsorted(self.knots, s, side="right") - 1, 0, len(self.knots) - 2)
        length = self.knots[piece + 1] - self.knots[piece]
        direction = (self.waypoints[piece + 1] - self.waypoints[piece]) / length[:, None]
        positions = self.waypoints[piece] + direction * (s - self.knots[piece])[:, None]
        return positions, direction

    def to_joint_trajectory(self, period: float = STREAM_PERIOD) -> Dict[str, Any]:
        return joint_trajectory_message(self.joint_names, *self.sample(period))


def piecewise_time_parameterize(
    robot: RobotModel, path: Sequence[Sequence[float]], options: Optional[TimingOptions] = None
) -> PiecewiseTrajectory:
    """Today's timing, kept as the benchmark's baseline: the fastest profile along the straight
    pieces of ``path`` within velocity and acceleration limits (corners flow through within a
    velocity jump per cycle, the jerk unbounded)."""
    override, cap = _checked(robot, options or TimingOptions())
    options = options or TimingOptions()
    waypoints = distinct(np.asarray(path, dtype=float))
    names = list(robot.joint_names)
    if len(waypoints) < 2:
        return PiecewiseTrajectory(names, waypoints, np.zeros(1), np.zeros(1), np.zeros(1),
                                   np.zeros(1))
    vmax = robot.limits.max_velocity * override
    amax = robot.limits.max_acceleration * override
    lengths = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    knots = np.concatenate([[0.0], np.cumsum(lengths)])
    directions = np.diff(waypoints, axis=0) / lengths[:, None]

    # The grid: every waypoint is a grid point, pieces split into steps of <= GRID_STEP.
    counts = np.maximum(1, np.ceil(lengths / GRID_STEP).astype(int))
    s = np.concatenate(
        [knots[k] + lengths[k] * np.arange(counts[k]) / counts[k] for k in range(len(lengths))]
        + [knots[-1:]]
    )
    piece_of_interval = np.repeat(np.arange(len(lengths)), counts)
    d = directions[piece_of_interval]  # (N-1, nq)
    ds = np.diff(s)
    with np.errstate(divide="ignore"):
        v_joint = np.min(vmax / np.abs(d), axis=1)
        a_path = np.min(PROFILE_SHARE * amax / np.abs(d), axis=1)
    positions = waypoints[piece_of_interval] + d * (s[:-1] - knots[piece_of_interval])[:, None]
    positions = np.vstack([positions, waypoints[-1:]])
    tcp = robot.tcp_positions(positions)
    tcp_rate = np.linalg.norm(np.diff(tcp, axis=0), axis=1) / ds
    with np.errstate(divide="ignore"):
        v_tcp = np.where(tcp_rate > 1e-12, cap * TCP_CAP_MARGIN / tcp_rate, np.inf)
    x_interval = np.minimum(v_joint, v_tcp) ** 2  # sdot^2 bound inside each interval
    x_max = np.minimum(np.append(x_interval, np.inf), np.insert(x_interval, 0, np.inf))
    x_max[0] = x_max[-1] = 0.0
    corner_grid = np.cumsum(np.concatenate([[0], counts]))[1:-1]
    if len(corner_grid):
        change = np.abs(directions[1:] - directions[:-1])
        with np.errstate(divide="ignore"):
            jump = (1.0 - PROFILE_SHARE) * amax * options.corner_period
            corner = np.min(jump / change, axis=1)
        x_max[corner_grid] = np.minimum(x_max[corner_grid], corner**2)

    # Forward pass x[j+1] <= x[j] + 2 a ds, as a running minimum; then the same backward.
    x = _forward_backward(x_max, 2.0 * a_path * ds)
    sdot = np.sqrt(np.maximum(x, 0.0))
    dt = 2.0 * ds / np.maximum(sdot[:-1] + sdot[1:], 1e-12)
    t = np.concatenate([[0.0], np.cumsum(dt)])
    return PiecewiseTrajectory(names, waypoints, knots, s, sdot, t)


def joint_trajectory_message(
    joint_names: Sequence[str],
    times: np.ndarray,
    positions: np.ndarray,
    velocities: np.ndarray,
    accelerations: np.ndarray,
) -> Dict[str, Any]:
    """A trajectory_msgs/JointTrajectory-shaped dict (header left to the bridge)."""
    points = [trajectory_point(positions[k].tolist(), float(times[k]), velocities[k].tolist(),
                               accelerations[k].tolist()) for k in range(len(times))]
    return {"joint_names": list(joint_names), "points": points}


