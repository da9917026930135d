"""Deviation adaptation: where a Target should go, given how the site was actually built.

Two kinds, as in the paper (section 3.2.2):

* **parent deviation** — the Target's parent (the wall frame a panel is screwed to) was built
  off its design. With the parent's as-designed pose T_D and its detected as-built pose T_B the
  deviation is ``T_D^B = T_B · T_D⁻¹`` and the Target's suggested pose ``T_t = T_D^B · D_t``
  (D_t: the Target's designed pose). The Target keeps its place *relative to its parent*.
* **nearby-object deviation** — the Target at its planned pose would collide with (or come
  closer than a tolerance to) an as-built object that is not where the design put it (the stud
  of the block case). The suggestion moves the Target along the direction that object deviated,
  by the smallest distance that restores the designed clearance, found by bisection on
  mesh distances (the server's collision layer, ``collision.py``).

Poses are 4x4 world transforms of a component's pose indicator (its GripFrame). Every
suggestion carries its reason and the numbers for the human to judge.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from hrcc.frames import frame_data_from_matrix, invert, rotation_angle, translation_matrix
from hrcc.model import MeshData

from .collision import mesh_distance, penetrates

DEFAULT_TOLERANCE = 0.002  # m: closer than this to an as-built object counts as a conflict
MAX_NEARBY_ROUNDS = 6  # one offset can create a new conflict with another object
MAX_OFFSET = 0.5  # m: a nearby object that needs more is no deviation to adapt to
DESIGNED_CONTACT = 1e-4  # m: a designed gap smaller than this is a contact
UNCERTAINTY_SIGMAS = 3.0  # how sure a deviation, and a gap, must be


def parent_deviation(designed: np.ndarray, as_built: np.ndarray) -> np.ndarray:
    """T_D^B = T_B · T_D⁻¹: the rigid motion that takes the designed parent onto the built one."""
    return np.asarray(as_built, float) @ invert(np.asarray(designed, float))


def adapt_to_parent(target_design: np.ndarray, parent_design: np.ndarray,
                    parent_as_built: np.ndarray) -> np.ndarray:
    """T_t = T_D^B · D_t."""
    return parent_deviation(parent_design, parent_as_built) @ np.asarray(target_design, float)


def deviation_size(transform: np.ndarray) -> tuple[float, float]:
    """Translation (m) and rotation angle (deg) of a rigid transform."""
    return float(np.linalg.norm(transform[:3, 3])), math.degrees(rotation_angle(transform))


@dataclass
class Obstacle:
    """An as-built object the Target must keep clear of.

    ``expected_mesh`` is where the design expects it now (its designed pose, moved by its
    parent's deviation when it has a detected parent); ``deviation`` is how far its pose
    indicator is from that expectation. Objects within the tolerance of their expectation are
    not obstacles: the design's own contacts (a panel beside the last one) are no conflict.
    """

    name: str
    mesh: MeshData  # in the world, at its as-built pose
    expected_mesh: MeshData
    deviation: np.ndarray  # (3,) m
    position_covariance: np.ndarray | None = None  # 3x3 m^2 of its detected pose, if known

    def significant_deviation(self, sigmas: float = UNCERTAINTY_SIGMAS) -> np.ndarray:
        """The deviation without its components that perception cannot tell from zero
        (within ``sigmas`` of its uncertainty on that world axis): a stud seen 3 mm low
        within a 4 mm 3-sigma did not sink into the floor, and the Target must not follow."""
        deviation = np.asarray(self.deviation, float)
        if self.position_covariance is None:
            return deviation
        std = np.sqrt(np.clip(np.diag(self.position_covariance), 0.0, None))
        out = np.where(np.abs(deviation) > sigmas * std, deviation, 0.0)
        # all of it within the noise, yet beyond the tolerance: keep its main axis only
        if not out.any():
            axis = int(np.argmax(np.abs(deviation)))
            out[axis] = deviation[axis]
        return out


@dataclass
class Suggestion:
    """A suggested installation pose for one Target and why."""

    target: str
    frame: np.ndarray  # world_T_indicator
    design_frame: np.ndarray
    reasons: list[str] = field(default_factory=list)
    parent: str | None = None
    parent_deviation: np.ndarray | None = None
    offset: np.ndarray = field(default_factory=lambda: np.zeros(3))
    clearance: float | None = None  # to the nearest as-built obstacle after the offset (m)
    conflicts: list[str] = field(default_factory=list)
    unresolved: list[str] = field(default_factory=list)  # conflicts no offset clears
    # obstacles whose 3-sigma uncertainty along the offset exceeds the designed gap: the
    # placement may touch them; more views (or a look by hand) before accepting
    uncertain: list[str] = field(default_factory=list)

    @property
    def reason(self) -> str:
        return "; ".join(self.reasons) if self.reasons else "as designed: no deviation found"

    def to_msg(self) -> dict[str, Any]:
        msg: dict[str, Any] = {
            "target": self.target,
            "frame": frame_data_from_matrix(self.frame),
            "design_frame": frame_data_from_matrix(self.design_frame),
            "reason": self.reason,
            "parent": self.parent or "",
            "offset_m": [float(v) for v in self.offset],
            "clearance_m": self.clearance,
            "conflicts": list(self.conflicts),
            "unresolved": list(self.unresolved),
            "uncertain": list(self.uncertain),
        }
        if self.parent_deviation is not None:
            moved, turned = deviation_size(self.parent_deviation)
            msg["parent_deviation"] = {"matrix": self.parent_deviation.tolist(),
                                       "translation_m": moved, "rotation_deg": turned}
        return msg


def _gap(target: MeshData, obstacle: MeshData, shift: np.ndarray | None = None) -> float:
    """Distance from ``target`` (translated by ``shift``) to ``obstacle``; 0 when they touch."""
    return mesh_distance(target, obstacle, None if shift is None else translation_matrix(shift))


def _direction(target: MeshData, obstacle: Obstacle) -> np.ndarray:
    direction = obstacle.significant_deviation()
    if np.linalg.norm(direction) < 1e-9:  # it did not move: push straight away from it
        direction = centroid(target) - centroid(obstacle.mesh)
    norm = np.linalg.norm(direction)
    return direction / norm if norm > 1e-9 else np.array([0.0, 0.0, 1.0])


def _restored(target: MeshData, obstacle: Obstacle, shift: np.ndarray, wanted: float,
              tolerance: float) -> bool:
    """The designed gap is back (a designed contact: apart again, by at most the bisection's
    resolution). A gap below the conflict tolerance is still a gap: a block designed 1 mm from
    the stud goes back to 1 mm, not into contact."""
    if wanted > DESIGNED_CONTACT:
        return _gap(target, obstacle.mesh, shift) >= wanted
    return _gap(target, obstacle.mesh, shift) > 0.0


def in_conflict(target: MeshData, obstacle: Obstacle, wanted: float,
                tolerance: float = DEFAULT_TOLERANCE, frame: np.ndarray | None = None) -> bool:
    """Mesh collision with a tolerance: closer than ``tolerance`` where the design left a gap,
    or deeper than it where the design has the two touch (``target`` shrunk along the axes of
    ``frame``, its pose indicator; None: the world axes). Touching along a shared face (a panel
    beside the last one) is no conflict."""
    if wanted > tolerance:
        return _gap(target, obstacle.mesh) < tolerance
    return penetrates(target, obstacle.mesh, tolerance, frame)


def clearing_offset(target: MeshData, obstacle: Obstacle, wanted: float,
                    tolerance: float = DEFAULT_TOLERANCE, max_offset: float = MAX_OFFSET,
                    resolution: float = 1e-5) -> tuple[np.ndarray, float] | None:
    """The smallest shift of ``target`` along the obstacle's deviation that restores the
    ``wanted`` (designed) gap, and the clearance reached; None when no shift up to
    ``max_offset`` does. Bisection on mesh distances (monotone for the convex parts of a
    building site: studs, blocks, panels)."""
    direction = _direction(target, obstacle)
    low, high = 0.0, max_offset
    if not _restored(target, obstacle, high * direction, wanted, tolerance):
        return None
    while high - low > resolution:
        mid = (low + high) / 2
        if _restored(target, obstacle, mid * direction, wanted, tolerance):
            high = mid
        else:
            low = mid
    shift = high * direction
    return shift, _gap(target, obstacle.mesh, shift)


def centroid(mesh: MeshData) -> np.ndarray:
    return np.asarray(mesh.vertices, float).mean(axis=0)


def suggest(
    target: str,
    design_frame: np.ndarray,
    design_mesh: MeshData,
    parent: str | None = None,
    parent_design: np.ndarray | None = None,
    parent_as_built: np.ndarray | None = None,
    obstacles: Sequence[Obstacle] = (),
    tolerance: float = DEFAULT_TOLERANCE,
    held_covariance: np.ndarray | None = None,
) -> Suggestion:
    """Parent deviation first (the Target follows its parent), then nearby-object offsets.
    ``held_covariance``: 3x3 m^2 of where the item will sit in the jaws (its stack's detected
    pose: the grasp takes it where perception put it), counted in the uncertainty check."""
    suggestion = Suggestion(target, np.asarray(design_frame, float).copy(),
                            np.asarray(design_frame, float))
    if parent and parent_design is not None and parent_as_built is not None:
        deviation = parent_deviation(parent_design, parent_as_built)
        moved, turned = deviation_size(deviation)
        suggestion.parent, suggestion.parent_deviation = parent, deviation
        if moved > 1e-6 or turned > 1e-4:
            suggestion.frame = deviation @ suggestion.frame
            suggestion.reasons.append(
                f"parent '{parent}' deviates {moved * 1000:.1f} mm, {turned:.2f} deg")
    placed = design_mesh.transformed(suggestion.frame @ invert(suggestion.design_frame))
    relevant = [o for o in obstacles if np.linalg.norm(o.deviation) > tolerance]
    # The gaps the design foresees, at the parent-adapted pose, before any offset.
    wanted = {o.name: mesh_distance(placed, o.expected_mesh) for o in relevant}
    for _ in range(MAX_NEARBY_ROUNDS):
        obstacle = _first_conflict(placed, suggestion.frame, relevant, wanted, tolerance)
        if obstacle is None:
            break
        cleared = clearing_offset(placed, obstacle, wanted[obstacle.name], tolerance)
        suggestion.conflicts.append(obstacle.name)
        relevant = [o for o in relevant if o is not obstacle]  # one offset per object
        if cleared is None:
            suggestion.unresolved.append(obstacle.name)
            suggestion.reasons.append(
                f"conflicts with '{obstacle.name}' (deviated "
                f"{np.linalg.norm(obstacle.deviation) * 1000:.1f} mm) and no offset up to "
                f"{MAX_OFFSET * 1000:.0f} mm along its deviation clears it: adjust the pose "
                "or install by hand")
            continue
        shift, clearance = cleared
        suggestion.offset = suggestion.offset + shift
        suggestion.frame = translation_matrix(shift) @ suggestion.frame
        placed = placed.transformed(translation_matrix(shift))
        suggestion.reasons.append(
            f"clears '{obstacle.name}' (deviated {np.linalg.norm(obstacle.deviation) * 1000:.1f}"
            f" mm) by an offset of {np.linalg.norm(shift) * 1000:.1f} mm, "
            f"clearance {clearance * 1000:.1f} mm")
    relevant = [o for o in obstacles if np.linalg.norm(o.deviation) > tolerance]
    if relevant:
        suggestion.clearance = min(mesh_distance(placed, o.mesh) for o in relevant)
    _check_uncertainty(suggestion, placed, obstacles, wanted, held_covariance)
    return suggestion


def _check_uncertainty(suggestion: Suggestion, placed: MeshData, obstacles: Sequence[Obstacle],
                       wanted: dict[str, float], held: np.ndarray | None = None) -> None:
    """Say so when the 3-sigma of the gap the Target keeps to an obstacle exceeds that gap:
    the suggestion then rests on luck. The gap is as uncertain as the obstacle's detected pose
    and the item's in the jaws (``held``) together. Along the gap: the way a deviated obstacle
    pushed the Target; for one where the design put it, the least certain direction."""
    for obstacle in obstacles:
        gap = mesh_distance(placed, obstacle.mesh)
        if obstacle.position_covariance is None or gap > 0.05:  # far objects do not matter
            continue
        covariance = obstacle.position_covariance + (0.0 if held is None else held)
        if obstacle.name in wanted:
            direction = _direction(placed, obstacle)
            sigma = math.sqrt(max(0.0, float(direction @ covariance @ direction)))
        else:
            sigma = math.sqrt(max(0.0, float(np.linalg.eigvalsh(covariance)[-1])))
        if UNCERTAINTY_SIGMAS * sigma > max(gap, wanted.get(obstacle.name, gap)):
            suggestion.uncertain.append(obstacle.name)
            what = f"'{obstacle.name}' is" if held is None else \
                f"'{obstacle.name}' and the item in the jaws are"
            suggestion.reasons.append(
                f"{what} known to {UNCERTAINTY_SIGMAS:.0f}σ = "
                f"{UNCERTAINTY_SIGMAS * sigma * 1000:.1f} mm along the gap, more than the "
                f"{gap * 1000:.1f} mm gap: take more views, or check the gap by hand")


def _first_conflict(placed: MeshData, frame: np.ndarray, obstacles: Sequence[Obstacle],
                    wanted: dict[str, float], tolerance: float) -> Obstacle | None:
    for obstacle in obstacles:
        if in_conflict(placed, obstacle, wanted[obstacle.name], tolerance, frame):
            return obstacle
    return None
