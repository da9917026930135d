"""The pinhole camera with OpenCV's distortion model, read from TOML or a ROS CameraInfo.

Pixel convention: OpenCV's (and ROS's) — the centre of the top-left pixel is (0, 0), so
``cx = (width - 1) / 2`` for a centred principal point.
"""

from pathlib import Path
from typing import Annotated, Any, Mapping, Optional

import cv2
import numpy as np
from hrcc.ros_messages import header
from pydantic import AfterValidator, Field
from pydantic.dataclasses import dataclass

from ..config import LIST_OR_TUPLE, STRICT, parse_section
from ._config import ConfigError, FiniteNumber, Positive, read_toml, require_table


def _five_coefficients(value: tuple) -> tuple:
    if len(value) not in (4, 5):
        raise ValueError(f"expected [k1, k2, p1, p2, k3] (k3 may be left out), got {list(value)}")
    return tuple(value) + (0.0,) * (5 - len(value))


Distortion = Annotated[tuple[FiniteNumber, ...], LIST_OR_TUPLE, AfterValidator(_five_coefficients)]
Pixels = Annotated[int, Field(ge=1)]


@dataclass(frozen=True, config=STRICT)
class CameraModel:
    """Intrinsics (pixels) and distortion ``[k1, k2, p1, p2, k3]`` of one camera."""

    fx: Positive
    fy: Positive
    cx: FiniteNumber
    cy: FiniteNumber
    width: Pixels
    height: Pixels
    distortion: Distortion = (0.0, 0.0, 0.0, 0.0, 0.0)
    name: str = "camera"

    @classmethod
    def from_toml(cls, path: "str | Path") -> "CameraModel":
        data = read_toml(path, "camera file")
        return cls.from_dict(require_table(data, "camera", str(path)), context=f"{path} [camera]")

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], context: str = "camera") -> "CameraModel":
        """Build from the ``[camera]`` table (or the same keys in a plain dict)."""
        return parse_section(cls, data, context)

    @classmethod
    def from_camera_info(cls, msg: Mapping[str, Any]) -> "CameraModel":
        """From a sensor_msgs/CameraInfo dict (rosbridge JSON; ROS 1 or ROS 2 spelling)."""
        k = msg.get("k") or msg.get("K")
        if not k or len(k) != 9:
            raise ConfigError("camera_info: 'k' must hold the 9 entries of the camera matrix")
        d = list(msg.get("d") or msg.get("D") or [])
        model = msg.get("distortion_model", "plumb_bob") or "plumb_bob"
        if model not in ("plumb_bob", "rational_polynomial") and any(d):
            raise ConfigError(f"camera_info: distortion model {model!r} is not supported")
        return cls.from_dict(
            {
                "fx": float(k[0]),
                "fy": float(k[4]),
                "cx": float(k[2]),
                "cy": float(k[5]),
                "width": int(msg.get("width", 0)),
                "height": int(msg.get("height", 0)),
                "distortion": [float(v) for v in (d + [0.0] * 5)[:5]],
            },
            context="camera_info",
        )

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "fx": self.fx,
            "fy": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "width": self.width,
            "height": self.height,
            "distortion": list(self.distortion),
        }

    def to_camera_info(self, frame_id: str = "camera", stamp: Optional[float] = None) -> dict:
        """A sensor_msgs/CameraInfo message (ROS 2 field names) for rosbridge."""
        k = self.matrix
        p = np.zeros((3, 4))
        p[:3, :3] = k
        return {
            "header": header(frame_id, 0.0 if stamp is None else stamp),
            "height": self.height,
            "width": self.width,
            "distortion_model": "plumb_bob",
            "d": list(self.distortion),
            "k": [float(v) for v in k.ravel()],
            "r": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            "p": [float(v) for v in p.ravel()],
            "binning_x": 0,
            "binning_y": 0,
            "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False},
        }

    @property
    def matrix(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def dist_coeffs(self) -> np.ndarray:
        return np.asarray(self.distortion, dtype=float)

    @property
    def has_distortion(self) -> bool:
        return any(abs(v) > 0.0 for v in self.distortion)

    @property
    def params(self) -> tuple:
        """``(fx, fy, cx, cy)``, the form pupil-apriltags takes."""
        return (self.fx, self.fy, self.cx, self.cy)

    def project(self, points_camera: np.ndarray) -> np.ndarray:
        """Pixels (N, 2) of camera-frame points (N, 3), distortion applied."""
        pts = np.asarray(points_camera, dtype=float).reshape(-1, 1, 3)
        uv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), self.matrix, self.dist_coeffs)
        return uv.reshape(-1, 2)

    def undistort_pixels(self, pixels: np.ndarray) -> np.ndarray:
        """Where distorted pixels (N, 2) would fall in the ideal pinhole image."""
        pts = np.asarray(pixels, dtype=np.float64).reshape(-1, 1, 2)
        if not self.has_distortion:
            return pts.reshape(-1, 2).copy()
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)
        out = cv2.undistortPoints(
            pts, self.matrix, self.dist_coeffs, R=None, P=self.matrix, criteria=criteria
        )
        return out.reshape(-1, 2)

    def check_image(self, image: np.ndarray, context: str = "image") -> None:
        if image.shape[:2] != (self.height, self.width):
            raise ConfigError(
                f"{context}: {image.shape[1]}x{image.shape[0]} pixels, but camera "
                f"{self.name!r} is {self.width}x{self.height}"
            )
