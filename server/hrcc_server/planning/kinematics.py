"""Inverse kinematics for the arm on its linear unit (7 axes, one redundant).

Damped least squares on the 6-D pose error (pinocchio's log map and its Jacobian), with the rail
weighted heavier than the arm joints so the arm does the fine work, joint limits enforced on
every step, and several seeds: the current state first, then rail positions around the target
with A1 turned toward it, then random ones. Among the solutions found the one nearest the current
state wins. Failures come back as ``IKResult(ok=False, reason=...)``, never as exceptions.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, List, Optional, Sequence

import numpy as np
import pinocchio as pin
from hrcc.frames import rotation_angle

from ..collision import se3
from .robot import RobotModel

POSITION_TOLERANCE = 1e-5  # m
ROTATION_TOLERANCE = 1e-4  # rad
TWO_PI = 2.0 * math.pi


@dataclass
class IKResult:
    ok: bool
    q: Optional[np.ndarray] = None
    reason: str = ""
    position_error: float = math.inf
    rotation_error: float = math.inf
    seeds_tried: int = 0
    solutions: List[np.ndarray] = field(default_factory=list, repr=False)


@dataclass
class IKOptions:
    max_iterations: int = 100
    damping: float = 1e-4
    rail_weight: float = 4.0  # the rail moves 1/4 as much as an arm joint for the same error
    max_step: float = 0.4  # rad (or m) per iteration
    random_seeds: int = 12
    wanted_solutions: int = 4  # stop searching once this many distinct solutions were found
    joint_weights: Optional[np.ndarray] = None  # distance metric for "nearest the current"


class InverseKinematics:
    """IK for one robot; reuses its pinocchio data between calls."""

    def __init__(self, robot: RobotModel, options: Optional[IKOptions] = None) -> None:
        self.robot = robot
        self.options = options or IKOptions()
        self.model = robot.model
        self.data = robot.model.createData()
        self.fid = robot.frame_ids["tcp"]
        weights = np.ones(robot.nq)
        if robot.rail_index is not None:
            weights[robot.rail_index] = self.options.rail_weight
        self._inverse_weights = 1.0 / weights
        self.distance_weights = (
            self.options.joint_weights if self.options.joint_weights is not None else
            _default_distance_weights(robot)
        )

    def solve(
        self,
        target: np.ndarray,
        seed: Sequence[float],
        accept: Optional[Callable[[np.ndarray], Optional[str]]] = None,
        rng: Optional[np.random.Generator] = None,
        rail: Optional[float] = None,
    ) -> IKResult:
        """A configuration putting the TCP at ``target`` (4x4, world), nearest ``seed``.

        ``accept(q)`` may reject a solution by returning a reason (a collision, say); the
        result then reports the last reason when nothing is accepted. ``rail`` fixes the
        linear unit at that position.
        """
        robot = self.robot
        target = np.asarray(target, dtype=float)
        if target.shape != (4, 4) or not np.all(np.isfinite(target)):
            return IKResult(False, reason="invalid target: expected a finite 4x4 pose")
        seed = np.asarray(seed, dtype=float)
        distance, beyond = robot.reach.excess(target[:3, 3])
        if beyond > 0:
            return IKResult(
                False,
                reason=f"unreachable: {distance:.2f} m from the nearest shoulder position, "
                f"{beyond:.2f} m beyond the arm's reach of {robot.reach.length:.2f} m",
            )
        rng = rng or np.random.default_rng(0)
        goal = se3(target)
        best: Optional[IKResult] = None
        rejection = ""
        solutions: List[np.ndarray] = []
        tried = 0
        for start in self._seeds(target, seed, rng, rail):
            tried += 1
            q, pos_err, rot_err = self._converge(goal, start, rail)
            if best is None or pos_err + rot_err < best.position_error + best.rotation_error:
                best = IKResult(False, q, "", pos_err, rot_err)
            if pos_err > POSITION_TOLERANCE or rot_err > ROTATION_TOLERANCE:
                continue
            q = self._unwrap_toward(q, seed)
            if any(np.allclose(q, s, atol=1e-3) for s in solutions):
                continue
            if accept is not None:
                reason = accept(q)
                if reason:
                    rejection = reason
                    continue
            solutions.append(q)
            if len(solutions) >= self.options.wanted_solutions:
                break
        if solutions:
            chosen = min(solutions, key=lambda s: self.cost(s, seed, target))
            pos, rot = self._error(goal, chosen)
            return IKResult(True, chosen, "", pos, rot, tried, solutions)
        if rejection:
            return IKResult(False, None, f"no acceptable IK solution: {rejection}",
                            seeds_tried=tried)
        pos = best.position_error if best else math.inf
        rot = best.rotation_error if best else math.inf
        return IKResult(
            False,
            None,
            f"no IK solution within joint limits after {tried} seeds "
            f"(closest: {pos * 1000:.1f} mm, {math.degrees(rot):.2f} deg away)",
            pos,
            rot,
            tried,
        )

    def distance(self, a: np.ndarray, b: np.ndarray) -> float:
        return float(np.linalg.norm((a - b) * self.distance_weights))

    def cost(self, q: np.ndarray, reference: np.ndarray, target: np.ndarray) -> float:
        """Nearness to ``reference``, plus a penalty for reaching back over the arm's own base
        (a valid but awkward posture that makes every later motion long)."""
        cost = self.distance(q, reference)
        ri = self.robot.rail_index
        if ri is None:
            return cost
        a1 = q[ri + 1]
        forward = np.array([math.cos(a1), -math.sin(a1)])  # A1 turns about -z
        reach = target[:2, 3] - np.array([q[ri], 0.0])
        if float(forward @ reach) < 0.0:
            cost += 5.0
        return cost

    # -- internals ---------------------------------------------------------------------------

    def _seeds(self, target, seed, rng, rail):
        robot = self.robot
        lower, upper = robot.limits.lower, robot.limits.upper
        yield np.clip(seed, lower, upper)
        ri = robot.rail_index
        if ri is not None:
            a1 = ri + 1
            for offset in (0.0, -0.6, 0.6, -1.2, 1.2):
                q = np.clip(seed.copy(), lower, upper)
                q[ri] = np.clip(target[0, 3] + offset if rail is None else rail,
                                lower[ri], upper[ri])
                # A1 turns about -z (KUKA): positive A1 swings the arm clockwise seen from above.
                q[a1] = -math.atan2(target[1, 3], target[0, 3] - q[ri])
                yield q
                if rail is not None:
                    break
        for _ in range(self.options.random_seeds):
            q = rng.uniform(lower, upper)
            if ri is not None:
                q[ri] = np.clip(target[0, 3] + rng.uniform(-1.0, 1.0), lower[ri], upper[ri])
                if rail is not None:
                    q[ri] = rail
            yield q

    def _error(self, goal: pin.SE3, q: np.ndarray):
        current = self._tcp(q)
        position = float(np.linalg.norm(current.translation - goal.translation))
        return position, rotation_angle(current.rotation, goal.rotation)

    def _converge(self, goal: pin.SE3, q: np.ndarray, rail: Optional[float]):
        model, data, fid = self.model, self.data, self.fid
        lower, upper = self.robot.limits.lower, self.robot.limits.upper
        weights = self._inverse_weights.copy()
        if rail is not None and self.robot.rail_index is not None:
            weights[self.robot.rail_index] = 0.0  # held exactly where asked
        opts = self.options
        damping = opts.damping * np.eye(6)
        q = q.copy()
        for _ in range(opts.max_iterations):
            current_T_goal = self._tcp(q).actInv(goal)
            error = pin.log6(current_T_goal).vector
            linear, angular = error[:3], error[3:]  # (what np.linalg.norm computes, cheaper)
            if (math.sqrt(linear @ linear) < POSITION_TOLERANCE * 0.1
                    and math.sqrt(angular @ angular) < ROTATION_TOLERANCE * 0.1):
                break
            jac = pin.computeFrameJacobian(model, data, q, fid, pin.ReferenceFrame.LOCAL)
            jac = pin.Jlog6(current_T_goal.inverse()) @ jac
            jw = jac * weights
            step = weights * (jac.T @ np.linalg.solve(jw @ jac.T + damping, error))
            largest = float(np.abs(step).max())
            if largest > opts.max_step:
                step *= opts.max_step / largest
            q = np.minimum(np.maximum(q + step, lower), upper)  # np.clip, without its overhead
        position, rotation = self._error(goal, q)
        return q, position, rotation

    def _tcp(self, q: np.ndarray) -> pin.SE3:
        """The TCP's world pose at ``q``: the joints' placements, then that one frame's."""
        pin.forwardKinematics(self.model, self.data, q)
        return pin.updateFramePlacement(self.model, self.data, self.fid)

    def _unwrap_toward(self, q: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Shift joints with more than a full turn of range by 2 pi toward ``reference``."""
        lower, upper = self.robot.limits.lower, self.robot.limits.upper
        out = q.copy()
        for i in range(len(q)):
            if upper[i] - lower[i] <= TWO_PI or i == self.robot.rail_index:
                continue
            for shift in (-TWO_PI, TWO_PI):
                candidate = out[i] + shift
                if lower[i] <= candidate <= upper[i] and abs(candidate - reference[i]) < abs(
                    out[i] - reference[i]
                ):
                    out[i] = candidate
        return out


def _default_distance_weights(robot: RobotModel) -> np.ndarray:
    # Big axes cost more to move than wrist axes; a metre of rail counts like a radian of A1.
    weights = np.ones(robot.nq)
    offset = 0 if robot.rail_index is None else 1
    arm = [2.0, 2.0, 1.5, 0.6, 0.6, 0.4]
    for k, w in enumerate(arm[: robot.nq - offset]):
        weights[offset + k] = w
    return weights
