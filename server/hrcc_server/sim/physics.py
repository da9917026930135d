"""The block site in MuJoCo: free blocks with mass and friction, the stud, the ground, and the
paper's parallel gripper following the robot's TCP. The drywall case's world
(``physics_drywall``) is a subclass of it: the same gripper, stepping and judge.

What is simulated and what is not (docs/experiments.md):

* the gripper is a free body welded (stiffly: 4 ms time constant) to a MuJoCo *mocap* body
  that follows the TCP pose the real kinematics
  (``RobotModel.fk``, perturbed by the error model's robot errors) computes from every 4 ms
  point of the executed joint trajectory;
* its two jaws are position-actuated slide joints closing symmetrically about the TCP, so
  closing centres the block between them (the compensation the paper notes in section 6);
* blocks are free bodies (wood, 1 kg) stacked where the site drew the stack; the stud is a fixed
  box where the site drew it; the ground is a plane;
* the robot's links (rail bed, carriage, base, link_1..link_6, tool changer, camera: the URDF's
  primitives, ``arm_chain``) are a kinematic chain whose joints are set to the true joints of
  the followed point before every physics step.

Contacts are read after every physics step and named by what touched what: the held block or a
jaw against the stud is a collision with the stud, the held block against the ground before the
release is a hit on the ground (the paper's "excessive force on the end effector"), a link
against the stud, the ground or a block is the same cause naming the link ("link_5 touched the
stud"), and so on (:data:`CAUSES`). The first one ends the motion, as a real cell's collision
detection would.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import ClassVar

import mujoco
import numpy as np
from hrcc.frames import invert

from ..robot import CYCLE_S
from .arm_chain import GRIPPER_BITS, ArmChain, HeldArm, quat_wxyz, turn_angle, vec_text

TIMESTEP = 0.002  # s: two physics steps per 4 ms RSI cycle
CYCLE = CYCLE_S  # s: the RSI interpolation cycle the driver streams at
BLOCK_MASS = 1.0  # kg: 0.2 x 0.1 x 0.1 m of softwood (~500 kg/m^3)
WOOD_FRICTION = 0.5
JAW_FRICTION = 1.0  # rubber pads
JAW_OPEN = 0.010  # m: clearance of each open jaw beyond the block's face
JAW_SQUEEZE = 0.01  # m: how far past the block's face a closing jaw is driven
JAW_STIFFNESS = 8000.0  # N/m: position servo of each jaw (squeeze 80 N, under its 150 N cap)
FAR = 0.03  # m: farther than this from everything, the gripper cannot touch anything soon
LEAP = 10  # RSI points passed at once when far (40 ms, < 1 cm at the paper's speeds)
ARRIVED = 2e-5  # m: the gripper stands where the robot stopped
ARRIVAL_STEPS = 100  # at most 0.2 s of settling at the end of a motion
SETTLE_S = 0.6  # s of physics after a release before a placed block is read
HAND_MASS = 10.0  # kg: the gripper body the arm carries (a heavy one tracks stiffly)
GRIPPER_S = 0.4  # s the jaws take to close or open (the robot stands still)

COLLIDE_STUD = "collide_stud"
HIT_GROUND = "hit_ground"
DROPPED = "dropped"
COLLIDE_BLOCK = "collide_block"
OTHER = "other"
CAUSES = (COLLIDE_STUD, HIT_GROUND, DROPPED, COLLIDE_BLOCK, OTHER)
"""Failure causes, named as in the paper's Table 3 (plus a collision with a placed block)."""


@dataclass(frozen=True)
class Box:
    """A box: centre pose (4x4 world) and half sizes (m)."""

    pose: np.ndarray
    half: tuple[float, float, float]


@dataclass
class Failure:
    cause: str
    detail: str
    time_s: float
    phase: str = ""  # the motion segment (or gripper action) it happened in


