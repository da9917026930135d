"""The drywall site in MuJoCo (Table 5): the wall frame where the site drew it, the magnets'
contact patches on it, panels with mass on their pallets, and the block site's gripper closing
on each panel's cubic handle (the paper's section 4).

What is simulated (docs/experiments.md):

* **the frame**: each member of the As-Designed frame's mesh (plates, studs, the sill: the
  mesh's connected parts) as a fixed box, moved by the frame's drawn deviation;
* **the magnets**: the design draws none, so a patch sits on each frame member where a panel's
  back meets it (per panel: its two studs, the plate or sill below and above), standing
  :data:`MAGNET_PROUD` out of the member's face. Each patch is a MuJoCo ``adhesion`` actuator
  of :data:`MAGNET_FORCE` per magnet along it (:func:`magnets_on`), always on (permanent
  magnets): it pulls only at a contact, so a panel let go short of the frame by
  any gap is not held and falls — as the paper says of its panels (section 6: "cannot be firmly
  held onto the frame if a minor gap between magnets exists");
* **the panels**: free boxes of gypsum board (:data:`PANEL_AREAL_MASS`), stacked on fixed
  pallets where the site drew the stacks, each with a cubic handle the jaws close on (the
  handles touch the jaws only: the site stacks the panels flush, with no room for them);
* **the gripper**: the block site's (``physics.PhysicsSite``), the squeezed handle held by its
  weld. Its jaws end at the TCP, which is the panel's centre, so they would reach into the
  panel's board: by their contact bits the jaws and palm touch no panel (so a jaw grazing a
  placed panel is not seen), only the world and the handle being grasped. The robot's links
  are not in this world.

Judged by contact before the release: the held panel touching the frame (or a placed panel)
while the hold presses it on along the tool's axis harder than :data:`PRESS_FORCE` (what the
rubber pads' friction holds), or the gripper touching a member, is a collision with the frame
(meeting the frame is the plan: the panel's place is on its face); reaching more than
:data:`EDGE_DEPTH` into a placed panel is a collision with it; after each settling a placed
panel that touches none of its magnets has dropped.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np
from hrcc.frames import translation_matrix
from hrcc.model import MeshData
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..planning.robot import RobotModel
from .errors import DrawnErrors
from .physics import (
    COLLIDE_BLOCK,
    DROPPED,
    HIT_GROUND,
    JAW_FRICTION,
    JAW_SQUEEZE,
    JAW_STIFFNESS,
    OTHER,
    SETTLE_S,
    WOOD_FRICTION,
    Box,
    PhysicsSite,
    _quat,
    _vec,
)
from .site import PALLET_HEIGHT, SimulatedSite

# Gypsum board is about 600-1000 kg/m^3 by type, and Russia's GOST caps standard board at
# 1 kg/m^2 per mm (secondary web pages, docs/experiments.md): 10 kg/m^2 at 12.7 mm is
# 790 kg/m^3, inside both. The case study's 1:2 scale halves the panels' sides, not the
# board: 7.4 kg for a large panel, 3.7 kg for the small one.
PANEL_AREAL_MASS = 10.0  # kg/m^2
# A 20 x 5 x 5 mm N38 neodymium ring magnet is rated 63.7 N of pull (dhit.pl, MP 20x5x5); a
# magnet's hold against sliding off is about 1/5 of its pull (enesmagnets.pl): 60 N each, one
# per 305 mm (12 in, a drywall screw spacing along a stud; not checked here) of every member a
# panel meets, at least one: 12 magnets, 720 N of pull, ~144 N against sliding, for a large
# panel's 73 N; 8 (480 N) for the small one.
MAGNET_FORCE = 60.0  # N per magnet
MAGNET_SPACING = 0.305  # m
# MuJoCo's adhesion pulls only at a contact (with a margin its contact would hold the panel
# off at the margin's distance), so the magnets stand 0.05 mm proud of the members' faces: a
# panel the robot puts on the face (it arrives within physics.ARRIVED, 0.02 mm) touches them.
MAGNET_PROUD = 0.00005  # m
PAPER_FRICTION = 0.5  # the board's paper face on the frame (not measured: wood-like)
PATCH_DEPTH = 0.001  # m of the member's face the patch occupies
# The rubber pads hold the handle along the tool's axis by friction, 2 jaws x 80 N x 1.0: a
# panel pressed on harder slides in the jaws, as a real one would (a collision).
PRESS_FORCE = 2 * JAW_STIFFNESS * JAW_SQUEEZE * JAW_FRICTION  # N
EDGE_DEPTH = 0.001  # m: a board's edge crushed further by its neighbour is a collision
HANDLE = 0.05  # m: the cubic handle's side
HANDLE_MASS = 0.1  # kg
COLLIDE_FRAME = "collide_frame"
CAUSES = (COLLIDE_FRAME, HIT_GROUND, DROPPED, COLLIDE_BLOCK, OTHER)
"""Failure causes of the drywall case (``collide_block``: a placed panel touched)."""
# MuJoCo pairs two geoms when one's contype bits meet the other's conaffinity. Bits of our own:
# the gripper meets the world and the handles but not the panels (its jaws end at the TCP, the
# panel's centre, inside the board); panels meet the world, the arm's links and each other.
_WORLD_BIT, _LINK_BIT, _HANDLE_BIT, _PANEL_BIT, _GRIPPER_BIT = 1, 2, 8, 16, 32
_PANEL_BITS = f'contype="{_PANEL_BIT}" conaffinity="{_WORLD_BIT | _LINK_BIT | _PANEL_BIT}"'
_HANDLE_BITS = f'contype="{_HANDLE_BIT}" conaffinity="0"'


@dataclass
class DrywallPhysics(PhysicsSite):
    """A MuJoCo world of the drywall case; ``stack`` holds every panel (stacks' bottom first),
    ``magnets[k]`` the patches of the ``k``-th panel place (any panel touching one is
    pulled)."""

    ITEM = "panel"
    NOUN = "panel"

    members: Sequence[Box] = ()
    magnets: Sequence[Sequence[Box]] = ()
    pallets: Sequence[Box] = ()
    magnet_force: float = MAGNET_FORCE
    block_width: float = HANDLE

    def __post_init__(self) -> None:
        super().__post_init__()
        self._pressed: set[str] = set()
        for name in ("palm", "jawL", "jawR"):
            geom = self.model.geom(name).id
            self.model.geom_contype[geom] = _GRIPPER_BIT
            self.model.geom_conaffinity[geom] = _WORLD_BIT | _HANDLE_BIT
        self._handles_touchable(None)
        self.data.ctrl[self._magnet_actuators()] = 1.0  # permanent magnets

    # -- the model ---------------------------------------------------------------------------

    def _fixed_xml(self) -> str:
        members = "".join(_fixed_geom(f"member{i}", box) for i, box in enumerate(self.members))
        pallets = "".join(_fixed_geom(f"pallet{i}", box) for i, box in enumerate(self.pallets))
        patches = "".join(
            f'<body name="magnet{k}_{j}">{_fixed_geom(f"magnet{k}_{j}", box, PAPER_FRICTION)}'
            '</body>' for k, place in enumerate(self.magnets) for j, box in enumerate(place))
        return members + pallets + patches

    def _fixed_geoms(self) -> tuple[str, ...]:
        return (*(f"member{i}" for i in range(len(self.members))),
                *(f"pallet{i}" for i in range(len(self.pallets))), "ground")

    def _items_xml(self) -> str:
        return "".join(_panel_xml(k, box) for k, box in enumerate(self.stack))

    def _extra_xml(self) -> str:
        magnets = "".join(f'<adhesion name="magnet{k}_{j}" body="magnet{k}_{j}" '
                          f'ctrlrange="0 1" gain="{self.magnet_force * magnets_on(box)}"/>'
                          for k, place in enumerate(self.magnets) for j, box in enumerate(place))
        return f"<actuator>{magnets}</actuator>"

    def _magnet_actuators(self) -> list[int]:
        return [self.model.actuator(f"magnet{k}_{j}").id
                for k, place in enumerate(self.magnets) for j in range(len(place))]

    def _handles_touchable(self, panel: int | None) -> None:
        """Only ``panel``'s handle can touch the jaws: in the flush stack the handles of the
        panels below the top one stand inside it, where no jaw can reach them."""
        for k in range(len(self.stack)):
            self.model.geom_contype[self.model.geom(f"handle{k}").id] = \
                _HANDLE_BIT if k == panel else 0
        for body in range(self.model.nbody):  # MuJoCo filters by the bodies' bits first
            geoms = self.model.geom_bodyid == body
            self.model.body_contype[body] = np.bitwise_or.reduce(self.model.geom_contype[geoms],
                                                                 initial=0)
            self.model.body_conaffinity[body] = np.bitwise_or.reduce(
                self.model.geom_conaffinity[geoms], initial=0)

    def close(self) -> bool:
        """Close the jaws on the handle of the panel nearest the TCP."""
        tcp = self._hand_pose()[:3, 3]
        nearest = min(range(len(self.stack)),
                      key=lambda k: float(np.linalg.norm(self.block_pose(k)[:3, 3] - tcp)))
        self._handles_touchable(nearest)
        return super().close()

    # -- judging -----------------------------------------------------------------------------

    def _between_jaws(self) -> int | None:
        """The panel whose handle both jaws touch."""
        touching: dict[int, set[str]] = {}
        for a, b in self._contact_bodies():
            for jaw, other in ((a, b), (b, a)):
                if jaw in ("jawL", "jawR") and other.startswith("handle"):
                    touching.setdefault(int(other[6:]), set()).add(jaw)
        both = [k for k, jaws in touching.items() if len(jaws) == 2]
        return both[0] if both else None

    def _judge(self) -> None:
        self._pressed = self._pressed_into()
        super()._judge()

    def _pressed_into(self) -> set[str]:
        """What the held panel is pressed into: the frame members it touches while the hold
        presses it on harder than PRESS_FORCE, the panels it reaches into deeper than
        EDGE_DEPTH (boards butt edge to edge: their contact is sideways to the press)."""
        if self.held is None:
            return set()
        held, count = f"panel{self.held}", self.data.ncon
        pressing = self._push() > PRESS_FORCE
        pressed = set()
        for geoms, dist in zip(self.data.contact.geom[:count], self.data.contact.dist[:count]):
            names = {self._geom_names[g] for g in geoms}
            if held not in names:
                continue
            (other,) = names - {held}
            if other.startswith("member") and pressing or \
                    self._item_index(other) is not None and dist < -EDGE_DEPTH:
                pressed.add(other)
        return pressed

    def _push(self) -> float:
        """The force (N) the hold puts on the held panel along the tool's axis (+: pressing it
        on; the magnets' pull and the panel's weight load it otherwise)."""
        index = self.model.equality(f"hold{self.held}").id
        rows = np.flatnonzero((self.data.efc_type == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
                              & (self.data.efc_id == index))
        if len(rows) < 3:
            return 0.0
        on_panel = -self.data.efc_force[rows[:3]]  # body1 is the hand, body2 the panel
        return float(on_panel @ self._hand_pose()[:3, 2])

    def _cause(self, mine: str, other: str, held: str | None) -> tuple[str, str] | None:
        """The held panel meeting the frame or a placed panel's edge is the plan (its place is
        there), pressing on into them is not; the gripper touching the frame never is."""
        neighbour = other.startswith("member") or self._item_index(other) is not None
        if mine == held and neighbour and other not in self._pressed:
            return None
        if other.startswith("member") and mine == held:
            return COLLIDE_FRAME, (f"the held panel was pressed into the frame ({other}) by "
                                   f"more than {PRESS_FORCE:.0f} N")
        if other.startswith("member"):
            return (COLLIDE_FRAME, f"the gripper ({mine}) touched the frame ({other})") \
                if mine in ("palm", "jawL", "jawR") else None
        return super()._cause(mine, other, held)

    def settle(self, seconds: float = SETTLE_S) -> bool:
        """Let the world settle; a placed panel then touching none of its magnets dropped."""
        ok = super().settle(seconds)
        if self.failure is None and self.judge:
            for index, design_id in self.placed.items():
                if not self.on_magnets(index):
                    return self._fail(DROPPED, f"{design_id} fell off the magnets")
        return ok and self.failure is None

    def on_magnets(self, index: int) -> bool:
        """The panel touches a magnet patch."""
        return any(other.startswith("magnet") for a, b in self._contact_bodies()
                   for mine, other in ((a, b), (b, a)) if mine == f"panel{index}")


def _fixed_geom(name: str, box: Box, friction: float = WOOD_FRICTION) -> str:
    return (f'<geom name="{name}" type="box" pos="{_vec(box.pose[:3, 3])}" '
            f'quat="{_quat(box.pose)}" size="{_vec(box.half)}" '
            f'friction="{friction} 0.005 0.0001"/>')


def _panel_xml(k: int, box: Box) -> str:
    hx, hy, hz = box.half
    mass = PANEL_AREAL_MASS * 4 * hx * hy
    return (f'<body name="panel{k}" pos="{_vec(box.pose[:3, 3])}" quat="{_quat(box.pose)}">'
            f'<freejoint/><geom name="panel{k}" type="box" size="{_vec(box.half)}" '
            f'mass="{mass:.4f}" {_PANEL_BITS} friction="{PAPER_FRICTION} 0.005 0.0001"/>'
            f'<body name="handle{k}" pos="0 0 {hz + HANDLE / 2:.6f}">'
            f'<geom name="handle{k}" type="box" size="{_vec([HANDLE / 2] * 3)}" '
            f'mass="{HANDLE_MASS}" {_HANDLE_BITS} condim="4" '
            f'friction="1 0.05 0.0001"/></body></body>')


def magnets_on(patch: Box) -> int:
    """Magnets along a patch: one per MAGNET_SPACING of its length, at least one."""
    return max(1, math.ceil(2 * max(patch.half) / MAGNET_SPACING - 1e-9))


def mesh_parts(mesh: MeshData) -> list[tuple[np.ndarray, np.ndarray]]:
    """(low, high) corners of each connected part of ``mesh`` (a frame's members)."""
    faces = np.asarray(mesh.faces)
    count = len(mesh.vertices)
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]]])
    graph = coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(count, count))
    parts, labels = connected_components(graph, directed=False)
    vertices = np.asarray(mesh.vertices, float)
    return [(vertices[labels == p].min(axis=0), vertices[labels == p].max(axis=0))
            for p in range(parts)]


