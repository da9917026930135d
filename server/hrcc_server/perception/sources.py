"""Where images come from: a rosbridge topic, a local OpenCV device, or the synthetic camera.

Every source has ``grab() -> uint8 image`` returning a frame exposed after the call, so a
scan that moved the robot and then grabs never fuses a frame taken on the way.
"""

import asyncio
import base64
import socket
import threading
import time
from typing import Any, Callable, Mapping, Optional, Sequence, Union

import cv2
import numpy as np
from hrcc.errors import HrccError
from hrcc.ros_messages import header

from .camera import CameraModel
from .synthetic import SyntheticCamera

IMAGE_TOPIC = "/camera/image/compressed"
INFO_TOPIC = "/camera/camera_info"
COMPRESSED_IMAGE = "sensor_msgs/msg/CompressedImage"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"


class SourceError(HrccError):
    """A camera or stream cannot deliver frames."""


class SyntheticImageSource:
    """Renders the simulated site from wherever ``world_T_camera()`` says the camera is."""

    def __init__(
        self,
        camera: SyntheticCamera,
        world_T_camera: Callable[[], np.ndarray],
        rng: Optional[np.random.Generator] = None,
    ) -> None:
        self.camera = camera
        self.world_T_camera = world_T_camera
        self.rng = rng if rng is not None else np.random.default_rng()

    @property
    def camera_model(self) -> CameraModel:
        return self.camera.camera

    @classmethod
    def mounted(
        cls,
        camera: SyntheticCamera,
        fk_flange: Callable[[Sequence[float]], np.ndarray],
        flange_T_camera: np.ndarray,
        joint_positions: Optional[Callable[[], Sequence[float]]] = None,
        rng: Optional[np.random.Generator] = None,
    ) -> "MountedSyntheticSource":
        """A camera on the simulated robot's flange; see ``MountedSyntheticSource``."""
        return MountedSyntheticSource(camera, fk_flange, flange_T_camera, joint_positions, rng)

    def grab(self) -> np.ndarray:
        return self.camera.render(self.world_T_camera(), self.rng)


class MountedSyntheticSource(SyntheticImageSource):
    """Renders from the robot's q at grab time: ``fk_flange(q) @ flange_T_camera``.

    q is ``joint_positions()`` when given (the simulated robot's state), else the last
    ``move_to(q)`` (pass ``move_to=source.move_to`` to the Scanner).
    """

    def __init__(
        self,
        camera: SyntheticCamera,
        fk_flange: Callable[[Sequence[float]], np.ndarray],
        flange_T_camera: np.ndarray,
        joint_positions: Optional[Callable[[], Sequence[float]]] = None,
        rng: Optional[np.random.Generator] = None,
    ) -> None:
        super().__init__(camera, self._world_T_camera, rng)
        self.fk_flange = fk_flange
        self.flange_T_camera = np.asarray(flange_T_camera, dtype=float)
        self.joint_positions = joint_positions
        self.q: Optional[np.ndarray] = None

    def move_to(self, q: Sequence[float]) -> None:
        self.q = np.array(q, dtype=float)  # a copy: the caller may reuse its array

    def _world_T_camera(self) -> np.ndarray:
        q = self.joint_positions() if self.joint_positions is not None else self.q
        if q is None:
            raise SourceError("synthetic camera: grab() before any move_to(q)")
        return np.asarray(self.fk_flange(q), dtype=float) @ self.flange_T_camera


class OpenCVDeviceSource:
    """A local camera (index or /dev/videoN), a video file or an image sequence (``f_%03d.png``)."""

    def __init__(
        self,
        device: Union[int, str],
        *,
        width: Optional[int] = None,
        height: Optional[int] = None,
        stale_frames: Optional[int] = None,
    ) -> None:
        self.device = int(device) if isinstance(device, str) and device.isdigit() else device
        self._capture = cv2.VideoCapture(self.device)
        if not self._capture.isOpened():
            raise SourceError(f"cannot open camera device {device!r}")
        if width and height:
            self._capture.set(cv2.CAP_PROP_FRAME_WIDTH, width)
            self._capture.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        live = isinstance(self.device, int) or str(self.device).startswith("/dev/")
        if live:
            self._capture.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        # a live camera's driver buffers frames: drop these before the one we return
        self.stale_frames = (2 if live else 0) if stale_frames is None else int(stale_frames)

    def grab(self) -> np.ndarray:
        for _ in range(self.stale_frames):
            self._capture.grab()
        ok, frame = self._capture.read()
        if not ok or frame is None:
            raise SourceError(
                f"camera device {self.device!r}: no frame (end of stream or disconnected)"
            )
        return frame

    def close(self) -> None:
        self._capture.release()


