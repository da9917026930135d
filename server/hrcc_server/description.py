"""The robot description as ROS tools expect it: the URDF text for ``/robot_description``
and the SRDF for ``/robot_description_semantic`` (MoveIt's planning group, as compas_fab reads it).

The planning URDF (``planning/robots/``) carries collision primitives only; ROS visualizers
(RViz, Foxglove, Lichtblick, the browser twin) draw ``<visual>`` elements, so the published
description gives every link a visual copy of its collision geometry in KUKA orange (tool and
camera grey). Primitives only: no ``file://`` mesh URIs to resolve.
"""

from __future__ import annotations

import copy
import xml.etree.ElementTree as ET
from functools import lru_cache
from pathlib import Path

from .planning.robot import DEFAULT_CONFIG, RobotModel
from .robot import RobotCell

MATERIALS = {"kuka_orange": "0.93 0.45 0.05 1", "tool_grey": "0.45 0.45 0.48 1"}
TOOL_LINKS = ("tool_changer", "gripper_body", "jaw_left", "jaw_right", "camera")


def urdf_path(config_path: Path = DEFAULT_CONFIG) -> Path:
    return RobotCell.load(config_path).urdf_path


@lru_cache(maxsize=4)
def robot_description(config_path: Path = DEFAULT_CONFIG) -> str:
    """The URDF with visuals, as text."""
    root = ET.fromstring(urdf_path(config_path).read_text(encoding="utf-8"))
    for name, rgba in MATERIALS.items():
        material = ET.SubElement(root, "material", name=name)
        ET.SubElement(material, "color", rgba=rgba)
    for link in root.findall("link"):
        colour = "tool_grey" if link.get("name") in TOOL_LINKS else "kuka_orange"
        for collision in link.findall("collision"):
            visual = ET.Element("visual")
            for child in collision:
                visual.append(copy.deepcopy(child))
            ET.SubElement(visual, "material", name=colour)
            link.append(visual)
    return ET.tostring(root, encoding="unicode")


PLANNING_GROUP = "manipulator"  # MoveIt's usual name for the arm group (here: rail + 6 axes)
END_EFFECTOR = "gripper"


def disabled_collision_pairs(robot: RobotModel) -> list[tuple[str, str, str]]:
    """Link pairs the planner never checks, with SRDF's reason: what ``planning/robot.py``
    skips (joint neighbours are ``Adjacent``, the config's ``disabled_pairs`` ``Never``)."""
    links = robot.link_of_geometry
    checked = {frozenset((links[i], links[j])) for i, j in robot.self_pairs}
    configured = {frozenset(p) for p in robot.cell.collision.disabled_pairs}
    names = sorted(set(links))
    out = []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            pair = frozenset((a, b))
            if pair not in checked:
                out.append((a, b, "Never" if pair in configured else "Adjacent"))
    return out


@lru_cache(maxsize=4)
def robot_description_semantic(config_path: Path = DEFAULT_CONFIG) -> str:
    """The SRDF for ``/robot_description_semantic``: one planning group from the URDF's root to
    the TCP (the rail and the six axes), the gripper as end effector, the disabled pairs."""
    robot = RobotModel.load(config_path)
    urdf = ET.fromstring(urdf_path(config_path).read_text(encoding="utf-8"))
    root_link = _root_link(urdf)
    tcp = robot.cell.robot.tcp_frame
    srdf = ET.Element("robot", name=urdf.get("name", robot.name))
    group = ET.SubElement(srdf, "group", name=PLANNING_GROUP)
    ET.SubElement(group, "chain", base_link=root_link, tip_link=tcp)
    home = ET.SubElement(srdf, "group_state", name="home", group=PLANNING_GROUP)
    for name, value in zip(robot.joint_names, robot.home(robot.rail_travel / 2)):
        ET.SubElement(home, "joint", name=name, value=f"{float(value):.6g}")
    ET.SubElement(srdf, "end_effector", name=END_EFFECTOR, parent_link=tcp,
                  group=PLANNING_GROUP)
    for a, b, reason in disabled_collision_pairs(robot):
        ET.SubElement(srdf, "disable_collisions", link1=a, link2=b, reason=reason)
    return ET.tostring(srdf, encoding="unicode")


def _root_link(urdf: ET.Element) -> str:
    children = {joint.find("child").get("link") for joint in urdf.findall("joint")}
    return next(link.get("name") for link in urdf.findall("link")
                if link.get("name") not in children)
