"""Resting on a support: a perceived object that stands on a known surface cannot be below it.

Perception locates an object by its tag: x, y and the yaw are what a tag tells well; height,
roll and pitch of a tall stud or a stack seen from 0.8 m carry the hand-eye and tag-angle
errors times the lever (a stud's tag 0.6 m above its foot, tilted 1°, puts the foot 10 mm off).
An object the design has standing on a fixed surface (the floor, a bench), perceived within
``SNAP_DISTANCE`` and ``SNAP_TILT`` of standing on it, is taken to stand on it: its roll and
pitch are the design's, its lowest point on the surface, its x, y and yaw perception's (kept
at its centre, where its tag is). Perceived farther off, it is left as seen: something is
really different (a stack on a pallet the model lacks, a knocked-over stud).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from hrcc.frames import rotation_matrix

SNAP_DISTANCE = 0.010  # m between the perceived lowest point and the surface
SNAP_TILT = math.radians(3.0)  # perceived tilt off the design's attitude


def rest_on_support(pose: np.ndarray, local_vertices: np.ndarray, attitude: np.ndarray,
                    supports: Iterable[np.ndarray]) -> np.ndarray | None:
    """``pose`` (world_T_object) moved to rest on the nearest support under it, or None.

    ``local_vertices``: the object's mesh in its own frame; ``attitude``: its 3x3 rotation as
    designed (only its tilt is used: the design's yaw gives way to perception's);
    ``supports``: world vertices of the fixed surfaces it may stand on (their top face: the
    highest z of each, under the object's centre)."""
    rotation = np.asarray(pose, float)[:3, :3]
    turn = rotation @ np.asarray(attitude, float).T  # perceived against designed
    if _tilt(turn) > SNAP_TILT:
        return None
    yaw = math.atan2(turn[1, 0] - turn[0, 1], turn[0, 0] + turn[1, 1])  # its twist about z
    upright = rotation_matrix((0.0, 0.0, 1.0), yaw)[:3, :3] @ attitude
    local = np.asarray(local_vertices, float)
    centre_local = local.mean(axis=0)
    centre = rotation @ centre_local + pose[:3, 3]
    out = np.eye(4)
    out[:3, :3] = upright
    out[:3, 3] = centre - upright @ centre_local
    lowest = float((local @ upright.T + out[:3, 3])[:, 2].min())
    top = _surface_under(centre, lowest, supports)
    if top is None:
        return None
    out[2, 3] += top - lowest
    return out


def _tilt(turn: np.ndarray) -> float:
    """Angle (rad) between the vertical and where ``turn`` takes it."""
    return math.acos(float(np.clip(turn[2, 2], -1.0, 1.0)))


def _surface_under(centre: np.ndarray, lowest: float,
                   supports: Iterable[np.ndarray]) -> float | None:
    """Height of the support top nearest ``lowest`` (within SNAP_DISTANCE) whose footprint
    holds ``centre``."""
    best = None
    for vertices in supports:
        low, high = vertices.min(axis=0), vertices.max(axis=0)
        if not (low[0] <= centre[0] <= high[0] and low[1] <= centre[1] <= high[1]):
            continue
        top = float(high[2])
        if abs(top - lowest) <= SNAP_DISTANCE and (best is None
                                                   or abs(top - lowest) < abs(best - lowest)):
            best = top
    return best
