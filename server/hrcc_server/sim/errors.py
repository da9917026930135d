"""The error model of the simulated cell: what a real one gets wrong, drawn per trial from a seed.

The robot's software never sees these numbers. It believes the nominal camera, the nominal
hand-eye mount, the nominal kinematics and the marker file; the simulated world renders and
moves with the drawn truth instead. Every source is one field and 0 turns it off
(:meth:`ErrorModel.none` is the paper's "ground-truth tags" setting for the robot side; the
scanner is then replaced by the tags' truth, see ``sim.cell.truth_scanner``).

Defaults and where they come from (docs/experiments.md has the table, with the sources); a
figure no source backs is marked *assumed*:

* camera intrinsics: a calibrated camera's focal length is known to a few tenths of a percent
  and its principal point to a few pixels (OpenCV calibration reports of this order; assumed);
* hand-eye: 0.5 mm and 0.1 deg per axis, assumed, of the order reported for a careful
  calibration (0.28 mm and 0.25 deg for a flange-based calibration of cobots, arXiv 2407.16041);
* robot absolute positioning: a KUKA without the "absolute accuracy" option follows its nominal
  model and is off by 1-3 mm in the cell (measured on a KR 300 R2700-2, see the docs); drawn
  here as joint zero-offset (mastering) errors of 0.01 deg and a rail offset of 0.3 mm
  (assumed), which put the TCP about 1 mm from where the model says;
* repeatability: ±0.06 mm for the KR 120 R2700-2 (KUKA's data sheet, ISO 9283), taken as
  3 sigma and drawn afresh for every motion;
* tag placement, a printed tag taped flat by hand (all assumed): 1 mm per axis in its plane and
  0.5 deg about its normal (squared up to a pencil line by eye), and a tilt out of the
  surface's plane of 0.06 deg per axis (a 0.1 mm ridge of tape or paper under one edge of a
  0.1 m tag); it lies on the surface, so nothing along its normal;
* image: sensor noise of 1.5 grey levels and a blur of 0.7 px (focus, motion; assumed).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import tomllib
from hrcc.errors import HrccError
from scipy.spatial.transform import Rotation

from ..perception.camera import CameraModel
from ..robot import default_cell

# sources split since: an old file naming them is told what to write instead
_RENAMED = {"tag_deg": "a flat-taped tag's angle is split into tag_yaw_deg (about its normal) "
                       "and tag_tilt_deg (out of its plane)"}


@dataclass(frozen=True)
class ErrorModel:
    """1-sigma sizes of every error source (metres, degrees, pixels, grey levels)."""

    focal_rel: float = 0.001  # relative error of fx and fy
    principal_px: float = 1.0  # px, cx and cy
    handeye_mm: float = 0.5  # per axis, flange_T_camera translation
    handeye_deg: float = 0.1  # per axis, flange_T_camera rotation
    joint_offset_deg: float = 0.01  # per arm joint: mastering (zero-offset) error
    rail_offset_mm: float = 0.3  # the linear unit's zero
    repeatability_mm: float = 0.02  # per axis per motion: ±0.06 mm as 3 sigma
    tag_mm: float = 1.0  # per in-plane axis: where the tag was taped
    tag_yaw_deg: float = 0.5  # about its normal: how square it was taped
    tag_tilt_deg: float = 0.06  # per in-plane axis: out of the surface's plane
    image_noise: float = 1.5  # grey levels (0-255)
    image_blur_px: float = 0.7  # Gaussian sigma

    @classmethod
    def none(cls) -> ErrorModel:
        return cls(**{f.name: 0.0 for f in fields(cls)})

    @classmethod
    def named(cls, name: str) -> ErrorModel:
        """``default``, ``none`` or a TOML file whose ``[errors]`` table overrides the defaults."""
        if name == "default":
            return cls()
        if name == "none":
            return cls.none()
        return cls.from_toml(Path(name))

    @classmethod
    def from_toml(cls, path: Path) -> ErrorModel:
        try:
            data = tomllib.loads(path.read_text())
        except FileNotFoundError:
            raise HrccError(f"{path}: no such error-model file (or say default or none)") \
                from None
        except (OSError, tomllib.TOMLDecodeError) as exc:  # the decoder says line and column
            raise HrccError(f"{path}: not a readable TOML file: {exc}") from None
        where = f"{path}: [errors]" if "errors" in data else f"{path}:"
        table = data.get("errors", data)
        if not isinstance(table, dict):
            raise HrccError(f"{path}: errors must be a table ([errors]), got {table!r}")
        known = {f.name for f in fields(cls)}
        for key in table:
            if key in _RENAMED:
                raise HrccError(f"{where} {key} is no longer a source: {_RENAMED[key]}")
        unknown = sorted(set(table) - known)
        if unknown:
            raise HrccError(f"{where} unknown error source(s) {', '.join(unknown)}; known: "
                            f"{', '.join(sorted(known))}")
        values: dict[str, float] = {}
        for key, value in table.items():
            if not isinstance(value, (int, float)) or isinstance(value, bool) or value < 0 \
                    or not math.isfinite(value):
                raise HrccError(f"{where} {key} must be a number >= 0, got {value!r}")
            values[key] = float(value)
        return replace(cls(), **values)

    def only(self, source: str) -> ErrorModel:
        """This model with every source but ``source`` turned off (for sensitivity tests)."""
        return replace(ErrorModel.none(), **{source: getattr(self, source)})

    def to_dict(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def draw(self, seed: int) -> DrawnErrors:
        rng = np.random.default_rng([seed, 14])
        joints = len(default_cell().joint_names)  # the rail first, then the arm's axes
        offsets = np.zeros(joints)
        offsets[0] = rng.normal(0, self.rail_offset_mm * 1e-3)
        offsets[1:] = rng.normal(0, math.radians(self.joint_offset_deg), joints - 1)
        return DrawnErrors(
            self,
            focal=1.0 + rng.normal(0, self.focal_rel, 2),
            principal=rng.normal(0, self.principal_px, 2),
            mount_error=small_motion(rng, self.handeye_mm * 1e-3, self.handeye_deg),
            joint_offsets=offsets,
            tag_seed=int(rng.integers(2**31)),
            motion_rng=np.random.default_rng([seed, 15]),
        )

    def scaled(self, k: float) -> ErrorModel:
        """Every error source multiplied by ``k`` (``hrcc experiment --error-scale``): each
        numeric field, whatever the model's fields are, so a new source scales too."""
        if not (math.isfinite(k) and k >= 0):
            raise HrccError(f"error scale must be a number >= 0, got {k!r}")
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        return replace(self, **{name: value * k for name, value in values.items()
                                if isinstance(value, (int, float))
                                and not isinstance(value, bool)})  # a switch is no size


