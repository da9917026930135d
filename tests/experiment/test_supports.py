"""A perceived stack or stud that stands on the floor rests on it in the twin (supports.py), and
the trial whose last block's lift the planner refused (its stack seen 3 mm low, the bottom
block in the floor) now places all four blocks."""

import math

import numpy as np
import pytest
from hrcc.examples import blocks_model
from hrcc.frames import rotation_matrix, translation_matrix
from hrcc.grip import pose_indicator
from hrcc_server.experiment.trials import TrialSettings, run_trial
from hrcc_server.planning.robot import RobotModel
from hrcc_server.twin import Twin

BLOCK = (0.2, 0.1, 0.1)


@pytest.fixture
def twin():
    twin = Twin()
    twin.load(blocks_model(gap=0.001))
    return twin


def _seen(pose: np.ndarray, tilt_deg: float, low: float) -> np.ndarray:
    """``pose`` seen ``low`` m too low and tilted ``tilt_deg`` about the world x axis through
    its origin."""
    tilted = pose.copy()
    tilted[:3, :3] = rotation_matrix((1.0, 0.0, 0.0), math.radians(tilt_deg))[:3, :3] @ pose[:3, :3]
    return translation_matrix((0.0, 0.0, -low)) @ tilted


def test_a_stack_seen_low_and_tilted_rests_on_the_floor(twin):
    yaw = rotation_matrix((0.0, 0.0, 1.0), 0.3)
    bottom = translation_matrix((1.0, -1.0, BLOCK[2] / 2)) @ yaw  # its centre, on the floor
    twin.stack_seen("block", _seen(bottom, 1.5, 0.003), 4, BLOCK[2])
    rested = twin.stacks["block"].world_T_bottom
    np.testing.assert_allclose(rested[:3, :3], yaw[:3, :3], atol=1e-9)  # level, yaw kept
    np.testing.assert_allclose(rested[:3, 3], bottom[:3, 3], atol=1e-6)
    lowest = twin.stacks["block"].mesh().vertices[:, 2].min()
    assert lowest == pytest.approx(0.0, abs=1e-9)


def test_a_stack_far_from_any_surface_stays_as_seen(twin):
    """On something the model lacks (a pallet): 50 mm above the floor is no perception error."""
    seen = translation_matrix((1.0, -1.0, BLOCK[2] / 2 + 0.05))
    twin.stack_seen("block", seen, 4, BLOCK[2])
    np.testing.assert_array_equal(twin.stacks["block"].world_T_bottom, seen)


def test_a_stud_seen_tilted_stands_upright_on_the_floor_where_it_was_seen(twin):
    design = pose_indicator(twin.component("stud"))
    centre = np.append(twin.component("stud").mesh.vertices.mean(axis=0), 1.0)
    seen = _seen(translation_matrix((0.004, -0.002, 0.0)) @ design, 1.4, 0.004)
    twin.detected("stud", seen)
    built = twin.world_mesh(twin.component("stud")).vertices
    assert built[:, 2].min() == pytest.approx(0.0, abs=1e-9)  # on the floor, upright
    np.testing.assert_allclose(built[:, 2].max(), 1.2, atol=1e-9)
    # x and y kept at its centre (where its tag is), where it was seen
    seen_centre = seen @ np.linalg.inv(design) @ centre
    np.testing.assert_allclose(built.mean(axis=0)[:2], seen_centre[:2], atol=1e-9)
    # tilted 5 degrees: really different, left as seen
    twin.detected("stud", _seen(design, 5.0, 0.0))
    assert twin.world_mesh(twin.component("stud")).vertices[:, 2].min() < -0.001


def test_the_last_block_is_lifted_off_a_stack_seen_low():
    """Seed 1, 10 mm, the stud in the way: its stack's tag is seen about 3 mm low; the lift of
    the bottom block failed the planner's final collision check at every gap."""
    result = run_trial(RobotModel.load(), TrialSettings(0.010, conflict=True, seed=1))
    assert result.success, result.detail
    assert result.placements == 4
