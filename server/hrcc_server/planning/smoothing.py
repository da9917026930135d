"""Smoothing a validated joint path into C2 curves, re-validated at the same 1 cm guarantee.

Every corner of the waypoint path is blended: a clamped cubic B-spline whose control polygon is
the path itself with two more points on each piece, ``d`` before and after each corner
(``..., P_i - d u_in, P_i, P_i + d u_out, ...``). Four consecutive control points on one piece
make that stretch of the curve exactly the validated straight piece; near a corner the curve
stays in the convex hull of the corner's control points (so within the joint limits, a box).
The curve is C2 (continuous acceleration along it), so the robot flows through the corner with
bounded jerk instead of stopping.

A blend is kept only if the curve, checked so that no point of the robot or the held item moves
more than ``resolution`` between checked states (the same bound as ``MotionChecker``), is
collision-free; a colliding blend is shrunk and checked again, and after ``SHRINKS`` tries that
corner stays sharp: the path is split there and the robot stops at the waypoint, as the
piecewise path it was validated as.
"""

from __future__ import annotations

import math
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from scipy.interpolate import BSpline, CubicSpline, make_lsq_spline

# Of each neighbouring piece a corner blend may reach along: a third keeps the control points
# evenly spaced along pieces of equal length (dense Cartesian waypoints stay a smooth line).
BLEND_SHARE = 1.0 / 3.0
SHRINK = 0.3  # a colliding blend is shrunk by this factor ...
SHRINKS = 2  # ... this many times, then its corner stays sharp
FINE_PER_SPAN = 24  # curve samples per spline span to measure how far the robot sweeps
SWEEP_SLACK = 1.05  # the fine polyline underestimates the sweep a little
# m: how far (a bound over every robot and held point) dense waypoints may be left off the
# path before blending. Straight-line waypoints come from IK solves a fraction of a millimetre
# apart from the exact line; blended as they are, those wiggles would cost jerk, not accuracy.
THIN_TOLERANCE = 0.001
KNOT_RATIO = 3.0  # the most one span's knot interval may exceed its neighbour's
FIT_FROM = 5  # waypoints from which a least-squares fit is tried first