@dataclass
class DrawnErrors:
    """One trial's errors: the world as it truly is, against the robot's nominal belief."""

    model: ErrorModel
    focal: np.ndarray  # (2,) true fx, fy as a multiple of the nominal
    principal: np.ndarray  # (2,) px added to cx, cy
    mount_error: np.ndarray  # 4x4: true flange_T_camera = nominal @ mount_error
    joint_offsets: np.ndarray  # true joints = commanded + these
    tag_seed: int
    motion_rng: np.random.Generator
    repeat: np.ndarray | None = None  # the current motion's repeatability offset (3,)

    def true_camera(self, nominal: CameraModel) -> CameraModel:
        return replace(nominal, fx=nominal.fx * self.focal[0], fy=nominal.fy * self.focal[1],
                       cx=nominal.cx + self.principal[0], cy=nominal.cy + self.principal[1],
                       name=f"{nominal.name} (as it truly is)")

    def true_q(self, q: np.ndarray) -> np.ndarray:
        return np.asarray(q, float) + self.joint_offsets

    def new_motion(self) -> None:
        """Each motion ends within the robot's repeatability, differently each time."""
        sigma = self.model.repeatability_mm * 1e-3
        self.repeat = self.motion_rng.normal(0, sigma, 3) if sigma > 0 else None

    def moved(self, world_T_frame: np.ndarray) -> np.ndarray:
        if self.repeat is None:
            return world_T_frame
        out = world_T_frame.copy()
        out[:3, 3] += self.repeat
        return out

    def tag_error(self, marker_id: int) -> np.ndarray:
        """marker_T_true-marker: where the tag was really taped. Off in its plane (x, y) and
        turned about its normal (z) by the placement figures, tilted out of the surface's
        plane by the (much smaller) tilt figure, and nothing along its normal: it lies on
        the surface. Each part is drawn whether or not it is zero, so turning one source off
        leaves the others' draws unchanged."""
        rng = np.random.default_rng([self.tag_seed, marker_id])
        shift = rng.normal(0, self.model.tag_mm * 1e-3, 2)
        yaw = rng.normal(0, math.radians(self.model.tag_yaw_deg))
        tilt = rng.normal(0, math.radians(self.model.tag_tilt_deg), 2)
        motion = np.eye(4)
        motion[:3, :3] = (Rotation.from_rotvec([tilt[0], tilt[1], 0.0])
                          * Rotation.from_rotvec([0.0, 0.0, yaw])).as_matrix()
        motion[:2, 3] = shift
        return motion

    def to_dict(self) -> dict[str, Any]:
        return {"focal": self.focal.tolist(), "principal_px": self.principal.tolist(),
                "mount_error": self.mount_error.tolist(),
                "joint_offsets": self.joint_offsets.tolist()}


def small_motion(rng: np.random.Generator, position_std: float, angle_std_deg: float
                 ) -> np.ndarray:
    """A random rigid motion: per-axis normal translation and rotation-vector components."""
    motion = np.eye(4)
    motion[:3, :3] = Rotation.from_rotvec(
        rng.normal(0, math.radians(angle_std_deg), 3)).as_matrix()
    motion[:3, 3] = rng.normal(0, position_std, 3)
    return motion
