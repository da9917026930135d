"""The robot cell: one validated model of the robot TOML and its URDF (``config.py``)."""

from .config import (
    CYCLE_S,
    DEFAULT_CONFIG,
    ROBOTS_DIR,
    RSI_CYCLES_S,
    AxisLimit,
    RobotCell,
    RobotConfigError,
    default_cell,
)

__all__ = ["CYCLE_S", "DEFAULT_CONFIG", "ROBOTS_DIR", "RSI_CYCLES_S", "AxisLimit", "RobotCell",
           "RobotConfigError", "default_cell"]
