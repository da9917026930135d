"""The MuJoCo block site on its own: determinism, a 2 mm drop, what counts as a collision."""

import numpy as np
import pytest
from hrcc.frames import rotation_matrix, translation_matrix
from hrcc_server.sim.physics import COLLIDE_STUD, HIT_GROUND, Box, PhysicsSite, tilt_deg

DOWN = np.diag([1.0, -1.0, -1.0, 1.0])  # TCP z into the block's top face
HALF = (0.10, 0.05, 0.05)
STUD = Box(translation_matrix([1.419, 1.2, 0.6]), (0.019, 0.0445, 0.6))


def _stack(x=1.0, y=-1.0, yaw=0.03, count=2):
    base = translation_matrix([x, y, 0.05]) @ rotation_matrix([0, 0, 1], yaw)
    return [Box(translation_matrix([0, 0, 0.1 * k]) @ base, HALF) for k in range(count)]


def _line(a, b, steps, yaw=0.03):
    a, b = np.asarray(a, float), np.asarray(b, float)
    turn = rotation_matrix([0, 0, 1], yaw)
    return [translation_matrix(a + (b - a) * s) @ turn @ DOWN for s in np.linspace(0, 1, steps)]


def _pick_and_carry(site, top, goal):
    """Down onto the top block, close, up, across, down to ``goal`` (TCP points)."""
    site.place_hand(_line(top + [0, 0, 0.1], top, 2)[0])
    stopped = site.follow(_line(top + [0, 0, 0.1], top, 100))
    assert stopped is None and site.close(), site.failure
    up, over = top + [0, 0, 0.15], np.asarray(goal, float) + [0, 0, 0.15]
    for phase, points in (("lift", _line(top, up, 100)), ("transfer", _line(up, over, 300)),
                          ("place", _line(over, goal, 200))):
        site.phase = phase  # as the driver names the plan's segments
        stopped = site.follow(points)
        if stopped is not None:
            return stopped
    return None


def _site():
    return PhysicsSite(STUD, _stack(), tcp=lambda pose: pose)


def test_the_same_motion_gives_bit_identical_poses():
    runs = []
    for _ in range(2):
        site = _site()
        _pick_and_carry(site, np.array([1.0, -1.0, 0.15]), [1.6, 1.2, 0.052])
        site.open("block-1")
        site.settle()
        runs.append(np.array([site.block_pose(k) for k in range(2)]))
    assert np.array_equal(runs[0], runs[1])
    assert not np.allclose(runs[0][1][:3, 3], [1.0, -1.0, 0.15], atol=0.1)  # it did move


def test_a_block_released_2_mm_above_the_floor_lands_flat_where_it_was_let_go():
    site = _site()
    assert _pick_and_carry(site, np.array([1.0, -1.0, 0.15]), [1.6, 1.2, 0.052]) is None
    let_go = site.block_pose(1)
    assert let_go[2, 3] == pytest.approx(0.052, abs=0.0005)  # held where the TCP is
    site.open("block-1")
    assert site.settle()
    landed = site.placed_poses()["block-1"]
    assert landed[2, 3] == pytest.approx(0.05, abs=0.0005)  # on the floor (soft contact)
    assert np.linalg.norm(landed[:2, 3] - let_go[:2, 3]) < 0.001
    assert tilt_deg(landed) < 0.5
    assert site.failure is None


def test_closing_centres_the_block_between_the_jaws():
    site = _site()
    top = np.array([1.0, -1.0 + 0.006, 0.15])  # the hand 6 mm off the block's centre line
    site.place_hand(_line(top + [0, 0, 0.1], top, 2)[0])
    site.follow(_line(top + [0, 0, 0.1], top, 100))
    before = site.block_pose(1)[:3, 3].copy()
    assert site.close()
    moved = site.block_pose(1)[:3, 3] - before
    hand_y = np.asarray(top)[1]
    assert abs(site.block_pose(1)[1, 3] - hand_y) < 0.0005  # centred on the jaws
    assert abs(moved[1]) == pytest.approx(0.006, abs=0.0015)


def test_a_block_carried_into_the_stud_or_the_floor_is_a_named_failure():
    into_stud = _site()
    # the block's near face 10 mm inside the stud's face (x 1.438)
    assert _pick_and_carry(into_stud, np.array([1.0, -1.0, 0.15]), [1.528, 1.2, 0.052]) \
        is not None
    assert into_stud.failure.cause == COLLIDE_STUD
    into_floor = _site()
    assert _pick_and_carry(into_floor, np.array([1.0, -1.0, 0.15]), [1.7, 1.2, 0.047]) \
        is not None
    assert into_floor.failure.cause == HIT_GROUND
    assert into_floor.failure.phase == "place"


def test_a_block_put_back_by_hand_lies_where_it_was_picked_and_the_jaws_hold_nothing():
    site = _site()
    top = np.array([1.0, -1.0, 0.15])
    lay = site.block_pose(1)
    _pick_and_carry(site, top, [1.6, 1.2, 0.3])  # held high in the air
    assert site.held == 1 and not np.allclose(site.block_pose(1)[:3, 3], lay[:3, 3], atol=0.1)
    site.put_back()
    assert site.held is None
    assert site.settle() and np.allclose(site.block_pose(1)[:3, 3], lay[:3, 3], atol=0.002)


