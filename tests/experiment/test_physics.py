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
