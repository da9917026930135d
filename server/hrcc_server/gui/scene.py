"""The 3D view of the browser twin: the twin view model drawn with viser, and the two robots.

Every connected browser sees the same scene: the components by display state (``hrcc.twin_view``),
the KR 120 on its rail following ``/joint_states`` and, only while a plan is previewed, the
translucent "planning robot" playing ``/hrcc/preview/joint_states`` with the held item in its
gripper. Only what changed goes out: a pose update for a component that moved, a new node for
one whose look changed.
"""

from __future__ import annotations

import io
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import viser
import viser.transforms as vtf
import yourdfpy
from hrcc.frames import invert, matrix_from_frame_data
from hrcc.twin_view import Drawable, TwinView
from viser.extras import ViserUrdf

# The planning robot in magenta, half transparent: nothing else on the page is magenta (the real
# robot is KUKA orange, Targets green, the site blue and grey), so it reads on a tablet in
# daylight and a test can find it in a screenshot.
GHOST_COLOR = (0.9, 0.1, 0.85, 0.5)
HELD_COLOR = (120, 30, 200)  # the item in the ghost's gripper: violet, nearly opaque
HELD_OPACITY = 0.85
PATH_COLOR = (250, 215, 0)  # the planned TCP path: yellow, not the ghost's magenta
TCP_LINK = "tcp"
# Components per merged node, about: a component that changes look re-sends its old and its
# new chunk, not every component of both looks (a 10,000-component site stays incremental).
GROUP_CHUNK = 256

Click = Callable[[str, Any], None]  # (component id, viser click event)