def decode_compressed_image(msg: Mapping[str, Any]) -> np.ndarray:
    """The grey image of a sensor_msgs/CompressedImage as rosbridge delivers it."""
    data = msg.get("data")
    if isinstance(data, str):
        raw = base64.b64decode(data)
    elif isinstance(data, (bytes, bytearray)):
        raw = bytes(data)
    elif isinstance(data, list):
        raw = bytes(data)
    else:
        raise SourceError("CompressedImage without data")
    image = cv2.imdecode(np.frombuffer(raw, dtype=np.uint8), cv2.IMREAD_GRAYSCALE) if raw else None
    if image is None:
        raise SourceError(f"CompressedImage: cannot decode {msg.get('format', '?')!r} data")
    return image


def encode_compressed_image(
    image: np.ndarray,
    image_format: str = "jpeg",
    quality: int = 95,
    frame_id: str = "camera",
    stamp: Optional[float] = None,
) -> dict:
    """A sensor_msgs/CompressedImage (ROS 2 header), data in base64 as rosbridge carries uint8[]."""
    if image_format not in ("jpeg", "png"):
        raise SourceError(f"image format must be jpeg or png, not {image_format!r}")
    params = [cv2.IMWRITE_JPEG_QUALITY, int(quality)] if image_format == "jpeg" else []
    ok, encoded = cv2.imencode(".jpg" if image_format == "jpeg" else ".png", image, params)
    if not ok:
        raise SourceError(f"cannot encode a frame as {image_format}")
    return {
        "header": header(frame_id, stamp),
        "format": image_format,
        "data": base64.b64encode(encoded.tobytes()).decode("ascii"),
    }


def connect_rosbridge(host: str, port: int, timeout: float = 10.0):
    """A connected roslibpy client, or a clear error naming the address."""
    import roslibpy

    # roslibpy retries a refused connection until its timeout: probe the port once first
    try:
        socket.create_connection((host, int(port)), timeout=min(timeout, 3.0)).close()
    except OSError as exc:
        raise SourceError(
            f"cannot connect to rosbridge at ws://{host}:{port} ({exc.strerror or exc})"
        ) from None
    ros = roslibpy.Ros(host, int(port))
    try:
        ros.run(timeout=timeout)
    except Exception as exc:  # roslibpy raises its own timeout and twisted errors
        raise SourceError(
            f"cannot connect to rosbridge at ws://{host}:{port} ({type(exc).__name__})"
        ) from None
    return ros


class _TopicFrames:
    """The latest CompressedImage and CameraInfo of a camera topic, and waiting for new ones.

    Messages are only stored when they arrive (on the bus loop or roslibpy's reactor thread);
    decoding happens in ``grab()``, on the caller's thread, so a 1280x720 JPEG never stalls
    the loop that also carries ``/joint_states``.
    """

    def __init__(self, topic: str, timeout: float, skip: int) -> None:
        self.topic = topic
        self.timeout = float(timeout)
        self.skip = int(skip)  # frames to let pass after the call: one may be in flight already
        self._changed = threading.Condition()
        self._message: Optional[Mapping[str, Any]] = None
        self._count = 0
        self._info: Optional[dict] = None
        self.decode_errors = 0

    def _on_image(self, msg: Mapping[str, Any]) -> None:
        with self._changed:
            self._message = msg
            self._count += 1
            self._changed.notify_all()

    def _on_info(self, msg: Mapping[str, Any]) -> None:
        with self._changed:
            self._info = dict(msg)
            self._changed.notify_all()

    @property
    def frames_received(self) -> int:
        return self._count

    def grab(self, timeout: Optional[float] = None) -> np.ndarray:
        """The first frame that arrives after the call (and ``skip`` more), grey uint8.

        A frame that does not decode is counted in ``decode_errors`` and the next one is
        awaited; only when none decodes within ``timeout`` does the last decode error surface.
        """
        timeout = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + timeout
        with self._changed:
            wanted = self._count + 1 + self.skip
        failure: Optional[SourceError] = None
        while True:
            with self._changed:
                left = deadline - time.monotonic()
                if not self._wait_for_frame(wanted, left):
                    if failure is not None:
                        raise SourceError(f"{self.topic}: {failure.message}") from None
                    raise SourceError(f"no camera frame on {self.topic} within {timeout:g} s")
                message, wanted = self._message, self._count + 1
            try:
                return decode_compressed_image(message)
            except SourceError as exc:
                self.decode_errors += 1
                failure = exc

    def _wait_for_frame(self, number: int, timeout: float) -> bool:
        """With the lock held: wait until ``number`` frames have arrived."""
        return self._changed.wait_for(lambda: self._count >= number, max(timeout, 0.0))

    def camera_model(self, timeout: Optional[float] = None) -> CameraModel:
        """The intrinsics the camera host publishes (the latest CameraInfo)."""
        timeout = self.timeout if timeout is None else timeout
        with self._changed:
            if not self._changed.wait_for(lambda: self._info is not None, timeout):
                raise SourceError(f"no CameraInfo within {timeout:g} s")
            return CameraModel.from_camera_info(self._info)


