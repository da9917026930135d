"""The robot's links in the MuJoCo block site: a kinematic chain held at the true joints.

The chain is built from the robot model's URDF (its kinematic tree as pinocchio loads it, and
its collision primitives without the planner's padding: the physics judges the real shapes,
the padding is the planner's margin). The grasp links (the gripper body and the jaws) are left
out: the physics models them as its gripper (``physics.PhysicsSite``).

Why joints whose positions are set, not mocap bodies: MuJoCo never generates contacts between
two bodies without degrees of freedom, and mocap bodies are such bodies, like the world's
ground and the fixed stud, so mocap links would pass through the stud unseen. Each link is
therefore a body on a hinge or slide joint, as in the URDF, and before every physics step its
joint positions are set to the true joints of the RSI point being followed (velocity zero): an
industrial position controller is far stiffer than any contact here, so the links go exactly
where the joints put them, and MuJoCo's own kinematics gives all link poses at once.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import coal
import mujoco
import numpy as np
import pinocchio as pin
from hrcc.errors import HrccError

from ..planning.robot import RobotModel

LINK_MASS = 50.0  # kg per link body (its dynamics never act: the joints are set every step)
# Contact bits (MuJoCo: a pair touches when contype of one meets conaffinity of the other):
# the world's things keep MuJoCo's default 1/1; the links are 2/1 (they touch the world, never
# each other); the gripper is 4/1 (it touches the world, never the links it is mounted on).
LINK_BITS = 'contype="2" conaffinity="1"'
GRIPPER_BITS = 'contype="4" conaffinity="1"'


@dataclass(frozen=True)
class Shape:
    """One collision primitive of a link, in its joint's frame."""

    name: str  # the MuJoCo geom's name (the URDF collision's, as pinocchio names it)
    link: str  # the URDF link it belongs to: what a failure names
    kind: str  # "box" or "cylinder" (along its z)
    size: tuple[float, ...]  # MuJoCo's: box half sizes, cylinder (radius, half length)
    pose: np.ndarray  # 4x4 in the joint's frame (the world's for a fixed shape)


@dataclass(frozen=True)
class ChainJoint:
    name: str
    parent: int  # index of the parent joint in the chain, -1 for the world
    placement: np.ndarray  # 4x4: the joint's frame in its parent's, at joint position 0
    kind: str  # "hinge" or "slide"
    axis: tuple[float, float, float]
    shapes: tuple[Shape, ...]


@dataclass(frozen=True)
class ArmChain:
    """The links as MuJoCo bodies; ``q(sample)`` gives the chain's joint positions (in
    ``joints``' order) that the robot truly has at one followed RSI point."""

    joints: tuple[ChainJoint, ...]  # parents before children
    fixed: tuple[Shape, ...]  # on the world (the rail's bed)
    q: Callable[[Any], np.ndarray]

    def xml(self) -> str:
        """The chain's bodies and the fixed shapes, for the MJCF worldbody."""
        return "".join(_shape_xml(s) for s in self.fixed) + self._bodies(-1)

    def _bodies(self, parent: int) -> str:
        out = ""
        for index, joint in enumerate(self.joints):
            if joint.parent != parent:
                continue
            out += (f'<body name="{joint.name}" pos="{vec_text(joint.placement[:3, 3])}" '
                    f'quat="{vec_text(quat_wxyz(joint.placement))}">'
                    f'<inertial pos="0 0 0" mass="{LINK_MASS}" diaginertia="5 5 5"/>'
                    f'<joint name="{joint.name}" type="{joint.kind}" '
                    f'axis="{vec_text(joint.axis)}" limited="false"/>' +
                    "".join(_shape_xml(s) for s in joint.shapes) + self._bodies(index) +
                    "</body>")
        return out

    def link_of(self) -> dict[str, str]:
        """Geom name -> the link it belongs to, for every shape."""
        shapes = list(self.fixed) + [s for j in self.joints for s in j.shapes]
        return {s.name: s.link for s in shapes}