def test_a_restarted_served_site_has_its_placed_blocks_where_its_snapshot_says():
    """``hrcc serve --physics --journal``: the site restored from its snapshot, the physics
    rebuilt from it (the placed block where it settled, three left on the stack)."""
    from hrcc_server.planning.robot import RobotModel
    from hrcc_server.sim.errors import ErrorModel
    from hrcc_server.sim.physics_cell import physics_site
    from hrcc_server.sim.site import make_site

    settled = translation_matrix([1.651, 1.2, 0.05]) @ rotation_matrix([0, 0, 1], 0.01)
    site = make_site("blocks", 1)  # the stud 102 mm toward the blocks: block-1 beside it
    site.restore({"placed": {"block-1": settled.tolist()}, "quantities": {"block": 3}})
    physics = physics_site(site, RobotModel.load(), ErrorModel.none().draw(0))
    assert len(physics.stack) == 4 and physics.placed == {3: "block-1"}
    assert physics.settle()  # it rests where it was: nothing overlaps, nothing falls
    np.testing.assert_allclose(physics.placed_poses()["block-1"], settled, atol=1e-4)
    stack = site.stacks["block"]
    np.testing.assert_allclose(physics.block_pose(2), stack.item_frame(2), atol=1e-4)


# -- the robot's links in the physics ---------------------------------------------------------

BENT = np.array([1.0, 0.0, -0.3, 0.7, 0.0, 2.1, 0.0])  # rail 1 m; the tool turned back over
# the forearm (A5 120 deg), so the wrist's housing (link_5) leads along the rail at 1 m height


def _robot_site(stud=None):
    from hrcc_server.planning.robot import RobotModel
    from hrcc_server.sim.arm_chain import arm_chain

    robot = RobotModel.load()
    wrist = robot.frame_pose(BENT, "link_5")[:3, 3]  # pinocchio's kinematics, not MuJoCo's
    # a stud 300 mm ahead of the wrist's axis: its face 281 mm, link_5's round (radius 130 mm
    # in the URDF) 151 mm away
    stud = stud or Box(translation_matrix([wrist[0] + 0.3, wrist[1], 0.6]), STUD.half)
    return robot, PhysicsSite(stud, _stack(), tcp=robot.fk,
                              arm=arm_chain(robot, lambda q: np.asarray(q, float)))


def _along_the_rail(metres, speed):
    steps = round(metres / speed / 0.004)
    return [BENT + [s, 0, 0, 0, 0, 0, 0] for s in np.linspace(0, metres, steps + 1)]


@pytest.mark.parametrize("speed", [0.1, 0.5])  # 0.4 and 2 mm per RSI cycle
def test_a_link_driven_into_the_stud_is_a_collision_naming_the_link(speed):
    """The rail carries the bent arm toward the stud with the gripper 300 mm from it: nothing
    but the link can touch, so a site without the links (or whose leaps pass them by) would
    let it run through. It stops where link_5's round meets the stud's face, at either speed
    (the fast one leaps shorter, never past a contact)."""
    _, site = _robot_site()
    line = _along_the_rail(0.2, speed)
    site.stand_at(line[0])
    stopped = site.follow(line)
    assert stopped is not None, "the link went through the stud"
    assert site.failure.cause == COLLIDE_STUD
    assert site.failure.detail == "link_5 touched the stud"
    travelled = line[stopped][0] - BENT[0]
    assert travelled == pytest.approx(0.151, abs=0.0005 + speed * 0.004)


def test_a_link_stop_is_the_same_every_run():
    stops = []
    for _ in range(2):
        _, site = _robot_site()
        line = _along_the_rail(0.2, 0.5)
        site.stand_at(line[0])
        stops.append((site.follow(line), site.failure.time_s,
                      site.data.qpos.copy().tobytes()))
    assert stops[0] == stops[1]


def test_the_links_stand_where_the_robot_models_kinematics_put_them_and_touch_nothing():
    """The served block site at the robot's home and at random joints within the limits: each
    link body at pinocchio's pose of its joint (the true joints: offsets drawn), and standing
    at home for a second, no link touches the ground, the rail or anything else."""
    import pinocchio as pin
    from hrcc_server.planning.robot import RobotModel
    from hrcc_server.robot_server import HOME_RAIL
    from hrcc_server.sim.errors import ErrorModel
    from hrcc_server.sim.physics_cell import physics_site
    from hrcc_server.sim.site import make_site

    robot = RobotModel.load()
    drawn = ErrorModel().draw(3)
    physics = physics_site(make_site("blocks", 1), robot, drawn)
    data = robot.model.createData()
    rng = np.random.default_rng(0)
    for q in rng.uniform(robot.limits.lower, robot.limits.upper, (5, robot.nq)):
        physics.stand_at(q)
        pin.forwardKinematics(robot.model, data, drawn.true_q(q))
        for joint in range(1, robot.model.njoints):
            body = physics.model.body(robot.model.names[joint]).id
            np.testing.assert_allclose(physics.data.xpos[body], data.oMi[joint].translation,
                                       atol=1e-6)
            np.testing.assert_allclose(physics.data.xmat[body].reshape(3, 3),
                                       data.oMi[joint].rotation, atol=1e-6)
    physics.stand_at(robot.home(HOME_RAIL))
    assert physics.settle(1.0) and physics.failure is None, physics.failure
