"""Deviation adaptation: the parent-deviation formula and nearby-object offsets."""

import math

import numpy as np
import pytest
from hrcc.examples import blocks_model, drywall_model
from hrcc.frames import rotation_matrix, translation_matrix
from hrcc.grip import pose_indicator
from hrcc.meshes import box
from hrcc_server.adaptation import (
    Obstacle,
    adapt_to_parent,
    deviation_size,
    in_conflict,
    parent_deviation,
    suggest,
)
from hrcc_server.collision import mesh_distance


def test_parent_deviation_of_a_pure_translation_is_that_translation():
    designed = translation_matrix([1.0, 1.5, 0.5])
    built = translation_matrix([1.1, 1.45, 0.5])
    deviation = parent_deviation(designed, built)
    np.testing.assert_allclose(deviation, translation_matrix([0.1, -0.05, 0.0]), atol=1e-12)
    # A child 1 m to the right of the parent's origin moves by the same translation.
    child = translation_matrix([2.0, 1.5, 0.5])
    np.testing.assert_allclose(adapt_to_parent(child, designed, built)[:3, 3], [2.1, 1.45, 0.5])


def test_parent_deviation_with_yaw_swings_the_child_about_the_built_parent():
    # Parent designed at the origin, built turned 90 deg about z at (1, 0, 0): by hand, a
    # child designed at (2, 0, 0) ends up at (1, 2, 0), turned 90 deg as well.
    designed = np.eye(4)
    built = translation_matrix([1, 0, 0]) @ rotation_matrix([0, 0, 1], math.pi / 2)
    child = translation_matrix([2, 0, 0])
    target = adapt_to_parent(child, designed, built)
    np.testing.assert_allclose(target[:3, 3], [1.0, 2.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(target[:3, 0], [0.0, 1.0, 0.0], atol=1e-12)
    moved, turned = deviation_size(parent_deviation(designed, built))
    assert turned == pytest.approx(90.0)
    assert moved == pytest.approx(1.0)


def test_parent_deviation_keeps_the_child_fixed_relative_to_the_parent():
    rng = np.random.default_rng(3)
    for _ in range(20):
        designed = translation_matrix(rng.uniform(-2, 2, 3)) @ rotation_matrix(
            rng.normal(size=3), rng.uniform(0, math.pi))
        built = translation_matrix(rng.uniform(-0.2, 0.2, 3)) @ designed @ rotation_matrix(
            [0, 0, 1], rng.uniform(-0.3, 0.3))
        child = translation_matrix(rng.uniform(-2, 2, 3)) @ rotation_matrix(
            rng.normal(size=3), rng.uniform(0, math.pi))
        target = adapt_to_parent(child, designed, built)
        np.testing.assert_allclose(np.linalg.inv(built) @ target,
                                   np.linalg.inv(designed) @ child, atol=1e-9)


def test_drywall_panel_follows_its_deviated_frame():
    model = drywall_model()
    frame, panel = model.get("frame"), model.get("panel-1")
    t_d = pose_indicator(frame)
    deviation = translation_matrix([0.12, 0.05, 0]) @ rotation_matrix([0, 0, 1], math.radians(8))
    t_b = deviation @ t_d
    suggestion = suggest("panel-1", panel.grip_frame, panel.mesh, parent="frame",
                         parent_design=t_d, parent_as_built=t_b)
    np.testing.assert_allclose(suggestion.frame, deviation @ panel.grip_frame, atol=1e-12)
    assert "parent 'frame' deviates" in suggestion.reason
    msg = suggestion.to_msg()
    assert msg["parent_deviation"]["rotation_deg"] == pytest.approx(8.0)


def _stud_obstacle(offset: float) -> Obstacle:
    designed, built = blocks_model().get("stud"), blocks_model(stud_offset=offset).get("stud")
    deviation = pose_indicator(built)[:3, 3] - pose_indicator(designed)[:3, 3]
    return Obstacle("stud", built.mesh, designed.mesh, deviation)


@pytest.mark.parametrize("offset", [0.02, 0.1, 0.2])
def test_nearby_stud_pushes_the_block_by_the_smallest_offset_that_restores_the_gap(offset):
    block = blocks_model().get("block-1")
    stud = _stud_obstacle(offset)
    assert in_conflict(block.mesh, stud, wanted=0.010)
    suggestion = suggest("block-1", block.grip_frame, block.mesh, obstacles=[stud])
    assert suggestion.conflicts == ["stud"]
    # Along +x (the way the stud moved), by the stud's offset, to the designed 10 mm gap.
    np.testing.assert_allclose(suggestion.offset, [offset, 0, 0], atol=2e-4)
    placed = block.mesh.transformed(suggestion.frame @ np.linalg.inv(block.grip_frame))
    assert mesh_distance(placed, stud.mesh) >= 0.010 - 1e-9
    assert suggestion.clearance == pytest.approx(0.010, abs=2e-4)


def test_a_deviation_within_the_tolerance_or_far_away_needs_no_offset():
    model = blocks_model()
    stud = _stud_obstacle(0.005)  # 5 mm closer: the 10 mm gap shrinks to 5 mm, no collision
    for name in ("block-1", "block-2"):
        block = model.get(name)
        suggestion = suggest(name, block.grip_frame, block.mesh, obstacles=[stud])
        np.testing.assert_array_equal(suggestion.offset, np.zeros(3))
        assert suggestion.reason.startswith("as designed")


def test_a_designed_contact_is_no_conflict_but_a_penetration_is():
    a = box([0, 0, 0], [1, 1, 1])
    neighbour_design = box([1, 0, 0], [2, 1, 1])
    same = Obstacle("n", neighbour_design, neighbour_design, np.zeros(3))
    assert not in_conflict(a, same, wanted=0.0)
    into = Obstacle("n", box([0.99, 0, 0], [1.99, 1, 1]), neighbour_design,
                    np.array([-0.01, 0, 0]))
    assert in_conflict(a, into, wanted=0.0)
    suggestion = suggest("a", np.eye(4), a, obstacles=[into])
    assert suggestion.offset[0] == pytest.approx(-0.01, abs=2e-4)  # away, along its deviation


def test_a_neighbour_installed_a_little_off_along_a_shared_edge_is_no_conflict():
    # panel-1 went in 4 mm higher than designed (a human adjusted it): panel-2 beside it must
    # not be pushed anywhere; a 1.2 m "offset" here once sent panel-2 out of the wall.
    from hrcc.records import AsBuiltRecord
    from hrcc_server.twin import Twin

    model = drywall_model()
    twin = Twin()
    twin.load(model)
    deviation = translation_matrix([0.1, 0.05, 0])
    twin.detected("frame", deviation @ pose_indicator(model.get("frame")))
    panel_1, panel_2 = model.get("panel-1"), model.get("panel-2")
    twin.installed(AsBuiltRecord("panel-1", translation_matrix([0, 0, 0.004]) @ deviation @
                                 panel_1.grip_frame), None, "large")
    design, built = twin.parent_poses(panel_2)
    suggestion = suggest("panel-2", panel_2.grip_frame, panel_2.mesh, parent="frame",
                         parent_design=design, parent_as_built=built,
                         obstacles=twin.obstacles_for(panel_2))
    np.testing.assert_allclose(suggestion.frame, deviation @ panel_2.grip_frame, atol=1e-9)
    assert suggestion.conflicts == []


def test_blocks_without_gaps_follow_the_one_pushed_into_them():
    # The paper's simulation left no gaps between blocks.
    first = blocks_model(gap=0.0).get("block-1")
    second = blocks_model(gap=0.0).get("block-2")
    pushed = Obstacle("block-1", first.mesh.transformed(translation_matrix([0.05, 0, 0])),
                      first.mesh, np.array([0.05, 0, 0]))
    suggestion = suggest("block-2", second.grip_frame, second.mesh, obstacles=[pushed])
    np.testing.assert_allclose(suggestion.offset, [0.05, 0, 0], atol=2e-5)
    assert suggestion.clearance == pytest.approx(0.0, abs=2e-5)


def test_a_conflict_no_offset_can_clear_is_said_not_papered_over():
    target = box([0, 0, 0], [1, 1, 1])
    wall = Obstacle("wall", box([-5, -5, 0.5], [5, 5, 0.6]), box([-5, -5, 2.5], [5, 5, 2.6]),
                    np.array([0.0, 0.0, -2.0]))  # came down through the target's place
    suggestion = suggest("t", np.eye(4), target, obstacles=[wall])
    assert suggestion.unresolved == ["wall"]
    np.testing.assert_array_equal(suggestion.offset, np.zeros(3))
    assert "no offset up to 500 mm" in suggestion.reason


def test_the_gap_is_as_uncertain_as_the_obstacle_and_the_item_in_the_jaws_together():
    """The stud pushed the block to its designed 10 mm gap. Known to 2 mm (1 sigma) per axis,
    the stud alone leaves 3 sigma = 6 mm of the gap; a block whose stack was seen to 3 mm sits
    that uncertainly in the jaws, and the two together (10.8 mm) no longer fit the gap."""
    block = blocks_model().get("block-1")
    stud = _stud_obstacle(0.1)
    stud.position_covariance = np.eye(3) * 0.002**2
    alone = suggest("block-1", block.grip_frame, block.mesh, obstacles=[stud])
    assert alone.conflicts == ["stud"] and alone.uncertain == []
    held = np.eye(3) * 0.003**2
    both = suggest("block-1", block.grip_frame, block.mesh, obstacles=[stud],
                   held_covariance=held)
    np.testing.assert_allclose(both.offset, alone.offset)  # the pose is the same: a warning
    assert both.uncertain == ["stud"]
    assert "'stud' and the item in the jaws are known to 3σ = 10.8 mm along the gap" in \
        " ".join(both.reasons)
    fits = suggest("block-1", block.grip_frame, block.mesh, obstacles=[stud],
                   held_covariance=np.eye(3) * 0.001**2)  # together 2.2 mm: 6.7 mm fits
    assert fits.uncertain == []