class HeldArm:
    """The chain in one MuJoCo model: held at the joints of the point being followed, and how
    far its shapes could travel to another point."""

    def __init__(self, chain: ArmChain, model: mujoco.MjModel) -> None:
        self.chain, self.model = chain, model
        ids = [model.joint(j.name).id for j in chain.joints]
        self._qpos = model.jnt_qposadr[ids]
        self._dof = model.jnt_dofadr[ids]
        self.geoms = [model.geom(s.name).id for j in chain.joints for s in j.shapes]
        self._rbound = model.geom_rbound[self.geoms]
        self._scratch = mujoco.MjData(model)  # kinematics of a point not yet followed
        self.q = np.zeros(len(ids))

    def at(self, sample: Any) -> None:
        self.q = np.asarray(self.chain.q(sample), float)

    def hold(self, data: mujoco.MjData) -> None:
        """Before a step (or a forward pass): the links where the joints are, standing."""
        data.qpos[self._qpos] = self.q
        data.qvel[self._dof] = 0.0

    def travel(self, sample: Any, data: mujoco.MjData) -> float:
        """An upper bound of how far any point of a link moves from where it is in ``data`` to
        where ``sample`` puts it (each shape's centre shift plus its turn times its bounding
        radius)."""
        self._scratch.qpos[self._qpos] = self.chain.q(sample)
        mujoco.mj_kinematics(self.model, self._scratch)
        shift = np.linalg.norm(self._scratch.geom_xpos[self.geoms] - data.geom_xpos[self.geoms],
                               axis=1)
        turn = turn_angle(data.geom_xmat[self.geoms], self._scratch.geom_xmat[self.geoms])
        return float(np.max(shift + turn * self._rbound))


def turn_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The angles (rad) between rotations given as rows of 9 (MuJoCo's xmat) or 3x3s."""
    trace = np.einsum("ni,ni->n", np.reshape(a, (-1, 9)), np.reshape(b, (-1, 9)))
    return np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0))


def arm_chain(robot: RobotModel, true_q: Callable[[np.ndarray], np.ndarray]) -> ArmChain:
    """The robot's links (all but its grasp links) as a chain held at ``true_q(q)`` for the
    commanded joints ``q``."""
    urdf = robot.cell.urdf_path
    geometry = pin.buildGeomFromUrdf(robot.model, str(urdf), pin.GeometryType.COLLISION)
    shapes: dict[int, list[Shape]] = {}
    for geom in geometry.geometryObjects:
        link = robot.model.frames[geom.parentFrame].name
        if link not in robot.grasp_links:
            shapes.setdefault(geom.parentJoint, []).append(_shape(geom, link))
    model = robot.model
    joints = tuple(
        ChainJoint(model.names[i], model.parents[i] - 1, model.jointPlacements[i].homogeneous,
                   *_motion(model.joints[i], model.names[i]), tuple(shapes.get(i, ())))
        for i in range(1, model.njoints))
    order = [model.idx_qs[i] for i in range(1, model.njoints)]
    return ArmChain(joints, tuple(shapes.get(0, ())), lambda q: true_q(q)[order])


_AXES = {"X": (1.0, 0.0, 0.0), "Y": (0.0, 1.0, 0.0), "Z": (0.0, 0.0, 1.0)}


def _motion(joint: Any, name: str) -> tuple[str, tuple[float, float, float]]:
    kind = joint.shortname()  # JointModelRZ, JointModelPX, JointModelRevoluteUnaligned ...
    if kind[:-1] in ("JointModelR", "JointModelP") and kind[-1] in _AXES:
        return ("hinge" if kind[-2] == "R" else "slide"), _AXES[kind[-1]]
    if kind in ("JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned"):
        return ("hinge" if "Revolute" in kind else "slide"), tuple(float(v) for v in joint.axis)
    raise HrccError(f"joint {name}: a {kind} cannot be put in the physics (revolute and "
                    "prismatic joints only)")


def _shape(geom: Any, link: str) -> Shape:
    shape = geom.geometry
    if isinstance(shape, coal.Box):
        kind, size = "box", tuple(float(v) for v in shape.halfSide)
    elif isinstance(shape, coal.Cylinder):
        kind, size = "cylinder", (float(shape.radius), float(shape.halfLength))
    else:
        raise HrccError(f"collision geometry {geom.name} of {link}: only boxes and cylinders "
                        "are put in the physics")
    return Shape(geom.name, link, kind, size, geom.placement.homogeneous)


def _shape_xml(shape: Shape) -> str:
    return (f'<geom name="{shape.name}" type="{shape.kind}" size="{vec_text(shape.size)}" '
            f'pos="{vec_text(shape.pose[:3, 3])}" quat="{vec_text(quat_wxyz(shape.pose))}" '
            f'{LINK_BITS}/>')


def vec_text(values) -> str:
    """Numbers as an MJCF attribute."""
    return " ".join(f"{float(v):.6f}" for v in values)


def quat_wxyz(pose: np.ndarray) -> np.ndarray:
    """A pose's rotation as MuJoCo's quaternion (w, x, y, z); MuJoCo's own conversion (1 us,
    scipy's takes 50: it runs for the gripper's target every 4 ms cycle)."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(pose[:3, :3], dtype=float).ravel())
    return quat
