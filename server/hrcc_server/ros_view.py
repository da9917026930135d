"""The twin for ROS tools: ``/robot_description``, ``/tf``, ``/tf_static`` and ``/hrcc/markers``.

Foxglove, Lichtblick, RViz behind a bridge, or any rosbridge visualizer shows the cell the way
the browser twin does, from the same view model (``hrcc.twin_view``): one TRIANGLE_LIST marker
per thing drawn, its display state and Id in ``ns`` (``as-designed/frame``), in the ``world``
frame the URDF's root names. Everything is latched, so a tool that connects late sees it all;
markers are re-sent whenever the twin, the prompt or the billboard's target changes.
"""

from __future__ import annotations

import io
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import yourdfpy
from hrcc import ros_messages, wire
from hrcc.twin_view import Drawable, SnapshotMeshes, TwinView, build_view, merge_meshes
from scipy.spatial.transform import Rotation

from .description import robot_description

LOG = logging.getLogger("hrcc.ros_view")
TF_PERIOD_S = 0.04  # /tf at 25 Hz: enough for a viewer, cheap beside the 62.5 Hz joints

Snapshot = Callable[[bool], dict[str, Any]]  # meshes? -> hrcc_msgs/TwinSnapshot


def pose_msg(matrix: np.ndarray) -> dict[str, Any]:
    x, y, z, w = Rotation.from_matrix(matrix[:3, :3]).as_quat()
    px, py, pz = (float(v) for v in matrix[:3, 3])
    return {"position": {"x": px, "y": py, "z": pz},
            "orientation": {"x": float(x), "y": float(y), "z": float(z), "w": float(w)}}


def transform_msg(parent: str, child: str, matrix: np.ndarray, now: float) -> dict[str, Any]:
    pose = pose_msg(matrix)
    return ros_messages.transform_stamped(parent, child, pose["position"], pose["orientation"],
                                          now)


def marker_ns_id(drawable: Drawable) -> tuple[str, int]:
    """``ns`` is the display state and Id; a stack's items share one ns, numbered by ``id``."""
    head, _, tail = drawable.key.rpartition("/")
    if tail.isdigit() and head:
        return head, int(tail)
    return drawable.key, 0


def triangle_points(mesh: Any) -> list[dict[str, float]]:
    """A TRIANGLE_LIST's points: three per face, in the mesh's own coordinates."""
    triangles = mesh.vertices[mesh.faces.reshape(-1)]
    return [{"x": float(x), "y": float(y), "z": float(z)} for x, y, z in triangles]


def marker(drawable: Drawable, now: float,
           points: Callable[[Any], list[dict[str, float]]] = triangle_points) -> dict[str, Any]:
    ns, marker_id = marker_ns_id(drawable)
    r, g, b = (c / 255.0 for c in drawable.color)
    return ros_messages.marker(ns, marker_id, stamp=now, pose=pose_msg(drawable.pose),
                               color={"r": r, "g": g, "b": b, "a": float(drawable.opacity)},
                               points=points(drawable.mesh))


def marker_array(view: TwinView, now: float | None = None,
                 points: Callable[[Any], list[dict[str, float]]] = triangle_points
                 ) -> dict[str, Any]:
    """The whole view: a DELETEALL first, so what left the view leaves the tool too."""
    now = time.time() if now is None else now
    clear = ros_messages.marker("", 0, ros_messages.DELETEALL, stamp=now)
    return {"markers": [clear, *(marker(d, now, points) for d in view.drawables)]}


class RobotTransforms:
    """Parent-to-child transforms of the URDF's joints, as robot_state_publisher sends them:
    fixed joints once on ``/tf_static``, moving ones on ``/tf``."""

    def __init__(self, urdf_text: str) -> None:
        self.urdf = yourdfpy.URDF.load(io.StringIO(urdf_text), load_meshes=False,
                                       build_collision_scene_graph=False)
        self.moving = [j for j in self.urdf.robot.joints if j.type != "fixed"]
        self.fixed = [j for j in self.urdf.robot.joints if j.type == "fixed"]

    def static(self, now: float) -> dict[str, Any]:
        return {"transforms": [transform_msg(j.parent, j.child, _origin(j), now)
                               for j in self.fixed]}

    def moved(self, joints: dict[str, float], now: float) -> dict[str, Any]:
        self.urdf.update_cfg({name: value for name, value in joints.items()
                              if name in self.urdf.joint_map})
        return {"transforms": [transform_msg(j.parent, j.child,
                                             self.urdf.get_transform(j.child, j.parent), now)
                               for j in self.moving]}


def _origin(joint: Any) -> np.ndarray:
    return np.eye(4) if joint.origin is None else np.asarray(joint.origin, float)