def magnet_patches(panel_low: np.ndarray, panel_high: np.ndarray,
                   members: Sequence[tuple[np.ndarray, np.ndarray]]) -> list[tuple[np.ndarray,
                                                                                   np.ndarray]]:
    """Where a panel's back (its +y face, design frame) meets the members' front faces: one
    patch per member, the overlap of the two in x and z, :data:`PATCH_DEPTH` deep, standing
    :data:`MAGNET_PROUD` out of the member's face."""
    back = panel_high[1]
    patches = []
    for low, high in members:
        if abs(low[1] - back) > 1e-6:
            continue
        x0, x1 = max(low[0], panel_low[0]), min(high[0], panel_high[0])
        z0, z1 = max(low[2], panel_low[2]), min(high[2], panel_high[2])
        if x1 - x0 > 1e-6 and z1 - z0 > 1e-6:
            patches.append((np.array([x0, back - MAGNET_PROUD, z0]),
                            np.array([x1, back + PATCH_DEPTH - MAGNET_PROUD, z1])))
    return patches


def _box(world_T_design: np.ndarray, low: np.ndarray, high: np.ndarray) -> Box:
    return Box(world_T_design @ translation_matrix((low + high) / 2),
               tuple(float(h) for h in (high - low) / 2))


def drywall_physics(site: SimulatedSite, robot: RobotModel, drawn: DrawnErrors,
                    judge: bool = True, magnet_force: float = MAGNET_FORCE) -> DrywallPhysics:
    """The drywall site's world in MuJoCo, the gripper following ``robot``'s true TCP."""
    from .physics_cell import true_tcp

    deviation = site.built_off["frame"]
    members = mesh_parts(site.design.get("frame").mesh)
    places = [magnet_patches(*t.mesh.bounds(), members) for t in site.design.targets_in_order()]
    panels, pallets = [], []
    for stack in site.stacks.values():
        low, high = stack.item_mesh.bounds()
        half = tuple(float(v) for v in (high - low) / 2)
        panels += [Box(stack.item_frame(k), half) for k in range(stack.quantity)]
        below = stack.world_T_bottom @ translation_matrix(
            [0.0, 0.0, -(stack.pitch + PALLET_HEIGHT) / 2])
        pallets.append(Box(below, (half[0], half[1], PALLET_HEIGHT / 2)))
    return DrywallPhysics(
        None, panels, true_tcp(robot, drawn), judge=judge,
        members=[_box(deviation, low, high) for low, high in members],
        magnets=[[_box(deviation, low, high) for low, high in place] for place in places],
        pallets=pallets, magnet_force=magnet_force)
