"""The digital twin (the paper's computation module): the site as the robot believes it is.

It holds the pushed BIM by role, the as-built pose of every component that perception found or
the robot installed, placeholders (the as-designed geometry) for as-built components not yet
detected, and the material stacks (type, pose, quantity, pitch) that shrink as items are used.
Every change is published as an ``hrcc_msgs/TwinUpdate`` (``/hrcc/twin``) so that any GUI can
mirror it, and every change is a plain method call, so that replaying the journal rebuilds it.

Poses are world transforms of a component's pose indicator (``hrcc.grip.pose_indicator``).
A perceived stack, or a detected component whose design stands on a fixed surface, seen within
a few millimetres and degrees of standing on it, is taken to stand on it (``supports``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from hrcc.errors import HrccError, SchemaError
from hrcc.frames import frame_data_from_matrix, invert
from hrcc.grip import pose_indicator
from hrcc.model import BimModel, Component, MeshData
from hrcc.records import AsBuiltRecord, RecordSet
from hrcc.schema import COLLISION_ROLES, Role
from hrcc.stacks import MaterialStack, item_in_grip
from hrcc.wire import AsBuiltSource, TwinEvent, mesh_to_msg

from .adaptation import Obstacle
from .supports import rest_on_support

Publish = Callable[[dict[str, Any]], None]
DESIGN_CONTACT = 0.001  # m: a design whose lowest point is this close to a surface stands on it


@dataclass
class SceneItem:
    """A collision object for planning: mesh in the world, its role, why it is there."""

    name: str
    role: str
    mesh: MeshData
    kind: str  # as-built, placeholder, detected, installed, virtual, stack


class Twin:
    def __init__(self, publish: Publish | None = None) -> None:
        self.model = BimModel()
        self.as_built: dict[str, np.ndarray] = {}  # component id -> world_T_indicator
        self.sources: dict[str, AsBuiltSource] = {}  # component id -> where its pose is from
        self.expected: dict[str, np.ndarray] = {}  # installed target -> the pose it was sent to
        # detected component id -> perception's 3x3 position covariance (m^2), None: unknown
        self.position_covariance: dict[str, np.ndarray | None] = {}
        self.records: list[AsBuiltRecord] = []
        self.stacks: dict[str, MaterialStack] = {}  # by item type
        self.version = 0
        self.model_version = 0  # one more per pushed model: clients re-read meshes on change
        self.skipped: set[str] = set()  # Targets a decision left out (shown, not built)
        self._publish = publish or (lambda message: None)

    # -- changes --------------------------------------------------------------------------

    def load(self, model: BimModel) -> None:
        ids = [c.id for c in model if c.id]
        duplicates = sorted({i for i in ids if ids.count(i) > 1})
        if duplicates:
            raise HrccError(f"the model has duplicate Ids: {', '.join(duplicates)}")
        # the stacks are read before anything changes: a model that fails leaves the twin as
        # it was, never half loaded
        stacks = {}
        for component in model.material_stacks():
            stack = self._stack_from_materials(component, model)
            if stack is not None:
                stacks[stack.type] = stack
        self.model = model
        self.model_version += 1
        self.skipped = set()
        self.as_built, self.sources, self.expected, self.records = {}, {}, {}, []
        self.position_covariance = {}
        self.stacks = stacks
        self._changed({"event": TwinEvent.LOADED, "source": model.source, "components": len(model),
                       "targets": [c.id for c in self.targets()]})

    def detected(self, component_id: str, frame: np.ndarray, uncertainty: Any = None) -> None:
        """Perception found a component at ``frame``: it replaces its placeholder."""
        component = self.component(component_id)
        frame = np.asarray(frame, float)
        if component.mesh is not None and component.role != Role.TARGET:
            design = pose_indicator(component)
            frame = self._resting(frame, component.mesh.transformed(invert(design)).vertices,
                                  design[:3, :3], component.mesh.vertices, component_id)
        self.as_built[component_id] = frame
        self.sources[component_id] = AsBuiltSource.SENSING
        covariance = (uncertainty or {}).get("position_covariance")
        self.position_covariance[component_id] = None if covariance is None else \
            np.asarray(covariance, float)
        self._changed({"event": TwinEvent.DETECTED, "id": component_id,
                       "frame": frame_data_from_matrix(frame), "uncertainty": uncertainty})

    def stack_seen(self, item_type: str, world_T_bottom: np.ndarray, quantity: int,
                   pitch: float, uncertainty: Any = None) -> None:
        """Perception found a stack (``uncertainty``: its fused pose's, fusion.Uncertainty)."""
        item_mesh = self._item_mesh(item_type, self.model)
        if item_mesh is not None:  # a stack piles along its z: upright on whatever it is on
            world_T_bottom = self._resting(np.asarray(world_T_bottom, float),
                                           item_mesh.vertices, np.eye(3))
        self.stacks[item_type] = MaterialStack(item_type, world_T_bottom, quantity, pitch,
                                               uncertainty, item_mesh=item_mesh)
        self._changed({"event": TwinEvent.STACK, "type": item_type, "quantity": int(quantity),
                       "bottom": frame_data_from_matrix(world_T_bottom), "pitch": pitch})

    def installed(self, record: AsBuiltRecord, expected: np.ndarray | None = None,
                  item_type: str | None = None) -> None:
        """A Target was installed (by the robot or by hand): record it, use one stack item."""
        self.component(record.design_id)
        if any(r.record_id == record.record_id for r in self.records):
            return  # replaying a record twice changes nothing
        self.records.append(record)
        self.as_built[record.design_id] = record.frame
        self.sources[record.design_id] = record.source
        if expected is not None:
            self.expected[record.design_id] = np.asarray(expected, float)
        stack = self.stacks.get(item_type or "")
        if stack is not None and stack.quantity > 0:
            stack.take()
        self._changed({"event": TwinEvent.INSTALLED, "record": record.to_msg(),
                       "stack": None if stack is None else
                       {"type": stack.type, "quantity": stack.quantity}})

    def skip(self, component_id: str) -> None:
        """A decision left this Target out of the task (it stays in the model, unbuilt)."""
        self.component(component_id)
        self.skipped.add(component_id)
        self._changed({"event": TwinEvent.SKIPPED, "id": component_id})

    # -- queries ----------------------------------------------------------------------------

    def component(self, component_id: str) -> Component:
        try:
            return self.model.get(component_id)
        except KeyError:
            raise HrccError(f"no component with Id {component_id!r} in the pushed model") \
                from None

    def targets(self) -> list[Component]:
        return self.model.targets_in_order()

    def remaining_targets(self) -> list[Component]:
        """Targets still to install, in Sequence order; Related=false ones are out of scope."""
        done = {r.design_id for r in self.records}
        return [t for t in self.targets() if t.related and t.id not in done]

    def is_installed(self, component_id: str) -> bool:
        return any(r.design_id == component_id for r in self.records)

    def design_frame(self, component_id: str) -> np.ndarray:
        return pose_indicator(self.component(component_id))

    def parent_poses(self, target: Component) -> tuple[np.ndarray, np.ndarray] | None:
        """(designed, as-built) pose of the Target's parent once it has been detected."""
        parent = target.parent
        if not parent or parent not in self.as_built:
            return None
        return self.design_frame(parent), self.as_built[parent]

    def world_mesh(self, component: Component) -> MeshData | None:
        """The component's mesh where the twin believes it is (as-built, else as designed)."""
        if component.mesh is None:
            return None
        pose = self.as_built.get(component.id or "")
        if pose is None:
            return component.mesh
        return component.mesh.transformed(pose @ invert(pose_indicator(component)))

    def held_covariance(self, target: Component) -> np.ndarray | None:
        """3x3 m^2 of where ``target`` will sit in the jaws: its stack's detected position (the
        grasp takes the item where perception put the stack); None when not perceived."""
        stack = self.stacks.get(target.type or "")
        covariance = getattr(getattr(stack, "uncertainty", None), "position_covariance", None)
        return None if covariance is None else np.asarray(covariance, float)

    def obstacles_for(self, target: Component) -> list[Obstacle]:
        """As-built objects near which ``target`` must keep its designed clearance."""
        obstacles = []
        for component_id, pose in self.as_built.items():
            component = self.component(component_id)
            if component_id in (target.id, target.parent) or component.mesh is None:
                continue
            expected = self._expected_pose(component)
            moved = expected @ invert(pose_indicator(component))
            obstacles.append(Obstacle(component_id, self.world_mesh(component),
                                      component.mesh.transformed(moved),
                                      pose[:3, 3] - expected[:3, 3],
                                      self.position_covariance.get(component_id)))
        return obstacles

    def _expected_pose(self, component: Component) -> np.ndarray:
        """Where the design expects it now: moved with its parent where the parent deviates."""
        design = pose_indicator(component)
        parent = self.parent_poses(component)
        if parent is not None:
            return parent[1] @ invert(parent[0]) @ design
        return design

    def scene_items(self) -> Iterator[SceneItem]:
        """Collision objects for planning, as the paper loads them."""
        for component in self.model:
            if component.mesh is None or not component.id:
                continue
            detected = component.id in self.as_built
            if component.role in COLLISION_ROLES and component.role != Role.MATERIALS:
                kind = "detected" if detected else (
                    "virtual" if component.role == Role.VIRTUAL_COLLISION else "as-built")
                yield SceneItem(component.id, component.role, self.world_mesh(component), kind)
            elif component.role == Role.AS_DESIGNED:
                # An as-designed component stands in (placeholder) until perception finds it.
                yield SceneItem(component.id, Role.AS_BUILT, self.world_mesh(component),
                                "detected" if detected else "placeholder")
            elif component.role == Role.TARGET and detected:
                yield SceneItem(component.id, Role.AS_BUILT, self.world_mesh(component),
                                "installed")
        for stack in self.stacks.values():
            mesh = stack.mesh()
            if len(mesh.faces):
                yield SceneItem(stack.object_name, Role.MATERIALS, mesh, "stack")

    def record_set(self) -> RecordSet:
        return RecordSet(list(self.records), [s.copy() for s in self.stacks.values()])

    def summary(self) -> dict[str, Any]:
        return {
            "source": self.model.source,
            "targets": [c.id for c in self.targets()],
            "remaining": [c.id for c in self.remaining_targets()],
            "as_built": {k: frame_data_from_matrix(v) for k, v in self.as_built.items()},
            "stacks": [s.to_msg() for s in self.stacks.values()],
        }

    def snapshot(self, meshes: bool = True) -> dict[str, Any]:
        """The whole twin as ``hrcc_msgs/TwinSnapshot`` (``hrcc.twin_view``): what a client
        that connects late needs to draw everything at once. ``meshes=False`` leaves the
        meshes out (they change only with ``model``)."""
        # Copies first: the workflow's thread may change the twin while the bus reads it.
        as_built_poses, sources, records = dict(self.as_built), dict(self.sources), \
            list(self.records)
        components = []
        for component in self.model:
            if not component.id or component.mesh is None:
                continue
            as_built = as_built_poses.get(component.id)
            components.append({
                "id": component.id, "name": component.name, "role": component.role or "",
                "layer": component.layer, "type": component.type or "",
                "mesh": mesh_to_msg(component.mesh) if meshes else None,
                "design_frame": frame_data_from_matrix(pose_indicator(component)),
                "as_built": None if as_built is None else frame_data_from_matrix(as_built),
                "as_built_source": sources.get(component.id),
            })
        stacks = []
        for stack in list(self.stacks.values()):
            item_mesh = stack.item() if meshes else None  # a stand-in slab when unknown
            stacks.append({"type": stack.type, "quantity": stack.quantity, "pitch": stack.pitch,
                           "bottom": frame_data_from_matrix(stack.world_T_bottom),
                           "item_mesh": None if item_mesh is None else mesh_to_msg(item_mesh)})
        return {"version": self.version, "model": self.model_version,
                "source": self.model.source, "components": components, "stacks": stacks,
                "targets": [c.id for c in self.targets()],
                "remaining": [c.id for c in self.remaining_targets()],
                "skipped": sorted(self.skipped), "records": [r.to_msg() for r in records]}

    # -- internals --------------------------------------------------------------------------

    def _stack_from_materials(self, component: Component,
                              model: BimModel) -> MaterialStack | None:
        frame, quantity = component.grip_frame, component.quantity
        if frame is None or not quantity or not component.type:
            return None
        text = component.attributes.get("Pitch", "0") or "0"
        try:
            pitch = float(text)
        except ValueError:
            pitch = math.nan
        if not math.isfinite(pitch) or pitch < 0:
            raise SchemaError(f"{component.label}: 'Pitch' must be a length in metres, got "
                              f"{text[:40]!r}")
        return MaterialStack(component.type, frame, quantity, pitch or 0.0127,
                             item_mesh=self._item_mesh(component.type, model))

    def _resting(self, pose: np.ndarray, local_vertices: np.ndarray, attitude: np.ndarray,
                 design_vertices: np.ndarray | None = None, own_id: str = "") -> np.ndarray:
        """``pose`` as perceived, or resting on a fixed As-Built surface
        (``supports.rest_on_support``): a stack seen 3 mm low is not in the floor. A
        component rests only on a surface its design stands on (``design_vertices``)."""
        lowest = None if design_vertices is None else float(design_vertices[:, 2].min())
        supports = [c.mesh.vertices for c in self.model.by_role(Role.AS_BUILT)
                    if c.mesh is not None and c.id != own_id and c.id not in self.as_built
                    and (lowest is None
                         or abs(float(c.mesh.vertices[:, 2].max()) - lowest) <= DESIGN_CONTACT)]
        rested = rest_on_support(pose, local_vertices, attitude, supports)
        return pose if rested is None else rested

    def _item_mesh(self, item_type: str, model: BimModel) -> MeshData | None:
        """One item of a stack, from the first Target of its type (None without one)."""
        item = next((c for c in model.targets_in_order() if c.type == item_type), None)
        return None if item is None else item_in_grip(item)

    def _changed(self, message: dict[str, Any]) -> None:
        self.version += 1
        message["version"] = self.version
        self._publish(message)

