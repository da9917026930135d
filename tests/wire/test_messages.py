"""Every typed wire message: decode(encode(m)) == m, and the JSON that travelled before the
types existed (written out here by hand, as clients sent and read it) still decodes."""

import math

import numpy as np
import pytest
from hrcc import ros_messages, wire
from hrcc.errors import SchemaError
from hrcc.model import MeshData
from hrcc.wire import DecisionRefusal, DriverEvent, State, TokenPurpose
from hrcc.wire_messages import (
    ApprovalToken,
    Attached,
    MotionPiece,
    Prompt,
    Status,
    event_kind,
    event_msg,
    parse_decision,
)

# -- status ---------------------------------------------------------------------------------


@pytest.mark.parametrize("status", [
    Status(State.IDLE),
    Status(State.EXECUTING, "executing the approved plan", "block-1", 1, 4,
           "2026-12-25T06:00:00.000Z"),
    *(Status(State.ACCEPT_SUGGESTION, "adjustment refused: 40 mm", "block-2", 0, 4, "",
             code) for code in DecisionRefusal),
])
def test_status_round_trips(status):
    assert Status.from_msg(status.to_msg()) == status


def test_yesterdays_status_json_decodes_and_a_refusal_carries_its_code():
    old = {"state": "accept_suggestion", "message": "adjustment refused: 0.05 m > 0.02 m",
           "target": "block-1", "installed": 0, "total": 4, "stamp": "2026-12-24T10:00:00Z"}
    assert Status.from_msg(old).refusal is None  # no code: prose is no longer matched
    assert Status.from_msg({**old, "refusal": "adjustment_limits"}).refusal is \
        DecisionRefusal.ADJUSTMENT_LIMITS
    assert "refusal" not in Status(State.IDLE).to_msg()  # absent, as before, when none
    assert Status.from_msg({"state": "done", "future_field": 1}) == Status(State.DONE)


@pytest.mark.parametrize("msg, culprit", [
    ({"state": "dancing"}, "'state' 'dancing' is not one of"),
    ({"state": "idle", "refusal": "because"}, "'refusal' 'because'"),
    ({"state": "idle", "installed": -1}, "'installed' must be a whole number"),
    ({"state": "idle", "message": 3}, "'message' must be text"),
    ("idle", "expected an object"),
])
def test_a_bad_status_names_its_culprit(msg, culprit):
    with pytest.raises(SchemaError, match=culprit):
        Status.from_msg(msg)


# -- the preview's attached item ------------------------------------------------------------


def test_attached_round_trips_and_yesterdays_json_decodes():
    eye = tuple(tuple(1.0 if i == j else 0.0 for j in range(4)) for i in range(4))
    attached = Attached("block-1", True, eye)
    assert Attached.from_msg(attached.to_msg()) == attached
    old = {"target": "block-1", "held": False, "tcp_T_grip": [list(row) for row in eye]}
    assert Attached.from_msg(old) == Attached("block-1", False, eye)
    with pytest.raises(SchemaError, match="'tcp_T_grip' must be a 4x4"):
        Attached.from_msg({**old, "tcp_T_grip": [[1, 0], [0, 1]]})


# -- the approval token ---------------------------------------------------------------------

# The texts the workflow has sent the drivers, and what each means.
TODAY = {
    "4ae3ec36d983:lift+transfer@0.812+pre_place@4.316+place@4.980": ApprovalToken(
        "4ae3ec36d983", TokenPurpose.MOTION, (MotionPiece("lift", 0.0),
                                              MotionPiece("transfer", 0.812),
                                              MotionPiece("pre_place", 4.316),
                                              MotionPiece("place", 4.98))),
    "4ae3ec36d983:grasp": ApprovalToken("4ae3ec36d983", motion=(MotionPiece("grasp", 0.0),)),
    "9f00aa11bb22:scan3": ApprovalToken("9f00aa11bb22", TokenPurpose.SCAN, index=3),
    "more-views:scan1": ApprovalToken("more-views", TokenPurpose.SCAN, index=1),
    "4ae3ec36d983:guard": ApprovalToken("4ae3ec36d983", TokenPurpose.GUARD),
    "4ae3ec36d983:guard:retreat": ApprovalToken("4ae3ec36d983", TokenPurpose.RETREAT),
    "4ae3ec36d983": ApprovalToken("4ae3ec36d983"),  # a MoveIt motion: the approval alone
    "4ae3ec36d983:retreat:resume2:77aa": ApprovalToken(
        "77aa", TokenPurpose.RESUME, index=2,
        held=ApprovalToken("4ae3ec36d983", motion=(MotionPiece("retreat", 0.0),))),
}


