"""The KR 120 R2700-2 model: FK against poses computed by hand, limits, TCP, config errors."""

import math
import sys
import threading

import numpy as np
import pytest
from hrcc.errors import HrccError
from hrcc_server.planning.robot import DEFAULT_CONFIG, RobotConfigError, RobotModel

# Hand-computed from the KUKA data sheet dimensions (REFERENCE.md): the carriage puts ROBROOT
# 0.4 m above the floor; A2 sits 0.645 m above and 0.33 m in front of it; upper arm 1.15 m;
# A3 to the wrist centre 1.22 m with a 0.115 m offset; wrist centre to flange 0.215 m; the
# gripper's TCP 0.30 m beyond the flange.
SHOULDER_X, SHOULDER_Z = 0.33, 0.4 + 0.645
UPPER_ARM, FOREARM, OFFSET, WRIST, TOOL = 1.15, 1.22, 0.115, 0.215, 0.30


def test_home_pose_by_hand(robot):
    # Home: A2 -90 deg (upper arm straight up), A3 +90 deg (forearm forward, along +x).
    tcp = robot.fk(robot.home(0.0))
    expected = [SHOULDER_X + FOREARM + WRIST + TOOL, 0.0, SHOULDER_Z + UPPER_ARM + OFFSET]
    np.testing.assert_allclose(tcp[:3, 3], expected, atol=1e-6)
    np.testing.assert_allclose(tcp[:3, 2], [1, 0, 0], atol=1e-9)  # tool z along the forearm
    flange = robot.frame_pose(robot.home(0.0), "flange")
    np.testing.assert_allclose(flange[:3, 3], [expected[0] - TOOL, 0, expected[2]], atol=1e-6)
    np.testing.assert_allclose(flange[:3, 0], [1, 0, 0], atol=1e-9)  # KUKA flange: x out


def test_rail_and_a1_by_hand(robot):
    # E1 moves the whole arm along +x; A1 +90 deg turns it clockwise seen from above (KUKA).
    q = robot.home(1.0)
    q[1] = math.pi / 2
    reach = SHOULDER_X + FOREARM + WRIST + TOOL
    np.testing.assert_allclose(robot.fk(q)[:3, 3],
                               [1.0, -reach, SHOULDER_Z + UPPER_ARM + OFFSET], atol=1e-6)


def test_a5_points_the_tool_down(robot):
    q = robot.home(0.0)
    q[5] = math.pi / 2
    tcp = robot.fk(q)
    wrist_x = SHOULDER_X + FOREARM
    np.testing.assert_allclose(tcp[:3, 3],
                               [wrist_x, 0, SHOULDER_Z + UPPER_ARM + OFFSET - WRIST - TOOL],
                               atol=1e-6)
    np.testing.assert_allclose(tcp[:3, 2], [0, 0, -1], atol=1e-9)


def test_joint_names_limits_and_rail_travel(robot):
    assert robot.joint_names == ["joint_e1"] + [f"joint_a{k}" for k in range(1, 7)]
    assert robot.rsi_axis["joint_e1"] == "E1" and robot.rsi_axis["joint_a6"] == "A6"
    np.testing.assert_allclose(robot.limits.upper[0], 4.5)
    np.testing.assert_allclose(np.degrees(robot.limits.lower[3]), -120, atol=0.01)
    np.testing.assert_allclose(np.degrees(robot.limits.max_velocity[1]), 116.8, atol=0.1)
    short = RobotModel.load(rail_travel=2.0)
    assert short.rail_travel == 2.0 and robot.rail_travel == 4.5
    assert "joint_a2" in short.limit_violation(short.neutral() + np.eye(7)[2])


def test_set_tcp_moves_the_tcp_along_tool_z(robot):
    longer = RobotModel.load()
    tcp = np.eye(4)
    tcp[2, 3] = 0.40
    longer.set_tcp(tcp)
    q = robot.home(0.5)
    np.testing.assert_allclose(longer.fk(q)[:3, 3] - robot.fk(q)[:3, 3], [0.10, 0, 0],
                               atol=1e-9)
    with pytest.raises(HrccError, match="TCP"):
        longer.set_tcp(np.eye(3))


def test_jacobian_matches_finite_differences(robot):
    q = np.array([1.2, 0.3, -1.2, 1.4, 0.5, 0.7, -0.4])
    jac = robot.jacobian(q)
    eps = 1e-6
    for i in range(robot.nq):
        dq = np.zeros(robot.nq)
        dq[i] = eps
        dp = (robot.fk(q + dq)[:3, 3] - robot.fk(q - dq)[:3, 3]) / (2 * eps)
        np.testing.assert_allclose(jac[:3, i], dp, atol=1e-6)


def test_check_q_names_the_problem(robot):
    with pytest.raises(HrccError, match="expected 7 joint values"):
        robot.check_q([0.0] * 6)
    with pytest.raises(HrccError, match="non-finite"):
        robot.check_q([0.0] * 6 + [math.nan])


def test_config_errors_name_the_file_and_key(tmp_path):
    with pytest.raises(RobotConfigError, match="cannot read"):
        RobotModel.load(tmp_path / "missing.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("[robot\n")
    with pytest.raises(RobotConfigError, match="not valid TOML"):
        RobotModel.load(broken)
    text = DEFAULT_CONFIG.read_text().replace('tcp_frame = "tcp"', 'tcp_frame = "nope"')
    (tmp_path / "kr120_r2700_2_kl4000.urdf").write_text(
        DEFAULT_CONFIG.with_name("kr120_r2700_2_kl4000.urdf").read_text())
    bad_frame = tmp_path / "bad.toml"
    bad_frame.write_text(text)
    with pytest.raises(RobotConfigError, match="frame 'nope' is not in the URDF"):
        RobotModel.load(bad_frame)
    with pytest.raises(HrccError, match="rail travel"):
        RobotModel.load(rail_travel=-1.0)


def test_threads_sharing_a_robot_model_each_get_their_own_poses(robot):
    """The served cell asks one RobotModel for poses from several threads at once (the
    planner's, the physics feed's): each must get the pose of its own joints. Each thread's
    answers are compared with the same poses computed alone beforehand."""
    rng = np.random.default_rng(7)
    low, high = robot.limits.lower, robot.limits.upper
    configurations = [list(rng.uniform(low, high, (300, robot.nq))) for _ in range(4)]
    alone = [[robot.fk(q) for q in qs] for qs in configurations]
    wrong: list[int] = []

    def ask(index: int) -> None:
        for q, expected in zip(configurations[index], alone[index]):
            if not np.array_equal(robot.fk(q), expected):
                wrong.append(index)

    sys_interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # switch threads as often as the interpreter can
    try:
        threads = [threading.Thread(target=ask, args=(i,)) for i in range(4)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join()
    finally:
        sys.setswitchinterval(sys_interval)
    assert wrong == []