class Curve:
    """A clamped cubic B-spline from the first waypoint to the last, called by its normalized
    joint-space arc length ``s`` in [0, 1]: ``curve(s, order)`` is q or its ``order``-th
    derivative in s. By arc length, only the path's own bends show in those derivatives (not
    how fast the spline happens to run through its knots), which is what timing needs."""

    def __init__(self, control: np.ndarray, breaks: Optional[np.ndarray] = None) -> None:
        control = np.asarray(control, dtype=float)
        self.control = control
        self.spans = len(control) - 3
        if breaks is None:
            # Span j (control points j..j+3) as long as its middle leg: the spline's own
            # parameter u roughly proportional to arc length; but no span more than
            # KNOT_RATIO times as long as the next (a short corner blend beside a long piece
            # would otherwise bend hundreds of times tighter than the blend).
            legs = np.linalg.norm(np.diff(control, axis=0), axis=1)[1:-1] + 1e-12
            steps = np.abs(np.arange(len(legs))[:, None] - np.arange(len(legs))[None, :])
            legs = np.min(legs[None, :] * KNOT_RATIO ** steps, axis=1)
            breaks = np.concatenate([[0.0], np.cumsum(legs)]) / np.sum(legs)
            breaks[-1] = 1.0
        self.breaks = breaks
        knots = np.concatenate([[0.0] * 3, breaks, [1.0] * 3])
        self._orders = [BSpline(knots, control, 3, extrapolate=False)]
        for _ in range(3):
            self._orders.append(self._orders[-1].derivative())
        u, q, arc = self._sampled(np.full(self.spans, FINE_PER_SPAN))
        # u(s) is fit through these samples: a span far longer than its neighbours, with as
        # few samples, makes that fit ring (a bend where the path is straight). Its samples
        # are made about as far apart as the mean.
        span_arc = np.diff(arc[::FINE_PER_SPAN])
        counts = np.maximum(FINE_PER_SPAN, np.ceil(
            span_arc / (arc[-1] / len(arc)) - 1e-9).astype(int))
        if np.any(counts > FINE_PER_SPAN):
            u, q, arc = self._sampled(counts)
        self.arc_length = float(arc[-1])
        self._fine = (arc / arc[-1], q)
        self.span_starts = arc[np.concatenate([[0], np.cumsum(counts)[:-1]])] / arc[-1]
        self._u_of = CubicSpline(arc / arc[-1], u)  # u(s): smooth, increasing
        self._u_orders = [self._u_of.derivative(k) for k in (1, 2, 3)]

    def _sampled(self, counts: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(u, q(u), arc length to each) with ``counts[j]`` samples in span j, the end too."""
        breaks = self.breaks
        u = np.append(np.concatenate([
            breaks[j] + (breaks[j + 1] - breaks[j]) * np.arange(n) / n
            for j, n in enumerate(counts)]), 1.0)
        q = self._orders[0](u)
        arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(q, axis=0), axis=1))])
        return u, q, arc

    def __call__(self, s, order: int = 0) -> np.ndarray:
        s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
        u = np.clip(self._u_of(s), 0.0, 1.0)
        if order == 0:  # the ends exactly (the validated endpoints, not rounding near them)
            out = self._orders[0](u)
            out = np.where((s <= 0.0)[..., None], self.control[0], out)
            return np.where((s >= 1.0)[..., None], self.control[-1], out)
        d = [self._orders[k](u) for k in range(1, order + 1)]
        v = [self._u_orders[k](s)[..., None] for k in range(order)]
        if order == 1:
            return d[0] * v[0]
        if order == 2:
            return d[1] * v[0] ** 2 + d[0] * v[1]
        return d[2] * v[0] ** 3 + 3 * d[1] * v[0] * v[1] + d[0] * v[2]

    @property
    def start(self) -> np.ndarray:
        return self.control[0]

    @property
    def end(self) -> np.ndarray:
        return self.control[-1]

    @property
    def pieces(self) -> int:
        """Waypoint pieces it rounds: 3 spans per piece, less the two the clamped ends save."""
        return (self.spans + 2) // 3

    @property
    def straight(self) -> bool:
        """A single piece: the validated straight motion itself."""
        return self.spans == 1

    def span_of(self, s: float) -> int:
        u = float(self._u_of(s))
        return int(np.clip(np.searchsorted(self.breaks, u, side="right") - 1, 0,
                           self.spans - 1))

    def fine(self) -> Tuple[np.ndarray, np.ndarray]:
        """(s, q(s)) densely: at least FINE_PER_SPAN samples per span."""
        return self._fine

    def length(self) -> float:
        """Joint-space arc length."""
        return self.arc_length


def distinct(path: np.ndarray) -> np.ndarray:
    """The waypoints without repeats (a repeated point has no direction to blend)."""
    path = np.asarray(path, dtype=float)
    keep = [0]
    for k in range(1, len(path)):
        if np.linalg.norm(path[k] - path[keep[-1]]) > 1e-9:
            keep.append(k)
    return path[keep]


def corner_curves(waypoints: np.ndarray, blends: Sequence[float]) -> List[Tuple[Curve, int]]:
    """(curve, index of its first waypoint) for each run of blended corners; ``blends[i]`` is the
    blend length at waypoint i (0 at both ends and at a sharp corner, where a run ends)."""
    lengths = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    units = np.diff(waypoints, axis=0) / lengths[:, None]
    runs, first = [], 0
    for k in range(1, len(waypoints)):
        if k == len(waypoints) - 1 or blends[k] <= 0:
            control = [waypoints[first]]
            for i in range(first, k):  # piece i: P_i -> P_{i+1}
                lead = blends[i] if i > first else lengths[i] / 3
                trail = blends[i + 1] if i + 1 < k else lengths[i] / 3
                control += [waypoints[i] + lead * units[i],
                            waypoints[i + 1] - trail * units[i], waypoints[i + 1]]
            runs.append((Curve(np.array(control)), first))
            first = k
    return runs


def sharp_curves(path: np.ndarray) -> List[Curve]:
    """The path as it is, piece by piece (each a straight curve, stopping at every corner)."""
    waypoints = distinct(path)
    if len(waypoints) < 2:
        return []
    return [curve for curve, _ in corner_curves(waypoints, np.zeros(len(waypoints)))]


def curve_states(curve: Curve, radii: np.ndarray, resolution: float
                 ) -> Tuple[np.ndarray, np.ndarray]:
    """(u, states) along ``curve`` so no robot or held point moves more than ``resolution``
    between two of them (``radii``: ``motion.sweep_radii``), the end included, not the start."""
    u, q = curve.fine()
    sweep = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(q, axis=0)) @ radii)])
    count = max(1, int(math.ceil(SWEEP_SLACK * sweep[-1] / resolution)))
    at = np.interp(np.linspace(0.0, sweep[-1], count + 1)[1:], sweep, u)
    at[-1] = 1.0
    return at, curve(at)


def fitted(waypoints: np.ndarray, radii: np.ndarray, tolerance: float, robot
           ) -> Optional[Curve]:
    """A least-squares cubic B-spline through dense waypoints (few control points, so its
    bends are smooth), from the first to the last exactly, no waypoint further than
    ``tolerance`` off (``|dq| @ radii``) and its control points within the joint limits (so
    the curve is); None when no such fit has fewer spans than the waypoints."""
    chords = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    x = np.concatenate([[0.0], np.cumsum(chords)]) / np.sum(chords)
    x[-1] = 1.0  # not 1 + 2e-16: the fit refuses a point beyond its knots
    weights = np.ones(len(x))
    weights[[0, -1]] = 1e6
    spans = 1
    while spans < len(waypoints) // 2:
        breaks = np.linspace(0.0, 1.0, spans + 1)
        knots = np.concatenate([[0.0] * 3, breaks, [1.0] * 3])
        try:
            control = make_lsq_spline(x, waypoints, knots, k=3, w=weights).c.copy()
        except (ValueError, np.linalg.LinAlgError):
            return None
        control[0], control[-1] = waypoints[0], waypoints[-1]
        spline = BSpline(knots, control, 3)
        if np.max(np.abs(spline(x) - waypoints) @ radii) <= tolerance:
            lower, upper = robot.limits.lower, robot.limits.upper
            if np.all(control >= lower) and np.all(control <= upper):
                return Curve(control, breaks)
            return None
        spans *= 2
    return None


def thinned(waypoints: np.ndarray, radii: np.ndarray, tolerance: float) -> np.ndarray:
    """The waypoints a straight joint motion cannot skip within ``tolerance`` (Ramer-Douglas-
    Peucker, the deviation measured as ``|dq| @ radii``, a bound of how far any point moves)."""
    keep = np.zeros(len(waypoints), dtype=bool)
    keep[[0, -1]] = True
    stack = [(0, len(waypoints) - 1)]
    while stack:
        a, b = stack.pop()
        if b - a < 2:
            continue
        chord = waypoints[b] - waypoints[a]
        inner = waypoints[a + 1:b] - waypoints[a]
        t = np.clip(inner @ chord / max(float(chord @ chord), 1e-18), 0.0, 1.0)
        deviation = np.abs(inner - t[:, None] * chord) @ radii
        worst = int(np.argmax(deviation))
        if deviation[worst] > tolerance:
            keep[a + 1 + worst] = True
            stack += [(a, a + 1 + worst), (a + 1 + worst, b)]
    return waypoints[keep]


def smooth_path(checker, path: np.ndarray) -> List[Curve]:
    """The validated ``path`` with its corners blended where the blend is collision-free in
    ``checker``'s scene (a ``motion.MotionChecker``), as rest-to-rest curves: dense waypoints
    thinned first (``THIN_TOLERANCE``) if the thinned curve is collision-free as a whole."""
    waypoints = distinct(path)
    if len(waypoints) < 2:
        return []
    if len(waypoints) > FIT_FROM:
        fit = fitted(waypoints, checker.radii, THIN_TOLERANCE, checker.scene.robot)
        if fit is not None and _collision_free(fit, checker):
            return [fit]
    thin = thinned(waypoints, checker.radii, THIN_TOLERANCE)
    if len(thin) < len(waypoints):
        blends = np.zeros(len(thin))
        blends[1:-1] = _blends(thin)
        runs = corner_curves(thin, blends)
        if all(_collision_free(curve, checker) for curve, _ in runs):
            return [curve for curve, _ in runs]
    return _blended(checker, waypoints)


def _blends(waypoints: np.ndarray) -> np.ndarray:
    """The largest blend at each interior corner."""
    lengths = np.linalg.norm(np.diff(waypoints, axis=0), axis=1)
    return BLEND_SHARE * np.minimum(lengths[:-1], lengths[1:])


def _collision_free(curve: Curve, checker) -> bool:
    _, states = curve_states(curve, checker.radii, checker.resolution)
    return checker.first_collision(states) is None


def _blended(checker, waypoints: np.ndarray) -> List[Curve]:
    """The corners of the validated waypoints blended, each shrunk until its blend is free."""
    blends = np.zeros(len(waypoints))
    blends[1:-1] = _blends(waypoints)
    tries = np.zeros(len(waypoints), dtype=int)
    checked: Dict[tuple, bool] = {}
    while True:
        runs = corner_curves(waypoints, blends)
        hit = _first_hit(runs, checker, blends, checked)
        if hit is None:
            return [curve for curve, _ in runs]
        tries[hit] += 1
        blends[hit] = 0.0 if tries[hit] > SHRINKS else blends[hit] * SHRINK


def _first_hit(runs, checker, blends: np.ndarray, checked: Dict[tuple, bool]
               ) -> Optional[int]:
    """The corner (waypoint index) whose blend collides first, or None when all are free."""
    for curve, first in runs:
        if curve.straight:
            continue
        key = (first, tuple(blends[first:first + curve.pieces + 1]))
        if checked.get(key):
            continue
        at, states = curve_states(curve, checker.radii, checker.resolution)
        index = checker.first_collision(states)
        if index is None:
            checked[key] = True
            continue
        span = curve.span_of(float(at[index]))
        # Spans 3i..3i+2 after the run's first waypoint: 3i lies on piece i (straight, never
        # the culprit), 3i+1 and 3i+2 round corner i+1.
        corner = first + (span + 2) // 3 if span % 3 else first + span // 3
        return min(max(corner, first + 1), first + curve.pieces - 1)
    return None
