"""The drywall site's magnets with reach, and the guarded place in the physics: its F/T
sensor read from the <Rob> datagram, the negative controls stopping before any push."""

import mujoco
import numpy as np
import pytest
from hrcc.frames import translation_matrix
from hrcc_server.drivers.guarded import SENSOR_BIAS, SENSOR_DEAD, GuardedPlace, GuardLimits
from hrcc_server.planning.kinematics import InverseKinematics
from hrcc_server.planning.robot import RobotModel
from hrcc_server.sim.errors import ErrorModel
from hrcc_server.sim.physics_cell import PhysicsRobot
from hrcc_server.sim.physics_drywall import drywall_physics, magnet_pull
from hrcc_server.sim.physics_ft import SensorErrors
from hrcc_server.sim.site import make_site
from scipy.spatial.transform import Rotation

SEED, TOP = 2, 3  # the top panel of the large stack
FLIP = np.diag([1.0, -1.0, -1.0, 1.0])  # the TCP's axes on a panel's grip frame


@pytest.fixture(scope="module")
def robot():
    return RobotModel.load()


def _let_go(robot, off):
    """The top large panel let go ``off`` m in front of its place (panel-1) and left there."""
    site = make_site("drywall", SEED)
    physics = drywall_physics(site, robot, ErrorModel.none().draw(SEED))
    physics._put_block(TOP, site.truth_frame("panel-1") @ translation_matrix([0.0, 0.0, off]))
    physics.placed[TOP] = "panel-1"
    mujoco.mj_forward(physics.model, physics.data)
    return physics.hold_test()["panel-1"]


def test_the_magnets_draw_on_a_panel_a_fraction_of_a_millimetre_off_and_not_one_5_mm_off(robot):
    assert magnet_pull(np.array([0.0, 0.0005, 0.005]), 60.0).round(3).tolist() == \
        [60.0, 30.0, 0.059]  # halved every 0.5 mm (the cited curve)
    assert _let_go(robot, 0.0003) is None  # seated on every patch and still after 10 s
    assert "not seated" in _let_go(robot, 0.005)


@pytest.mark.parametrize("sensor, fault", [(SensorErrors(bias=(0, 0, 50, 0, 0, 0)), SENSOR_BIAS),
                                           (SensorErrors(zeroed=True), SENSOR_DEAD)])
def test_a_biased_or_zeroed_sensor_is_a_named_fault_and_presses_nothing(robot, sensor, fault):
    """The guard reads the F/T from the datagram PhysicsRobot builds from the physics'
    sensor; a +50 N bias or a dead channel stops it before the approach: the panel, 12 mm off
    the frame, is pressed by nothing."""
    site = make_site("drywall", SEED)
    drawn = ErrorModel.none().draw(SEED)
    physics = drywall_physics(site, robot, drawn)
    start = site.truth_frame("panel-1") @ translation_matrix([0.0, 0.0, 0.012])
    ik = InverseKinematics(robot).solve(start @ FLIP, robot.home(2.25))
    assert ik.ok
    driver = PhysicsRobot(ik.q, physics, drawn, sensor)
    physics._put_block(TOP, start)
    mujoco.mj_forward(physics.model, physics.data)
    assert physics.close(), physics.failure
    guard = GuardedPlace(robot, ik.q, -start[:3, 2], 0.012, GuardLimits())
    result = driver.guarded_place(guard, "approved")
    assert result.fault == fault, result
    assert result.travel_m == 0.0 and max(physics.peak_force.values(), default=0.0) < 160.0
    datagram = driver.datagram().decode()
    assert "<FT Fx=" in datagram  # what the guard read


def test_the_guard_seats_a_turned_panel_on_a_frame_5_mm_beyond_its_belief(robot):
    """The panel 12 mm before where the guard believes the face, the frame 5 mm further and
    the panel turned 3 mrad about its long in-plane axis: it pivots on an edge, turns flat
    and is seated at 30 N without being knocked on (the weld's push never passes 50 N), and
    its magnets hold it after 10 s."""
    site = make_site("drywall", SEED)
    drawn = ErrorModel.none().draw(SEED)
    physics = drywall_physics(site, robot, drawn)
    turn = np.eye(4)
    turn[:3, :3] = Rotation.from_rotvec([0.003, 0.0, 0.0]).as_matrix()
    start = site.truth_frame("panel-1") @ turn @ translation_matrix([0.0, 0.0, 0.017])
    ik = InverseKinematics(robot).solve(start @ FLIP, robot.home(2.25))
    assert ik.ok
    driver = PhysicsRobot(ik.q, physics, drawn)
    physics._put_block(TOP, start)
    mujoco.mj_forward(physics.model, physics.data)
    assert physics.close(), physics.failure
    guard = GuardedPlace(robot, ik.q, -start[:3, 2], 0.012, GuardLimits())
    result = driver.guarded_place(guard, "approved")
    assert result.seated, result
    assert abs(result.force_n - 30.0) <= 6.0 and result.rotation_rad >= 0.002, result
    assert physics.failure is None and max(physics.peak_force.values()) < 50.0
    physics.open("panel-1")
    assert physics.hold_test()["panel-1"] is None