@dataclass
class PhysicsSite:
    """A MuJoCo world of the block case; ``tcp(q)`` is where the TCP truly is at joints ``q``.

    A subclass gives another case's world (``physics_drywall``): its fixed things
    (:meth:`_fixed_xml`, :meth:`_fixed_geoms`), its items' bodies (:meth:`_items_xml`, named
    :attr:`ITEM` and their index) and extra MJCF (:meth:`_extra_xml`)."""

    ITEM: ClassVar[str] = "block"  # the items' MuJoCo body and geom names: ITEM + index
    NOUN: ClassVar[str] = "block"  # what an item is called in a failure's detail

    stud: Box | None  # None: no stud (a subclass's world)
    stack: Sequence[Box]  # bottom first
    tcp: Callable[[np.ndarray], np.ndarray]
    # The robot model's gripper (planning/robots/kr120_r2700_2_kl4000.urdf, TCP frame): jaws
    # 60 x 30 x 110 mm ending at the TCP, open 10 mm beyond a 100 mm block; body above them.
    jaw_half: tuple[float, float, float] = (0.03, 0.015, 0.055)  # x along the block, y, z
    block_width: float = 0.10  # the jaws close on this (the block's y extent)
    judge: bool = True  # False: contacts are not failures (Table 4 measures poses only)
    failure: Failure | None = None
    held: int | None = None  # index of the block between the jaws
    placed: dict[int, str] = field(default_factory=dict)  # block index -> design id
    time_s: float = 0.0
    release_pose: dict[str, np.ndarray] = field(default_factory=dict)  # just before release
    phase: str = ""  # what the robot is doing: a plan segment's name, "close", "release"
    arm: ArmChain | None = None  # the robot's links; None: the gripper alone (samples are poses)

    def __post_init__(self) -> None:
        self.model = mujoco.MjModel.from_xml_string(self._xml())
        self.data = mujoco.MjData(self.model)
        self._body = {mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_BODY, i): i
                      for i in range(self.model.nbody)}
        self._mocap = int(self.model.body_mocapid[self._body["target"]])
        self._arm = HeldArm(self.arm, self.model) if self.arm is not None else None
        self._link_of = self.arm.link_of() if self.arm is not None else {}
        mujoco.mj_forward(self.model, self.data)
        self._jaw_target = 0.0
        self._hand_qpos = self.model.jnt_qposadr[self.model.body_jntadr[self._body["hand"]]]
        self._hand_dof = self.model.jnt_dofadr[self.model.body_jntadr[self._body["hand"]]]
        self._grasp_offset: np.ndarray | None = None  # tcp_T_block at the grasp
        self._picked_from: np.ndarray | None = None  # where the held block lay
        self._released: int | None = None  # the jaws may still touch the block they let go
        self._geom_names = [self.model.geom(i).name for i in range(self.model.ngeom)]
        ids = {name: i for i, name in enumerate(self._geom_names)}
        self._gripper_geoms = [ids[name] for name in _GRIPPER]
        self._block_geoms = [ids[f"{self.ITEM}{k}"] for k in range(len(self.stack))]
        self._world_geoms = [ids[name] for name in self._fixed_geoms()]
        self._jaw_actuators = [self.model.actuator(f"jaw{side}").id for side in "LR"]
        self._item_motion: tuple[int, float, np.ndarray] | None = None  # tool_wrench's last

    # -- the model ---------------------------------------------------------------------------

    def _fixed_xml(self) -> str:
        """The world's fixed things beside the ground."""
        assert self.stud is not None
        return (f'<body name="stud" pos="{_vec(self.stud.pose[:3, 3])}" '
                f'quat="{_quat(self.stud.pose)}"><geom name="stud" type="box" '
                f'size="{_vec(self.stud.half)}"/></body>')

    def _fixed_geoms(self) -> tuple[str, ...]:
        """The fixed geoms the gripper and its item must keep :data:`FAR` from to leap."""
        return ("stud", "ground")

    def _items_xml(self) -> str:
        return "".join(
            f'<body name="block{k}" pos="{_vec(b.pose[:3, 3])}" quat="{_quat(b.pose)}">'
            f'<freejoint/><geom name="block{k}" type="box" size="{_vec(b.half)}" '
            f'mass="{BLOCK_MASS}" friction="{WOOD_FRICTION} 0.005 0.0001"/></body>'
            for k, b in enumerate(self.stack))

    def _extra_xml(self) -> str:
        """MJCF elements after the actuators (a subclass's contact exclusions, magnets)."""
        return ""

    def _xml(self) -> str:
        jx, jy, jz = self.jaw_half
        opened = self.block_width / 2 + JAW_OPEN + jy
        jaws = "".join(
            f'<body name="jaw{side}" gravcomp="1" pos="0 {sign * opened:.6f} {-jz:.6f}">'
            f'<joint name="jaw{side}" type="slide" axis="0 {-sign} 0" range="-0.01 0.2" '
            f'damping="40"/><geom name="jaw{side}" type="box" size="{jx} {jy} {jz}" mass="0.3" '
            f'condim="4" friction="{JAW_FRICTION} 0.05 0.0001" {GRIPPER_BITS}/></body>'
            for side, sign in (("L", 1), ("R", -1)))
        actuators = "".join(
            f'<position name="jaw{side}" joint="jaw{side}" kp="{JAW_STIFFNESS}" '
            f'forcerange="-150 150" ctrlrange="-0.01 0.2"/>' for side in "LR")
        holds = "".join(f'<weld name="hold{k}" body1="hand" body2="{self.ITEM}{k}" active="false" '
                        f'solref="{2 * TIMESTEP} 1" solimp="0.99 0.999 0.0005"/>'
                        for k in range(len(self.stack)))
        return f"""<mujoco model="hrcc block site">
  <option timestep="{TIMESTEP}" cone="elliptic" impratio="10"/>
  <default><geom solref="{2 * TIMESTEP} 1" solimp="0.99 0.999 0.0005"/></default>
  <worldbody>
    <geom name="ground" type="plane" size="10 10 0.1" friction="{WOOD_FRICTION} 0.005 0.0001"/>
    {self._fixed_xml()}
    {self._items_xml()}
    {self.arm.xml() if self.arm is not None else ""}
    <body name="target" mocap="true" pos="0 0 3"/>
    <body name="hand" pos="0 0 3" gravcomp="1">
      <inertial pos="0 0 -0.17" mass="{HAND_MASS}" diaginertia="0.1 0.1 0.1"/>
      <freejoint/>
      <geom name="palm" type="box" size="0.07 0.11 0.06" pos="0 0 -0.17"
            mass="0" {GRIPPER_BITS}/>
      {jaws}
    </body>
  </worldbody>
  <equality>
    <weld body1="hand" body2="target" solref="{2 * TIMESTEP} 1" solimp="0.99 0.999 0.0005"/>
    {holds}
  </equality>
  <actuator>{actuators}</actuator>
  {self._extra_xml()}
</mujoco>"""

    # -- moving ------------------------------------------------------------------------------

    def place_hand(self, world_T_tcp: np.ndarray) -> None:
        """Put the gripper at a pose without simulating the way there (the scan's moves)."""
        self._set_mocap(world_T_tcp)
        a, d = self._hand_qpos, self._hand_dof
        self.data.qpos[a:a + 3] = world_T_tcp[:3, 3]
        self.data.qpos[a + 3:a + 7] = _quat_array(world_T_tcp)
        self.data.qvel[d:d + 6] = 0.0
        if self._arm is not None:
            self._arm.hold(self.data)
        mujoco.mj_forward(self.model, self.data)

    def stand_at(self, sample: np.ndarray) -> None:
        """Put the robot (its links and the gripper) where it stands at one RSI point, without
        simulating the way there (the scan's moves)."""
        self._arm_at(sample)
        self.place_hand(self.tcp(np.asarray(sample, float)))

    def _arm_at(self, sample: np.ndarray) -> None:
        if self._arm is not None:
            self._arm.at(np.asarray(sample, float))

    def follow(self, samples: Sequence[np.ndarray]) -> int | None:
        """Follow one motion's joint vectors, one RSI cycle apart, and arrive at its end.
        Returns the index of the point where a failure stopped it, None when it ran to the
        end."""
        stopped = self.stream(samples)
        if stopped is not None:
            return stopped
        return None if self.arrive() else len(samples) - 1

    def stream(self, samples: Sequence[np.ndarray]) -> int | None:
        """Follow joint vectors one RSI cycle apart (a motion's, or a stretch of a controller's
        stream). Returns the index of the point where a failure stopped it, or None.

        While the gripper, its block and the links are more than :data:`FAR` from everything
        else nothing can touch, so up to :data:`LEAP` points (fewer, if any of their points
        could travel more than half of FAR) are passed kinematically at once (the links, the
        hand and what it holds put at the last of them); near anything every 4 ms point is
        simulated."""
        index, count = 0, len(samples)
        while index < count:
            if self.failure is not None:
                return index
            if count - index > 1 and self._far():
                leap = min(count - index, LEAP)
                travel = self._travel(samples[index + leap - 1])
                if travel > FAR / 2 and leap > 1:  # fast: shorter leaps, never into contact
                    leap = max(1, int(leap * FAR / 2 / travel))
                index += leap
                self._leap(samples[index - 1], leap)
                continue
            self._arm_at(samples[index])
            self._set_mocap(self.tcp(np.asarray(samples[index], float)))
            if not self._step(CYCLE):
                return index
            index += 1
        return None

    def arrive(self) -> bool:
        """The robot stands at the motion's end: let the gripper settle onto it (the weld lags
        a moving target by ~1 mm at 0.15 m/s; a robot's controller arrives exactly)."""
        target = self.data.mocap_pos[self._mocap]
        for _ in range(ARRIVAL_STEPS):
            if np.linalg.norm(self._hand_pose()[:3, 3] - target) < ARRIVED:
                break
            if not self._step(TIMESTEP):
                return False
        return True

    def _hand_geoms(self) -> list[int]:
        """The gripper's geoms and the held block's."""
        return self._gripper_geoms + ([self._block_geoms[self.held]]
                                      if self.held is not None else [])

    def _moving_geoms(self) -> list[int]:
        """The hand's geoms and the links' (not the rail's fixed bed)."""
        return self._hand_geoms() + (self._arm.geoms if self._arm is not None else [])

    def _far(self) -> bool:
        """Nothing within FAR of the gripper, the held block or a link. Bounding spheres first
        (MuJoCo's ``geom_rbound``): only the pairs whose spheres come within FAR are measured."""
        moving = np.array(self._moving_geoms())
        others = np.array([g for k, g in enumerate(self._block_geoms) if k != self.held] +
                          self._world_geoms)
        xpos, rbound = self.data.geom_xpos, self.model.geom_rbound
        plane = self.model.geom_type[others] == mujoco.mjtGeom.mjGEOM_PLANE
        gap = np.linalg.norm(xpos[moving][:, None] - xpos[others][None], axis=2) - \
            rbound[moving][:, None] - rbound[others][None]
        for column in np.flatnonzero(plane):  # a plane's sphere is nothing: its height
            normal = self.data.geom_xmat[others[column]].reshape(3, 3)[:, 2]
            gap[:, column] = (xpos[moving] - xpos[others[column]]) @ normal - rbound[moving]
        return all(mujoco.mj_geomDistance(self.model, self.data, int(moving[i]),
                                          int(others[j]), FAR, None) >= FAR
                   for i, j in np.argwhere(gap < FAR))

    def _travel(self, sample: np.ndarray) -> float:
        """An upper bound of how far any point of the gripper, its block or a link travels
        from where it is to where ``sample`` puts it: the TCP's shift plus its turn times the
        hand's reach, and the links' (``HeldArm.travel``)."""
        pose, hand = self.tcp(np.asarray(sample, float)), self._hand_pose()
        geoms = self._hand_geoms()
        reach = np.linalg.norm(self.data.geom_xpos[geoms] - hand[:3, 3], axis=1) + \
            self.model.geom_rbound[geoms]
        turn = float(turn_angle(hand[:3, :3], pose[:3, :3])[0])
        travel = float(np.linalg.norm(pose[:3, 3] - hand[:3, 3])) + turn * float(reach.max())
        if self._arm is not None:
            travel = max(travel, self._arm.travel(np.asarray(sample, float), self.data))
        return travel

    def _leap(self, sample: np.ndarray, points: int) -> None:
        world_T_tcp = self.tcp(np.asarray(sample, float))
        held = None if self.held is None else self.block_pose(self.held)
        before = self._hand_pose()
        self._arm_at(sample)
        self.place_hand(world_T_tcp)
        if held is not None:
            self._put_block(self.held, world_T_tcp @ invert(before) @ held)
            mujoco.mj_forward(self.model, self.data)
        self.time_s += points * CYCLE

    def _put_block(self, index: int, pose: np.ndarray) -> None:
        joint = self.model.body_jntadr[self._body[f"{self.ITEM}{index}"]]
        a, d = self.model.jnt_qposadr[joint], self.model.jnt_dofadr[joint]
        self.data.qpos[a:a + 3] = pose[:3, 3]
        self.data.qpos[a + 3:a + 7] = _quat_array(pose)
        self.data.qvel[d:d + 6] = 0.0

    def close(self) -> bool:
        """Close the jaws where the hand stands; the block between them is held."""
        self.phase = "close"
        self._jaw_target = JAW_OPEN + JAW_SQUEEZE
        ok = self._step(GRIPPER_S)
        block = self._between_jaws()
        if block is None:
            return self._fail(OTHER, "the jaws closed on nothing")
        self.held, self._released = block, None
        self._picked_from = self.block_pose(block)
        self._grasp_offset = invert(self._hand_pose()) @ self._picked_from
        self._hold(block, self._grasp_offset)
        return ok

    def open(self, design_id: str) -> bool:
        """Open the jaws; the held block falls to where it rests, recorded as ``design_id``."""
        self.phase = "release"
        if self.held is not None:
            self.release_pose[design_id] = self.block_pose(self.held)
            self.placed[self.held] = design_id
            self._released = self.held
        if self.held is not None:
            self._hold(self.held, None)
        self.held, self._grasp_offset = None, None
        self._jaw_target = 0.0
        return self._step(GRIPPER_S)

    def put_back(self) -> None:
        """A person takes the held block out of the jaws and puts it back where it lay; the
        jaws are opened."""
        if self.held is not None and self._picked_from is not None:
            self._hold(self.held, None)
            self._put_block(self.held, self._picked_from)
        self.held, self._grasp_offset, self._jaw_target = None, None, 0.0
        mujoco.mj_forward(self.model, self.data)

    def install_by_hand(self, design_id: str, pose: np.ndarray) -> bool:
        """A person takes the top block of the stack and puts it at ``pose``, where it settles;
        False when no block is left."""
        left = [k for k in range(len(self.stack)) if k not in self.placed and k != self.held]
        if not left:
            return False
        top = max(left, key=lambda k: self.block_pose(k)[2, 3])
        self._put_block(top, pose)
        self.placed[top] = design_id
        mujoco.mj_forward(self.model, self.data)
        return True

    def _hold(self, block: int, hand_T_block: np.ndarray | None) -> None:
        """The squeezed jaws hold the block rigidly (friction's static hold as a weld: MuJoCo's
        soft contacts let a clamped block creep millimetres, which real rubber pads do not)."""
        index = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_EQUALITY, f"hold{block}")
        if hand_T_block is not None:
            # relpose: body2 (the block) in body1's (the hand's) frame
            self.model.eq_data[index, 3:6] = hand_T_block[:3, 3]
            self.model.eq_data[index, 6:10] = _quat_array(hand_T_block)
            self.model.eq_data[index, 0:3] = 0.0
        self.data.eq_active[index] = hand_T_block is not None

    def settle(self, seconds: float = SETTLE_S) -> bool:
        return self._step(seconds)

    # -- reading -----------------------------------------------------------------------------

    def block_pose(self, index: int) -> np.ndarray:
        body = self._body[f"{self.ITEM}{index}"]
        pose = np.eye(4)
        pose[:3, :3] = self.data.xmat[body].reshape(3, 3)
        pose[:3, 3] = self.data.xpos[body]
        return pose

    def placed_poses(self) -> dict[str, np.ndarray]:
        return {design_id: self.block_pose(k) for k, design_id in self.placed.items()}

    def _hand_pose(self) -> np.ndarray:
        body = self._body["hand"]
        pose = np.eye(4)
        pose[:3, :3] = self.data.xmat[body].reshape(3, 3)
        pose[:3, 3] = self.data.xpos[body]
        return pose

    def _between_jaws(self) -> int | None:
        """The block both jaws touch."""
        touching: dict[int, set[str]] = {}
        for a, b in self._contact_bodies():
            for jaw, other in ((a, b), (b, a)):
                if jaw in ("jawL", "jawR") and self._item_index(other) is not None:
                    touching.setdefault(self._item_index(other), set()).add(jaw)
        both = [k for k, jaws in touching.items() if len(jaws) == 2]
        return both[0] if both else None

    # -- stepping and judging ----------------------------------------------------------------

    def _set_mocap(self, world_T_tcp: np.ndarray) -> None:
        self.data.mocap_pos[self._mocap] = world_T_tcp[:3, 3]
        self.data.mocap_quat[self._mocap] = _quat_array(world_T_tcp)

    def _step(self, seconds: float) -> bool:
        self.data.ctrl[self._jaw_actuators] = self._jaw_target
        step = self.model.opt.timestep  # TIMESTEP, or a subclass's for a while
        for _ in range(max(1, round(seconds / step))):
            if self._arm is not None:
                self._arm.hold(self.data)  # the links are where the joints are, not pushed
            self._before_step()
            mujoco.mj_step(self.model, self.data)
            self.time_s += step
            if self.failure is None and self.judge:
                self._judge()
            if self.failure is not None:
                return False
        return True

    def _before_step(self) -> None:
        """Forces of a subclass's world applied before each physics step (magnets)."""

    def tool_wrench(self) -> np.ndarray:
        """What a force/torque sensor at the flange measures, before its errors
        (``physics_ft``): Fx, Fy, Fz (N), Tx, Ty, Tz (N m) in the TCP's axes about the TCP.

        The world's wrench on the tool and what it holds (contacts on the jaws, the palm and
        the held item; forces applied to the item: the magnets'), less the held item's inertia
        (its mass times its acceleration since the last reading: what the grasp passes on),
        its weight left out as a controller's load data compensates it. (Not the grasp's
        constraint forces: the jaws' contacts share the load with the hold's weld, whose
        torque MuJoCo reports in a frame of its own.) Read once per RSI cycle."""
        mine = set(self._gripper_geoms)
        body = None
        if self.held is not None:  # the item's geoms (and its handle's: the same root body)
            body = self._body[f"{self.ITEM}{self.held}"]
            mine.update(np.flatnonzero(self.model.body_rootid[self.model.geom_bodyid] == body
                                       ).tolist())
        tcp = self._hand_pose()
        force, torque = np.zeros(3), np.zeros(3)
        local = np.zeros(6)
        count = self.data.ncon
        if count:
            mask = np.zeros(self.model.ngeom, bool)
            mask[list(mine)] = True
            ours = mask[self.data.contact.geom[:count]]
            for i in np.flatnonzero(ours[:, 0] != ours[:, 1]):  # not between tool and item
                mujoco.mj_contactForce(self.model, self.data, int(i), local)
                contact = self.data.contact[int(i)]
                # the contact frame's first axis points from geom1 to geom2: geom1 pushes geom2
                on_second = contact.frame.reshape(3, 3).T @ local[:3]
                on_mine = on_second if ours[i, 1] else -on_second
                force += on_mine
                torque += _cross(contact.pos - tcp[:3, 3], on_mine)
        velocity, last = None, self._item_motion
        if body is not None:
            applied = self.data.xfrc_applied[body]  # a subclass's magnets
            force += applied[:3]
            torque += applied[3:] + _cross(self.data.xipos[body] - tcp[:3, 3], applied[:3])
            dof = self.model.jnt_dofadr[self.model.body_jntadr[body]]
            velocity = (body, self.time_s, self.data.qvel[dof:dof + 3].copy())
            if last is not None and last[0] == body and self.time_s > last[1]:
                acceleration = (velocity[2] - last[2]) / (self.time_s - last[1])
                force -= self.model.body_subtreemass[body] * acceleration
        self._item_motion = velocity
        rotation = tcp[:3, :3]
        return np.concatenate([rotation.T @ force, rotation.T @ torque])

    def _contact_bodies(self) -> list[tuple[str, str]]:
        """Names of the geom pairs in contact (penetrating) now."""
        count = self.data.ncon
        if count == 0:
            return []
        pairs = self.data.contact.geom[:count][self.data.contact.dist[:count] <= 0]
        return [(self._geom_names[a], self._geom_names[b]) for a, b in pairs]

    def _judge(self) -> None:
        held = f"{self.ITEM}{self.held}" if self.held is not None else None
        for a, b in self._contact_bodies():
            for mine, other in ((a, b), (b, a)):
                cause = self._cause(mine, other, held)
                if cause is not None:
                    self._fail(*cause)
                    return
        if held is not None and self._grasp_offset is not None:
            now = invert(self._hand_pose()) @ self.block_pose(self.held)
            slip = float(np.linalg.norm(now[:3, 3] - self._grasp_offset[:3, 3]))
            if slip > 0.01:
                self._fail(DROPPED, f"the {self.NOUN} slipped {slip * 1000:.0f} mm in the jaws")

    def _cause(self, mine: str, other: str, held: str | None) -> tuple[str, str] | None:
        """What a contact of the gripper, the held block or a link (``mine``) with ``other``
        means."""
        link = self._link_of.get(mine)
        if link is not None:
            return self._link_cause(link, other, held)
        if mine != held and mine not in _GRIPPER:
            return None
        what = f"the held {self.NOUN}" if mine == held else f"the gripper ({mine})"
        if other == "stud":
            return COLLIDE_STUD, f"{what} touched the stud"
        if other == "ground" and (mine != held or self.phase not in _LEAVING_THE_FLOOR):
            return HIT_GROUND, f"{what} touched the ground before the release"
        index = self._item_index(other)
        if index is not None and other != held and index in self.placed \
                and not (mine in _GRIPPER and index == self._released):
            return COLLIDE_BLOCK, f"{what} touched the placed {self.placed[index]}"
        return None

    def _item_index(self, geom: str) -> int | None:
        """The item a geom named ITEM + index is, or None."""
        rest = geom[len(self.ITEM):]
        return int(rest) if geom.startswith(self.ITEM) and rest.isdigit() else None

    def _link_cause(self, link: str, other: str, held: str | None) -> tuple[str, str] | None:
        """A link touching the stud, the ground or any block (the links touch nothing else)."""
        if other == "stud":
            return COLLIDE_STUD, f"{link} touched the stud"
        if other == "ground":
            return HIT_GROUND, f"{link} touched the ground"
        if other not in self._geom_names:
            return None
        geom = self._geom_names.index(other)
        if geom not in self._block_geoms:
            return OTHER, f"{link} touched {other}"
        index = self._block_geoms.index(geom)
        what = ("the held block" if other == held else f"the placed {self.placed[index]}"
                if index in self.placed else "a block of the stack")
        return COLLIDE_BLOCK, f"{link} touched {what}"

    def _fail(self, cause: str, detail: str) -> bool:
        if self.failure is None:
            self.failure = Failure(cause, detail, self.time_s, self.phase)
        return False


_GRIPPER = ("palm", "jawL", "jawR")
_LEAVING_THE_FLOOR = ("close", "lift")  # the bottom block of the stack lies on the floor


_vec, _quat_array = vec_text, quat_wxyz  # the MJCF helpers the links' chain shares


def _quat(pose: np.ndarray) -> str:
    return _vec(_quat_array(pose))


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b of two 3-vectors (numpy's cross costs ten times more on one pair)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                     a[0] * b[1] - a[1] * b[0]])


def tilt_deg(pose: np.ndarray) -> float:
    """How far a block's z axis leans from the vertical (deg)."""
    return float(np.degrees(np.arccos(np.clip(pose[2, 2], -1.0, 1.0))))
