"""A block placed 1 mm beside the 1.2 m stud (Table 3's smallest gap): the planner finds a
motion, and the fcl oracle finds neither the arm nor the held block touching the stud on it."""

import fcl
import numpy as np
import pytest
from hrcc_server.planning import cases
from hrcc_server.planning.fcl_shapes import fcl_mesh
from hrcc_server.planning.pick_place import plan_pick_and_place, stack_request

GAP = 0.001


@pytest.fixture(scope="module")
def beside(robot):
    case = cases.blocks_case(robot)
    task = case.tasks[0]
    stud = case.scene.world_mesh("stud")
    place = task.place_grip.copy()
    place[0, 3] += stud[0][:, 0].max() + GAP - (place[0, 3] - 0.1)  # its -x face 1 mm away
    request = stack_request(case.stacks[task.stack], case.start_q, place, task.item)
    return case, request, stud, plan_pick_and_place(robot, case.scene, request)


def _distance(vertices, faces, pose, stud) -> float:
    block = fcl.CollisionObject(fcl_mesh(vertices, faces),
                                fcl.Transform(pose[:3, :3].copy(), pose[:3, 3].copy()))
    wall = fcl.CollisionObject(fcl_mesh(*stud), fcl.Transform())
    return fcl.distance(block, wall, fcl.DistanceRequest(), fcl.DistanceResult())


def test_a_place_1_mm_beside_the_stud_is_found_and_clear_of_it(robot, oracle, tools, beside):
    _, request, stud, plan = beside
    assert plan.ok, plan.failure
    vertices, faces = request.item_mesh
    tcp_T_item = np.linalg.inv(plan.grip_T_tcp)
    held = {"lift", "transfer", "pre_place", "place"}
    for segment in plan.segments:
        item = (vertices, faces, tcp_T_item) if segment.name in held else None
        for q in tools.densify(segment.path):
            assert oracle.collisions(q, {"stud": stud}, item) == [], segment.name
    placed = plan.placed_grip(robot)
    gap = _distance(vertices, faces, placed, stud)
    assert gap == pytest.approx(GAP, abs=2e-4)
    # Free motion ends away from the stud: the place comes in from the side clearance.
    arrived = robot.fk(plan.segment("transfer").path[-1]) @ tcp_T_item
    assert _distance(vertices, faces, arrived, stud) > 0.015
