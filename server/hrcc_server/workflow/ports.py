"""What the workflow engine needs of the twin, the robot driver and the gripper: no more.

The real ones are :class:`hrcc_server.twin.Twin`, a ``drivers`` driver (RSI, ADS, isolated or
the driver node) and :mod:`.cell`'s grippers; tests stand in with recorders. Each port lists
exactly the calls :mod:`.engine` makes, so a stand-in that fits the port fits the engine.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

import numpy as np
from hrcc.model import BimModel, Component
from hrcc.records import AsBuiltRecord

from ..adaptation import Obstacle
from ..drivers.results import ExecutionResult


class TwinPort(Protocol):
    """The site as the robot believes it is (:class:`hrcc_server.twin.Twin`)."""

    model: BimModel
    stacks: Mapping[str, Any]
    version: int

    def targets(self) -> list[Component]: ...

    def remaining_targets(self) -> list[Component]: ...

    def is_installed(self, component_id: str) -> bool: ...

    def component(self, component_id: str) -> Component: ...

    def parent_poses(self, target: Component) -> tuple[np.ndarray, np.ndarray] | None: ...

    def obstacles_for(self, target: Component) -> list[Obstacle]: ...

    def detected(self, component_id: str, frame: np.ndarray, uncertainty: Any = None) -> None: ...

    def stack_seen(self, item_type: str, world_T_bottom: np.ndarray, quantity: int,
                   pitch: float, uncertainty: Any = None) -> None: ...

    def held_covariance(self, target: Component) -> np.ndarray | None: ...

    def installed(self, record: AsBuiltRecord, expected: np.ndarray | None = None,
                  item_type: str | None = None) -> None: ...


class DriverPort(Protocol):
    """The robot: where it is, one approved trajectory at a time, and the two safety verbs."""

    def current_q(self) -> np.ndarray: ...

    def execute(self, joint_trajectory_msg: dict[str, Any], approval: str) -> ExecutionResult:
        """Blocks until the trajectory ended (completed, refused, stopped or lost)."""

    def safety_stop(self, reason: str) -> None:
        """Hold the robot where it is; the running ``execute`` waits for ``resume``."""

    def resume(self, approval: str) -> None: ...


class GripperPort(Protocol):
    """The jaws, and the items that leave a stack by the robot's hand or a person's."""

    def close(self, target: Component, world_T_tcp: np.ndarray) -> None: ...

    def open(self, world_T_tcp: np.ndarray) -> None: ...

    def put_back(self, target: Component) -> None:
        """After a motion cut short with the item held: it goes back onto its stack."""

    def placed_by_hand(self, target: Component, frame: np.ndarray) -> None:
        """A person took an item of the target's stack and installed it at ``frame``."""