class RosbridgeImageSource(_TopicFrames):
    """Frames from a camera host publishing CompressedImage (+ CameraInfo) over rosbridge."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 9090,
        *,
        topic: str = IMAGE_TOPIC,
        info_topic: Optional[str] = INFO_TOPIC,
        timeout: float = 5.0,
        skip: int = 1,
        ros=None,
    ) -> None:
        import roslibpy

        super().__init__(topic, timeout, skip)
        self._owns_ros = ros is None
        self.ros = ros if ros is not None else connect_rosbridge(host, port, timeout)
        self._image_topic = roslibpy.Topic(self.ros, topic, COMPRESSED_IMAGE, queue_length=1)
        self._image_topic.subscribe(self._on_image)
        self._info_topic = None
        if info_topic:
            self._info_topic = roslibpy.Topic(self.ros, info_topic, CAMERA_INFO, queue_length=1)
            self._info_topic.subscribe(self._on_info)

    def close(self) -> None:
        self._image_topic.unsubscribe()
        if self._info_topic is not None:
            self._info_topic.unsubscribe()
        if self._owns_ros:
            self.ros.close()


class BusImageSource(_TopicFrames):
    """Frames from the server's in-process bus (the camera host publishes through the bridge).

    ``grab()`` blocks until a frame arrives, so call it from a worker thread (for example with
    ``asyncio.to_thread``), never on the bus's own loop.
    """

    def __init__(
        self,
        bus,
        *,
        topic: str = IMAGE_TOPIC,
        info_topic: Optional[str] = INFO_TOPIC,
        timeout: float = 5.0,
        skip: int = 1,
    ) -> None:
        super().__init__(topic, timeout, skip)
        self.bus = bus
        wanted = [(topic, self._on_image, COMPRESSED_IMAGE)]
        if info_topic:
            wanted.append((info_topic, self._on_info, CAMERA_INFO))
        self._subscriptions = self._on_bus_loop(
            lambda: [bus.subscribe(name, callback, msg_type) for name, callback, msg_type in wanted]
        )

    def grab(self, timeout: Optional[float] = None) -> np.ndarray:
        if self._is_loop_thread():
            raise SourceError(
                "BusImageSource.grab() would block the bus loop: call it from a "
                "worker thread (asyncio.to_thread)"
            )
        return super().grab(timeout)

    def close(self) -> None:
        subscriptions, self._subscriptions = self._subscriptions, []
        self._on_bus_loop(lambda: [s.unsubscribe() for s in subscriptions])

    def _is_loop_thread(self) -> bool:
        loop = self.bus.loop
        if loop is None or not loop.is_running():
            return False
        try:
            return asyncio.get_running_loop() is loop
        except RuntimeError:
            return False

    def _on_bus_loop(self, action: Callable[[], Any]) -> Any:
        """Run ``action`` on the bus's loop (its state is not thread-safe) and return its value."""
        loop = self.bus.loop
        if loop is None or not loop.is_running() or self._is_loop_thread():
            return action()

        async def run() -> Any:
            return action()

        return asyncio.run_coroutine_threadsafe(run(), loop).result(self.timeout)


class CameraPublisher:
    """Publishes frames (and the CameraInfo, if known) on rosbridge, as a camera host does."""

    def __init__(
        self,
        ros,
        *,
        topic: str = IMAGE_TOPIC,
        info_topic: str = INFO_TOPIC,
        camera: Optional[CameraModel] = None,
        frame_id: str = "camera",
        image_format: str = "jpeg",
        quality: int = 95,
    ) -> None:
        import roslibpy

        self.camera = camera
        self.frame_id = frame_id
        self.image_format = image_format
        self.quality = quality
        self._images = roslibpy.Topic(ros, topic, COMPRESSED_IMAGE, queue_size=1)
        self._images.advertise()
        self._info = None
        if camera is not None:
            self._info = roslibpy.Topic(ros, info_topic, CAMERA_INFO, latch=True)
            self._info.advertise()

    def publish(self, frame: np.ndarray) -> None:
        import roslibpy

        now = time.time()
        if self.camera is not None:
            self.camera.check_image(frame, "frame")
        self._images.publish(
            roslibpy.Message(
                encode_compressed_image(frame, self.image_format, self.quality, self.frame_id, now)
            )
        )
        if self._info is not None:
            self._info.publish(
                roslibpy.Message(self.camera.to_camera_info(self.frame_id, now))
            )

    def flush(self, timeout: float = 5.0) -> None:
        """Return once the bridge has had every frame published so far.

        roslibpy sends from its reactor thread, so closing right after ``publish`` can lose
        the last frames. A rosapi call on the same connection is answered only after the
        messages before it; without rosapi, a short pause has to do.
        """
        import roslibpy

        service = roslibpy.Service(self._images.ros, "/rosapi/topics", "rosapi/Topics")
        try:
            service.call(roslibpy.ServiceRequest(), timeout=timeout)
        except Exception:  # no rosapi on this bridge, or no answer in time
            time.sleep(0.5)

    def close(self) -> None:
        self._images.unadvertise()
        if self._info is not None:
            self._info.unadvertise()