class RosViewNode:
    """Publishes the standard ROS view of the cell on the bus (``start(bus)`` / ``stop()``).

    The bus's callbacks only note what changed; one worker thread builds the markers and the
    transforms, so the bridge's loop never waits on them (a task at full speed changes the
    billboard many times a second).
    """

    def __init__(self, snapshot: Snapshot, description: str | None = None) -> None:
        self.snapshot = snapshot
        self.description = description or robot_description()
        self.transforms = RobotTransforms(self.description)
        self.meshes = SnapshotMeshes()
        self._bus: Any = None
        self._handles: list[Any] = []
        self._prompt: dict[str, Any] | None = None
        self._status: dict[str, Any] | None = None
        self._joints: dict[str, float] | None = None
        self._twin: dict[str, Any] | None = None
        self._last: dict[str, Any] | None = None  # the last snapshot, with its meshes
        self._points: dict[int, list[dict[str, float]]] = {}  # mesh id -> its points
        self._shown: tuple = ()  # what the last marker array showed
        self._markers_due = True
        self._wake = threading.Condition()
        self._worker: threading.Thread | None = None

    async def start(self, bus: Any) -> None:
        self._bus = bus
        for topic, msg_type, latch in (
                (wire.ROBOT_DESCRIPTION_TOPIC, wire.STRING_TYPE, True),
                (wire.TF_STATIC_TOPIC, wire.TF_TYPE, True),
                (wire.TF_TOPIC, wire.TF_TYPE, False),
                (wire.MARKERS_TOPIC, wire.MARKER_ARRAY_TYPE, True)):
            self._handles.append(bus.advertise(topic, msg_type, latch=latch))
        bus.publish(wire.ROBOT_DESCRIPTION_TOPIC, {"data": self.description})
        bus.publish(wire.TF_STATIC_TOPIC, self.transforms.static(time.time()))
        for topic, msg_type, callback in (
                (wire.JOINT_STATES_TOPIC, wire.JOINT_STATE_TYPE, self._on_joints),
                (wire.TWIN_TOPIC, wire.TWIN_TYPE, self._on_twin),
                (wire.PROMPT_TOPIC, wire.PROMPT_TYPE, self._on_prompt),
                (wire.STATUS_TOPIC, wire.STATUS_TYPE, self._on_status)):
            self._handles.append(bus.subscribe(topic, callback, msg_type))
        self._worker = threading.Thread(target=self._work, name="hrcc-ros-view", daemon=True)
        self._worker.start()

    async def stop(self) -> None:
        for handle in self._handles:
            for method in ("unsubscribe", "unadvertise"):
                if hasattr(handle, method):
                    getattr(handle, method)()
        self._handles = []
        with self._wake:
            self._bus = None
            self._wake.notify_all()
        if self._worker is not None:
            self._worker.join(timeout=5)

    # -- the bus's callbacks: note and wake -----------------------------------------------

    def _on_joints(self, msg: dict[str, Any]) -> None:
        self._note(joints=dict(zip(msg.get("name", []), msg.get("position", []))))

    def _on_twin(self, msg: dict[str, Any]) -> None:
        self._note(twin_changed=True)

    def _on_prompt(self, msg: dict[str, Any]) -> None:
        self._note(prompt=msg)

    def _on_status(self, msg: dict[str, Any]) -> None:
        self._note(status=msg)

    def _note(self, joints: dict[str, float] | None = None, twin_changed: bool = False,
              prompt: dict[str, Any] | None = None, status: dict[str, Any] | None = None
              ) -> None:
        with self._wake:
            if joints is not None:
                self._joints = joints
            if twin_changed:
                self._twin = None  # read again by the worker
            if prompt is not None:
                self._prompt = prompt
            if status is not None:
                self._status = status
            self._markers_due = self._markers_due or joints is None
            self._wake.notify()

    # -- the worker -------------------------------------------------------------------------

    def _work(self) -> None:
        last_tf = 0.0
        while True:
            with self._wake:
                self._wake.wait_for(lambda: self._bus is None or self._markers_due
                                    or self._joints is not None, timeout=1.0)
                bus = self._bus
                if bus is None:
                    return
                joints, self._joints = self._joints, None
                markers, self._markers_due = self._markers_due, False
            try:
                now = time.time()
                if joints is not None and now - last_tf >= TF_PERIOD_S:
                    bus.publish(wire.TF_TOPIC, self.transforms.moved(joints, now))
                    last_tf = now
                if markers:
                    self.publish_markers(bus)
            except Exception:  # a view that cannot be drawn must not stop the next one
                LOG.exception("ros view: could not publish")
            time.sleep(TF_PERIOD_S / 4)  # coalesce a burst of changes into one array

    def publish_markers(self, bus: Any | None = None) -> None:
        bus = bus or self._bus
        if bus is None:
            return
        if self._twin is None:  # meshes travel only when the model changed
            old = self._last
            fresh = self.snapshot(old is None)
            if old is not None and fresh.get("model") == old.get("model"):
                merge_meshes(fresh, old)
            elif old is not None:
                fresh = self.snapshot(True)
                self._points = {}
            self._twin = self._last = fresh
        view = build_view(self._twin, self._prompt, self._status, meshes=self.meshes)
        shown = tuple((d.key, d.pose.tobytes(), d.color, d.opacity) for d in view.drawables)
        if shown == self._shown:
            return  # nothing a viewer would see changed
        self._shown = shown
        bus.publish(wire.MARKERS_TOPIC, marker_array(view, points=self._mesh_points))

    def _mesh_points(self, mesh: Any) -> list[dict[str, float]]:
        points = self._points.get(id(mesh))
        if points is None:
            points = self._points[id(mesh)] = triangle_points(mesh)
        return points