@pytest.mark.parametrize("text", sorted(TODAY))
def test_todays_tokens_decode_to_what_they_mean_and_encode_back(text):
    token = ApprovalToken.decode(text)
    assert token == TODAY[text]
    assert token.encode() == text
    assert ApprovalToken.decode(token.encode()) == token


def test_a_motion_token_carries_starts_to_the_millisecond_and_says_the_phase():
    token = ApprovalToken.for_motion("p1", [("lift", 0.0), ("transfer", 0.81249)])
    assert token.encode() == "p1:lift+transfer@0.812"
    assert ApprovalToken.decode(token.encode()) == token
    assert [p.segment for p in ApprovalToken.decode("p1:scan4").pieces] == ["scan4"]
    resumed = token.resumed(1, "p9")
    assert resumed.encode() == "p1:lift+transfer@0.812:resume1:p9"
    assert resumed.pieces == token.pieces  # a resume goes on in the held motion's phase


def test_a_label_that_is_no_motion_is_one_piece_as_it_always_was():
    assert ApprovalToken.decode("p:a+b@later").pieces == (MotionPiece("a_b_later", 0.0),)


@pytest.mark.parametrize("text", ["", ":scan1", None, 42])
def test_text_that_is_no_token_is_refused_with_its_name(text):
    with pytest.raises(SchemaError, match="approval token"):
        ApprovalToken.decode(text)


@pytest.mark.parametrize("build", [
    lambda: ApprovalToken("a:b"),
    lambda: ApprovalToken.for_motion("p", [("lift", -1.0)]),
    lambda: ApprovalToken.for_motion("p", [("li+ft", 0.0)]),
    lambda: ApprovalToken("p", TokenPurpose.RESUME),
])
def test_a_token_that_could_not_travel_is_never_built(build):
    with pytest.raises(SchemaError):
        build()


# -- driver events --------------------------------------------------------------------------


@pytest.mark.parametrize("kind", list(DriverEvent))
def test_driver_events_round_trip_as_plain_text(kind):
    msg = event_msg(kind, reason="why", kind="collide_stud")  # an abort says its kind
    assert type(msg["event"]) is str and msg == {"event": kind.value, "reason": "why",
                                                 "kind": "collide_stud"}
    assert event_kind(msg) is kind
    assert event_kind({"event": kind.value}) is kind  # as the drivers sent it before


def test_an_unknown_driver_event_is_named():
    with pytest.raises(SchemaError, match="'event' 'explode'"):
        event_kind({"event": "explode"})


# -- prompts and decisions ---------------------------------------------------------------


@pytest.mark.parametrize("kind", list(wire.PromptKind))
def test_prompts_round_trip(kind):
    prompt = Prompt(kind, "block-1", "well?", {"frame": [1.0, 0.0]}, {"views": 3})
    msg = prompt.to_msg()
    assert msg["choices"] == [str(c) for c in wire.CHOICES[kind]] and msg["open"] is True
    assert Prompt.from_msg(msg) == prompt


def test_yesterdays_prompt_json_decodes_and_a_bad_one_is_named():
    old = {"prompt_id": "3f2a9c1b7e40", "kind": "approve_plan", "target": "block-1",
           "message": "plan ready", "choices": ["approve", "replan", "preview"],
           "suggestion": None, "data": {"plan_id": "p1"}, "open": False,
           "stamp": "2026-12-24T10:00:00.000Z"}
    prompt = Prompt.from_msg(old)
    assert (prompt.kind, prompt.prompt_id, prompt.data) == ("approve_plan", "3f2a9c1b7e40",
                                                            {"plan_id": "p1"})
    with pytest.raises(SchemaError, match="'kind' 'dance'"):
        Prompt.from_msg({**old, "kind": "dance"})
    with pytest.raises(SchemaError, match="'prompt_id' is missing"):
        Prompt.from_msg({**old, "prompt_id": ""})