def wxyz_position(pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return vtf.SO3.from_matrix(pose[:3, :3]).wxyz, pose[:3, 3].copy()


@dataclass
class _Drawn:
    handle: Any
    mesh_id: int
    look: tuple
    pose: np.ndarray


class SceneRenderer:
    """Keeps the viser scene in step with the latest :class:`TwinView`.

    The robots appear once ``/robot_description`` arrives (:meth:`set_robot`): the GUI draws
    whatever robot the server describes.
    """

    def __init__(self, server: viser.ViserServer, on_click: Click | None = None) -> None:
        self.server = server
        self.scene = server.scene
        self.on_click = on_click
        self._drawn: dict[str, _Drawn] = {}
        self._groups: dict[str, tuple[Any, tuple, list[str]]] = {}  # look -> node, members
        self.scene.set_up_direction("+z")
        self.scene.add_grid("/floor", width=12.0, height=10.0, position=(2.0, 0.0, 0.0),
                            cell_size=0.5, section_size=1.0)
        self.robot: MovingUrdf | None = None
        self.ghost: MovingUrdf | None = None  # only while a preview plays
        self.joint_names: list[str] = []
        self._ghost_root: Any = None
        self._ghost_model: yourdfpy.URDF | None = None
        self._path: Any = None
        self._kinematics: Any = None
        self._description = ""
        self._held: Any = None
        self._held_key: int | None = None
        self.held_frames = 0

    def set_robot(self, urdf_text: str) -> None:
        """Draw the robot from the URDF text (again only if it changed); the ghost is drawn
        from the same text while a preview plays."""
        if urdf_text == self._description:
            return
        self._hide_ghost()
        if self.robot is not None:
            self.robot.remove()
        self._description = urdf_text
        self.robot = MovingUrdf(self.server, _urdf(urdf_text), root_node_name="/robot")
        self._ghost_model = _urdf(urdf_text)
        self._kinematics = _urdf(urdf_text, scene=False)
        self.joint_names = list(self.robot.get_actuated_joint_names())

    # -- components -----------------------------------------------------------------------

    def draw(self, view: TwinView) -> None:
        """Clickable things (the Targets) one node each; everything else merged per look in
        chunks of about GROUP_CHUNK: a browser draws a 1,000-component site as a handful of
        objects, and a component's change re-sends its chunks only."""
        wanted = {d.key: d for d in view.drawables if d.clickable}
        looks: dict[str, list[Drawable]] = {}
        for drawable in view.drawables:
            if not drawable.clickable:
                looks.setdefault(group_key(drawable), []).append(drawable)
        groups: dict[str, list[Drawable]] = {}
        for look, members in looks.items():
            chunks = chunk_count(len(members))
            for drawable in members:
                groups.setdefault(f"{look}-{chunk_of(drawable.key, chunks)}", []).append(drawable)
        for key in [k for k in self._drawn if k not in wanted]:
            self._drawn.pop(key).handle.remove()
        for key, drawable in wanted.items():
            self._draw_one(key, drawable)
        for key in [k for k in self._groups if k not in groups]:
            self._groups.pop(key)[0].remove()
        for key, members in groups.items():
            self._draw_group(key, members)

    def _draw_group(self, key: str, members: list[Drawable]) -> None:
        signature = tuple((d.key, id(d.mesh), d.pose.tobytes()) for d in members)
        old = self._groups.get(key)
        if old is not None and old[1] == signature:
            return
        if old is not None:
            old[0].remove()
        vertices, faces = merged(members)
        handle = self.scene.add_mesh_simple(
            f"/twin/group/{key}", vertices, faces, color=members[0].color,
            opacity=None if members[0].opacity >= 1.0 else members[0].opacity,
            side="double", flat_shading=True)
        self._groups[key] = (handle, signature, [d.key for d in members])

    def _draw_one(self, key: str, drawable: Drawable) -> None:
        look = (drawable.color, round(drawable.opacity, 3), drawable.clickable)
        drawn = self._drawn.get(key)
        if drawn is not None and drawn.mesh_id == id(drawable.mesh) and drawn.look == look:
            if not np.allclose(drawn.pose, drawable.pose, atol=1e-9):
                drawn.handle.wxyz, drawn.handle.position = wxyz_position(drawable.pose)
                drawn.pose = drawable.pose.copy()
            return
        if drawn is not None:
            drawn.handle.remove()
        wxyz, position = wxyz_position(drawable.pose)
        handle = self.scene.add_mesh_simple(
            node_name(key), drawable.mesh.vertices.astype(np.float32),
            drawable.mesh.faces.astype(np.uint32), color=drawable.color,
            opacity=None if drawable.opacity >= 1.0 else drawable.opacity,
            side="double", flat_shading=True, wxyz=wxyz, position=position)
        if drawable.clickable and self.on_click is not None:
            component, callback = drawable.component, self.on_click
            handle.on_click(lambda event: callback(component, event))
        self._drawn[key] = _Drawn(handle, id(drawable.mesh), look, drawable.pose.copy())

    def drawn_keys(self) -> list[str]:
        """Every drawable on the page, merged or not."""
        return sorted([*self._drawn, *(k for g in self._groups.values() for k in g[2])])

    # -- robots ---------------------------------------------------------------------------

    def move_robot(self, joints: dict[str, float]) -> None:
        if joints and self.robot is not None:
            self.robot.update_cfg(self._configuration(joints))

    @property
    def ghost_shown(self) -> bool:
        return self.ghost is not None

    def show_preview(self, joints: dict[str, float] | None, attached: dict[str, Any] | None,
                     item: tuple[Any, np.ndarray] | None) -> np.ndarray | None:
        """The ghost at ``joints`` (gone when None), carrying ``item`` (mesh, design frame)
        while ``attached`` says it is held; the ghost's TCP position (world), if drawn.

        The ghost is added when a preview starts and removed when it ends, never hidden: the
        viser page did not apply a visibility change of the ghost's root (its scene tree kept
        ``visibility: false`` after the server set it true), so a hidden ghost stayed hidden.
        Adding and removing nodes, and moving them, reach every page."""
        if joints is None or self._ghost_model is None:
            self._hide_ghost()
            return None
        q = self._configuration(joints)
        if self.ghost is None:  # the root first, then the robot under it
            self._ghost_root = self.scene.add_frame("/ghost", show_axes=False)
            self.ghost = MovingUrdf(self.server, self._ghost_model, root_node_name="/ghost",
                                    mesh_color_override=GHOST_COLOR)
        self._kinematics.update_cfg(q)
        world_T_tcp = self._kinematics.get_transform(TCP_LINK, self._kinematics.base_link)
        # One pose, one websocket message, sent now: viser otherwise holds what was queued for
        # its 16 ms window and may split a pose's 14 joint updates (and the item) over two.
        with self.server.atomic():
            self.ghost.update_cfg(q)
            if attached is None or item is None:
                self._show_held(None)
            else:
                tcp_T_grip = np.asarray(attached["tcp_T_grip"], float)
                mesh, design_frame = item
                self._show_held((mesh, world_T_tcp @ tcp_T_grip @ invert(design_frame)))
        self.server.flush()
        return np.asarray(world_T_tcp[:3, 3], float).copy()

    def _hide_ghost(self) -> None:
        self._show_held(None)
        self.ghost = None
        if self._ghost_root is not None:  # removes the robot under it too
            self._ghost_root.remove()
            self._ghost_root = None

    def show_path(self, points: np.ndarray | None) -> None:
        """The planned TCP path as a line (world points in order); gone when None."""
        if self._path is not None:
            self._path.remove()
            self._path = None
        if points is None or len(points) < 2:
            return
        points = np.asarray(points, np.float32)
        self._path = self.scene.add_line_segments(
            "/preview_path", np.stack([points[:-1], points[1:]], axis=1), PATH_COLOR,
            thickness=4.0, thickness_units="screen")

    def _show_held(self, held: tuple[Any, np.ndarray] | None) -> None:
        if held is None:
            if self._held is not None:
                self._held.remove()
                self._held = self._held_key = None
            return
        mesh, pose = held
        if self._held is None or self._held_key != id(mesh):
            if self._held is not None:
                self._held.remove()
            self._held = self.scene.add_mesh_simple(
                "/ghost_item", mesh.vertices.astype(np.float32), mesh.faces.astype(np.uint32),
                color=HELD_COLOR, opacity=HELD_OPACITY, side="double", flat_shading=True)
            self._held_key = id(mesh)
        self._held.wxyz, self._held.position = wxyz_position(pose)
        self.held_frames += 1  # how often the ghost was drawn carrying the item

    def _configuration(self, joints: dict[str, float]) -> np.ndarray:
        return np.array([float(joints.get(name, 0.0)) for name in self.joint_names])


class MovingUrdf(ViserUrdf):
    """A ViserUrdf that re-sends only the frames that move.

    ViserUrdf recomputes and re-sends every joint's frame on each update; 11 of the cell URDF's
    18 joints are fixed. After one full update only the movable joints' frames go out, which
    was most of the GUI's CPU while the robot moves."""

    _moving: list[tuple[Any, Any]] | None = None

    def update_cfg(self, configuration: np.ndarray) -> None:
        joints = getattr(self, "_joint_map_values", None)
        if self._moving is None or joints is None:  # the first update (or a viser without them)
            super().update_cfg(configuration)
            if joints is not None:
                self._moving = [(joint, frame) for joint, frame in
                                zip(joints, self._joint_frames) if joint.type != "fixed"]
            return
        self._urdf.update_cfg(configuration)
        for joint, frame in self._moving:
            parent_T_child = self._urdf.get_transform(joint.child, joint.parent)
            frame.wxyz = vtf.SO3.from_matrix(parent_T_child[:3, :3]).wxyz
            frame.position = parent_T_child[:3, 3] * self._scale


def _urdf(text: str, scene: bool = True) -> yourdfpy.URDF:
    return yourdfpy.URDF.load(io.StringIO(text), build_scene_graph=True, load_meshes=scene,
                              build_collision_scene_graph=False, load_collision_meshes=False)


def group_key(drawable: Drawable) -> str:
    """One merged node per display state and look."""
    r, g, b = drawable.color
    return f"{drawable.display}-{r}-{g}-{b}-{round(drawable.opacity * 100)}"


def chunk_count(members: int) -> int:
    """Chunks of a look: a power of two, so that a look's size changes its chunking rarely."""
    chunks = 1
    while chunks * GROUP_CHUNK < members:
        chunks *= 2
    return chunks


def chunk_of(key: str, chunks: int) -> int:
    """A component's chunk within its look, by its key alone (stable across changes)."""
    return zlib.crc32(key.encode()) % chunks


def merged(drawables: list[Drawable]) -> tuple[np.ndarray, np.ndarray]:
    """One mesh of all ``drawables`` in world coordinates (float32 vertices, uint32 faces)."""
    vertices, faces, offset = [], [], 0
    for drawable in drawables:
        vertices.append(drawable.world_vertices())
        faces.append(drawable.mesh.faces + offset)
        offset += len(drawable.mesh.vertices)
    return (np.concatenate(vertices).astype(np.float32),
            np.concatenate(faces).astype(np.uint32))


def node_name(key: str) -> str:
    return "/twin/" + key.replace(" ", "_")


def design_item(snapshot: dict[str, Any] | None, target: str,
                meshes: dict[str, Any]) -> tuple[Any, np.ndarray] | None:
    """(mesh, designed pose indicator) of ``target`` for the ghost to carry."""
    for component in (snapshot or {}).get("components", []):
        if component["id"] == target and target in meshes:
            return meshes[target], matrix_from_frame_data(component["design_frame"])
    return None

