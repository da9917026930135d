"""MoveIt's ROS 2 (jazzy) message layouts, built and read as rosbridge dicts.

Every response carries every field of its moveit_msgs definition (compas_fab's parsers index
them directly); requests are read leniently: a missing field takes MoveIt's default.
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import Any, Sequence

import numpy as np
from hrcc import ros_messages
from hrcc.ros_messages import header
from scipy.spatial.transform import Rotation

from ..ros_view import pose_msg

Msg = dict[str, Any]


class ErrorCode(IntEnum):
    """moveit_msgs/MoveItErrorCodes."""

    SUCCESS = 1
    FAILURE = 99999
    PLANNING_FAILED = -1
    INVALID_MOTION_PLAN = -2
    MOTION_PLAN_INVALIDATED_BY_ENVIRONMENT_CHANGE = -3
    CONTROL_FAILED = -4
    TIMED_OUT = -6
    PREEMPTED = -7
    START_STATE_IN_COLLISION = -10
    START_STATE_VIOLATES_PATH_CONSTRAINTS = -11
    GOAL_IN_COLLISION = -12
    GOAL_VIOLATES_PATH_CONSTRAINTS = -13
    GOAL_CONSTRAINTS_VIOLATED = -14
    INVALID_GROUP_NAME = -15
    INVALID_GOAL_CONSTRAINTS = -16
    INVALID_ROBOT_STATE = -17
    INVALID_LINK_NAME = -18
    INVALID_OBJECT_NAME = -19
    FRAME_TRANSFORM_FAILURE = -21
    START_STATE_INVALID = -26
    GOAL_STATE_INVALID = -27
    UNRECOGNIZED_GOAL_TYPE = -28
    CRASH = -29
    ABORT = -30
    NO_IK_SOLUTION = -31


class MoveItError(Exception):
    """A request MoveIt would refuse: answered with ``code`` and the message, never raised
    to the bridge."""

    def __init__(self, code: ErrorCode, message: str) -> None:
        super().__init__(message)
        self.code = code


SOURCE = "hrcc"


def error_code(code: ErrorCode = ErrorCode.SUCCESS, message: str = "") -> Msg:
    return {"val": int(code), "message": message, "source": SOURCE}


def seconds(value: Any, default: float) -> float:
    """A builtin_interfaces/Duration in either spelling (``sec``/``nanosec`` or ROS 1's
    ``secs``/``nsecs``, which compas_fab sends)."""
    if not isinstance(value, dict):
        return default
    total = ros_messages.seconds_of(value)
    return total if total > 0 else default


def matrix_from_pose(pose: Any) -> np.ndarray:
    """4x4 from geometry_msgs/Pose; a zero quaternion (an unset pose) is the identity."""
    if not isinstance(pose, dict):
        raise MoveItError(ErrorCode.INVALID_GOAL_CONSTRAINTS, "pose must be an object")
    p, o = pose.get("position") or {}, pose.get("orientation") or {}
    try:
        xyz = [float(p.get(k, 0.0)) for k in "xyz"]
        quat = [float(o.get(k, 0.0)) for k in "xyzw"]
    except (TypeError, ValueError, AttributeError):
        raise MoveItError(ErrorCode.INVALID_GOAL_CONSTRAINTS,
                          "pose fields must be numbers") from None
    if not all(math.isfinite(v) for v in xyz + quat):
        raise MoveItError(ErrorCode.INVALID_GOAL_CONSTRAINTS, "pose fields must be finite")
    out = np.eye(4)
    if np.linalg.norm(quat) > 1e-12:
        out[:3, :3] = Rotation.from_quat(quat).as_matrix()
    out[:3, 3] = xyz
    return out


def pose_stamped(matrix: np.ndarray, frame_id: str = "world") -> Msg:
    return {"header": header(frame_id), "pose": pose_msg(matrix)}


def joint_state(names: Sequence[str], positions: Sequence[float]) -> Msg:
    return ros_messages.joint_state(names, positions, frame_id="world")


def multi_dof_joint_state() -> Msg:
    return {"header": header(), "joint_names": [], "transforms": [], "twist": [], "wrench": []}


def robot_state(names: Sequence[str], q: Sequence[float],
                attached: Sequence[Msg] = ()) -> Msg:
    return {"joint_state": joint_state(names, q), "multi_dof_joint_state": multi_dof_joint_state(),
            "attached_collision_objects": list(attached), "is_diff": False}


def joint_positions(state: Any, names: Sequence[str], base: np.ndarray) -> np.ndarray:
    """q from a moveit_msgs/RobotState: the named joints set, the others kept from ``base``."""
    q = np.array(base, dtype=float)
    if not state:
        return q
    if not isinstance(state, dict):
        raise MoveItError(ErrorCode.INVALID_ROBOT_STATE, "robot_state must be an object")
    joints = state.get("joint_state") or {}
    given, values = joints.get("name") or [], joints.get("position") or []
    if len(given) != len(values):
        raise MoveItError(ErrorCode.INVALID_ROBOT_STATE,
                          f"joint_state has {len(given)} names and {len(values)} positions")
    index = {name: i for i, name in enumerate(names)}
    for name, value in zip(given, values):
        if name in index:
            try:
                q[index[name]] = float(value)
            except (TypeError, ValueError):
                raise MoveItError(ErrorCode.INVALID_ROBOT_STATE,
                                  f"joint {name}: position {value!r} is not a number") from None
    if not np.all(np.isfinite(q)):
        raise MoveItError(ErrorCode.INVALID_ROBOT_STATE, "joint positions must be finite")
    return q


def joint_trajectory(names: Sequence[str], points: np.ndarray, times: Sequence[float],
                     velocities: np.ndarray | None = None,
                     accelerations: np.ndarray | None = None) -> Msg:
    out = [ros_messages.trajectory_point(q, float(t), () if velocities is None else velocities[i],
                                         () if accelerations is None else accelerations[i])
           for i, (q, t) in enumerate(zip(points, times))]
    return {"header": header(), "joint_names": list(names), "points": out}


def robot_trajectory(names: Sequence[str], points: np.ndarray, times: Sequence[float],
                     velocities: np.ndarray | None = None,
                     accelerations: np.ndarray | None = None) -> Msg:
    return {"joint_trajectory": joint_trajectory(names, points, times, velocities, accelerations),
            "multi_dof_joint_trajectory": {"header": header(), "joint_names": [], "points": []}}
