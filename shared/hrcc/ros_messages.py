"""The standard ROS messages hrcc sends, each built here once (ROS 2 field names, as rosbridge
carries them as JSON): ``builtin_interfaces/Time`` and ``Duration``, ``std_msgs/Header``,
``sensor_msgs/JointState``, ``trajectory_msgs/JointTrajectoryPoint``, ``shape_msgs/Mesh``,
``geometry_msgs/WrenchStamped`` and ``TransformStamped``, ``visualization_msgs/Marker``.

One time rounding for all of them: the fraction of a second to the nearest nanosecond, carried
into the seconds when it rounds up, so ``0 <= nanosec < 1e9`` always holds (``int(x % 1 * 1e9)``
truncated, and ``round`` alone could give ``nanosec == 1e9``). Readers accept ROS 1's
``secs``/``nsecs`` too (compas_fab sends them).
"""

import math
import time
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

NANOS = 1_000_000_000
WORLD_FRAME = "world"
# visualization_msgs/Marker's type and action numbers hrcc uses
TRIANGLE_LIST, ADD, DELETEALL = 11, 0, 3


def ros_time(seconds: Optional[float] = None) -> Dict[str, int]:
    """``builtin_interfaces/Time`` of ``seconds`` since the epoch (None: now)."""
    if seconds is None:
        sec, nanosec = divmod(time.time_ns(), NANOS)
        return {"sec": sec, "nanosec": nanosec}
    whole = math.floor(seconds)  # the fraction is exact: seconds * 1e9 would not be
    sec, nanosec = divmod(int(round((seconds - whole) * NANOS)), NANOS)
    return {"sec": int(whole) + sec, "nanosec": nanosec}


def ros_duration(seconds: float) -> Dict[str, int]:
    """``builtin_interfaces/Duration`` of ``seconds`` (the same shape and rounding as Time)."""
    return ros_time(float(seconds))


ZERO_TIME: Dict[str, int] = {"sec": 0, "nanosec": 0}


def seconds_of(value: Mapping[str, Any]) -> float:
    """Seconds of a Time or Duration in either spelling; ValueError/TypeError if not numbers."""
    sec = value.get("sec", value.get("secs", 0))
    nanosec = value.get("nanosec", value.get("nsecs", 0))
    total = float(sec) + float(nanosec) * 1e-9
    if not math.isfinite(total):
        raise ValueError(f"time {dict(value)!r} is not finite")
    return total


def header(frame_id: str = WORLD_FRAME, stamp: Optional[float] = None) -> Dict[str, Any]:
    """``std_msgs/Header`` stamped ``stamp`` (s since the epoch; None: now)."""
    return {"stamp": ros_time(stamp), "frame_id": frame_id}


def joint_state(names: Sequence[str], positions: Sequence[float],
                velocities: Sequence[float] = (), stamp: Optional[float] = None,
                frame_id: str = "") -> Dict[str, Any]:
    """``sensor_msgs/JointState`` (radians and metres; no efforts)."""
    return {"header": header(frame_id, stamp), "name": list(names),
            "position": [float(p) for p in positions],
            "velocity": [float(v) for v in velocities], "effort": []}


def trajectory_point(positions: Sequence[float], seconds: float,
                     velocities: Sequence[float] = (),
                     accelerations: Sequence[float] = ()) -> Dict[str, Any]:
    """``trajectory_msgs/JointTrajectoryPoint`` reached ``seconds`` after the start."""
    return {"positions": [float(v) for v in positions],
            "velocities": [float(v) for v in velocities],
            "accelerations": [float(v) for v in accelerations], "effort": [],
            "time_from_start": ros_duration(seconds)}


def point(x: float, y: float, z: float) -> Dict[str, float]:
    """``geometry_msgs/Point`` (also a Vector3)."""
    return {"x": float(x), "y": float(y), "z": float(z)}


def mesh(vertices: Any, faces: Any) -> Dict[str, Any]:
    """``shape_msgs/Mesh`` of triangles: ``vertices`` (n, 3), ``faces`` (m, 3) vertex indices,
    arrays or nested lists. numpy makes the Python numbers: a model's push converts every
    mesh, and a float() per coordinate made it a third slower."""
    xyz = np.asarray(vertices, dtype=float).reshape(-1, 3).tolist()
    triangles = np.asarray(faces, dtype=np.int64).reshape(-1, 3).tolist()
    return {"vertices": [{"x": x, "y": y, "z": z} for x, y, z in xyz],
            "triangles": [{"vertex_indices": f} for f in triangles]}


def mesh_arrays(msg: Mapping[str, Any]) -> Tuple[List[List[float]], List[List[int]]]:
    """Vertices and faces of a ``shape_msgs/Mesh``; KeyError/TypeError/ValueError if malformed
    (the callers say which message it was)."""
    vertices = [[float(v["x"]), float(v["y"]), float(v["z"])] for v in msg["vertices"]]
    faces = [[int(i) for i in t["vertex_indices"]] for t in msg["triangles"]]
    return vertices, faces


def wrench_stamped(wrench: Sequence[float], stamp: float, frame_id: str) -> Dict[str, Any]:
    """``geometry_msgs/WrenchStamped``: Fx, Fy, Fz (N), Tx, Ty, Tz (N m) at ``stamp`` (s)."""
    fx, fy, fz, tx, ty, tz = (float(v) for v in wrench)
    return {"header": header(frame_id, stamp),
            "wrench": {"force": point(fx, fy, fz), "torque": point(tx, ty, tz)}}


def transform_stamped(parent: str, child: str, translation: Mapping[str, float],
                      rotation: Mapping[str, float], stamp: Optional[float] = None
                      ) -> Dict[str, Any]:
    """``geometry_msgs/TransformStamped`` (``rotation`` a quaternion x, y, z, w)."""
    return {"header": header(parent, stamp), "child_frame_id": child,
            "transform": {"translation": dict(translation), "rotation": dict(rotation)}}


def marker(ns: str, marker_id: int, action: int = ADD, stamp: Optional[float] = None,
           frame_id: str = WORLD_FRAME, **fields: Any) -> Dict[str, Any]:
    """``visualization_msgs/Marker``; ``fields`` (pose, scale, color, points, ...) override
    the defaults an ADD needs. A DELETEALL carries only what identifies it."""
    msg: Dict[str, Any] = {"header": header(frame_id, stamp), "ns": ns, "id": int(marker_id),
                           "type": TRIANGLE_LIST, "action": action}
    if action == ADD:
        msg.update({"scale": point(1.0, 1.0, 1.0), "lifetime": dict(ZERO_TIME),
                    "frame_locked": False, "colors": [], "text": "", "mesh_resource": "",
                    "mesh_use_embedded_materials": False})
    msg.update(fields)
    return msg