def test_a_decision_round_trips_through_the_servers_reader():
    prompt = Prompt(wire.PromptKind.ACCEPT_SUGGESTION, "block-1", "accept?")
    msg = wire.decision_msg(prompt.prompt_id, wire.Choice.ADJUST, "rhino", "",
                            (0.01, 0.0, -0.002), (0.0, 0.0, 1.5))
    decision = parse_decision(msg, prompt)
    again = decision.to_msg()
    assert {k: again[k] for k in msg} == msg
    # what a roslibjs page wrote by hand before the helpers: plain JSON, no vectors
    plain = parse_decision({"prompt_id": prompt.prompt_id, "choice": "yes", "client": "web"},
                           prompt)
    assert plain.choice is wire.Choice.YES and plain.translation.tolist() == [0.0, 0.0, 0.0]


# -- standard ROS messages ------------------------------------------------------------------


@pytest.mark.parametrize("seconds, expected", [
    (0.0, (0, 0)),
    (1.5, (1, 500_000_000)),
    (1.9999999999, (2, 0)),  # rounds up into the next second, never nanosec == 1e9
    (1_766_640_000.25, (1_766_640_000, 250_000_000)),
    (0.004, (0, 4_000_000)),  # one 4 ms cycle, exactly
])
def test_one_time_rounding(seconds, expected):
    stamp = ros_messages.ros_time(seconds)
    assert (stamp["sec"], stamp["nanosec"]) == expected
    assert ros_messages.ros_duration(seconds) == stamp
    assert math.isclose(ros_messages.seconds_of(stamp), seconds, abs_tol=1e-9)


def test_times_read_in_both_spellings():
    assert ros_messages.seconds_of({"secs": 2, "nsecs": 250_000_000}) == 2.25
    assert ros_messages.seconds_of({"sec": 0, "nanosec": 4_000_000}) == 0.004
    with pytest.raises((TypeError, ValueError)):
        ros_messages.seconds_of({"sec": "soon"})


def test_joint_state_header_and_marker_have_the_standard_fields():
    state = ros_messages.joint_state(["a1", "a2"], np.array([0.1, -0.2]), (1.0, 2.0), 3.5,
                                     "world")
    assert state == {"header": {"stamp": {"sec": 3, "nanosec": 500_000_000},
                                "frame_id": "world"},
                     "name": ["a1", "a2"], "position": [0.1, -0.2], "velocity": [1.0, 2.0],
                     "effort": []}
    assert all(type(v) is float for v in state["position"])  # JSON, not numpy
    clear = ros_messages.marker("", 0, ros_messages.DELETEALL, stamp=1.0)
    assert clear == {"header": {"stamp": {"sec": 1, "nanosec": 0}, "frame_id": "world"},
                     "ns": "", "id": 0, "type": 11, "action": 3}
    added = ros_messages.marker("as-built/b1", 2, stamp=1.0, points=[])
    assert added["action"] == 0 and added["scale"] == {"x": 1.0, "y": 1.0, "z": 1.0}
    assert added["lifetime"] == {"sec": 0, "nanosec": 0} and added["points"] == []


def test_a_mesh_round_trips_and_yesterdays_mesh_json_decodes():
    box = MeshData(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]))
    msg = wire.mesh_to_msg(box)
    assert msg == {"vertices": [{"x": 0.0, "y": 0.0, "z": 0.0}, {"x": 1.0, "y": 0.0, "z": 0.0},
                                {"x": 0.0, "y": 1.0, "z": 0.0}],
                   "triangles": [{"vertex_indices": [0, 1, 2]}]}
    back = wire.mesh_from_msg(msg, "test")
    np.testing.assert_array_equal(back.vertices, box.vertices)
    np.testing.assert_array_equal(back.faces, box.faces)
    with pytest.raises(SchemaError, match="component b1: malformed shape_msgs/Mesh"):
        wire.mesh_from_msg({"vertices": [{"x": 0}], "triangles": []}, "component b1")


def test_a_trajectory_point_carries_its_time_as_a_duration():
    point = ros_messages.trajectory_point(np.array([0.1, 0.2]), 0.004, [1.0, 2.0])
    assert point == {"positions": [0.1, 0.2], "velocities": [1.0, 2.0], "accelerations": [],
                     "effort": [], "time_from_start": {"sec": 0, "nanosec": 4_000_000}}


def test_a_wrench_is_stamped_with_the_same_rounding():
    msg = ros_messages.wrench_stamped([1, 2, 3, 0.1, 0.2, 0.3], 10.0000000004, "tcp")
    assert msg["header"] == {"stamp": {"sec": 10, "nanosec": 0}, "frame_id": "tcp"}
    assert msg["wrench"]["force"] == {"x": 1.0, "y": 2.0, "z": 3.0}
