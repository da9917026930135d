"""Bad input, oversize frames, vanished and slow clients: each is reported and contained."""

from __future__ import annotations

import json
import logging
import time

import pytest
from hrcc_server.bridge import BridgeConfig
from websockets.exceptions import ConnectionClosed

from .helpers import masked_text_frame, raw_tcp_client, wait_until

KIB = 1024


@pytest.fixture
def bridge_config() -> BridgeConfig:
    return BridgeConfig(port=0, service_timeout=5.0, max_message_bytes=256 * KIB,
                        ping_interval=0.3, ping_timeout=0.3, close_timeout=0.3)


BAD_INPUTS = [
    ("not json {", "invalid JSON"),
    ('{"op": "publish", "topic": "/a" "msg": {}}', "invalid JSON"),
    ("[1, 2, 3]", "must be a JSON object, got a list"),
    ('"just a string"', "must be a JSON object, got a string"),
    ('{"topic": "/chatter"}', "message has no 'op' field"),
    ('{"op": 7}', "field 'op' must be a string, got an integer"),
    ('{"op": "fly"}', "unknown op 'fly'"),
    ('{"op": "subscribe", "topic": 5}',
     "subscribe: field 'topic' must be a string, got an integer"),
    ('{"op": "subscribe", "topic": "/a", "throttle_rate": "fast"}',
     "field 'throttle_rate' must be an integer or a number, got a string"),
    ('{"op": "subscribe", "topic": "/a", "queue_length": -1}', "must be at least 0"),
    ('{"op": "subscribe", "topic": "/a", "compression": "zip"}', "unknown compression 'zip'"),
    ('{"op": "subscribe", "topic": "/a", "compression": "cbor-raw"}', "needs ROS serialization"),
    ('{"op": "send_action_goal", "action": "/a", "compression": "zip"}',
     "send_action_goal: unknown compression 'zip'"),
    ('{"op": "call_service", "service": "/a", "fragment_size": 0}',
     "call_service: field 'fragment_size' must be at least 1, got 0"),
    ('{"op": "advertise", "topic": "/a"}', "advertise: missing field 'type'"),
    ('{"op": "advertise", "topic": "/a", "type": "std_msgs/String", "latch": "yes"}',
     "field 'latch' must be true or false, got a string"),
    ('{"op": "publish", "topic": "/nobody", "msg": {}}', "cannot infer the type of /nobody"),
    ('{"op": "publish", "topic": "/a", "msg": "text"}', "field 'msg' must be an object"),
    ('{"op": "unadvertise", "topic": "/never"}', "does not advertise /never"),
    ('{"op": "unadvertise_service", "service": "/never"}', "does not offer /never"),
    ('{"op": "service_response", "id": "nope", "values": {}}', "no call with id nope"),
    ('{"op": "set_level", "level": "loud"}', "level must be one of"),
    ('{"op": "fragment", "id": "f", "data": "x", "num": 3, "total": 2}', "num 3 is not below"),
    ('{"op": "png", "data": "@@@"}', "png data is not base64"),
    ('{"op": "cancel_action_goal", "id": "g9", "action": "/a"}', "no goal with id g9"),
    ('{"op": "action_result", "id": "g9", "action": "/a", "values": {}}', "no goal with id g9"),
    (b"\xff\xfe\x00garbage\x9f", "binary frame of 11 bytes is neither CBOR nor UTF-8 JSON"),
]


@pytest.mark.parametrize(("frame", "complaint"), BAD_INPUTS,
                         ids=[str(i) for i in range(len(BAD_INPUTS))])
def test_bad_input_is_named_to_a_client_that_asked_and_the_connection_stays_usable(
    raw, frame, complaint, caplog
):
    client = raw()
    client.send({"op": "set_level", "level": "error"})
    client.send(frame)
    status = client.expect(op="status")
    assert status["level"] == "error"
    assert complaint in status["msg"]
    assert any(complaint in r.getMessage() and "client" in r.getMessage() for r in caplog.records)
    assert client.call("/rosapi/get_ros_version")["values"] == {"version": 2, "distro": "jazzy"}


def test_status_goes_only_to_clients_that_opted_in(raw):
    quiet, loud = raw(), raw()
    loud.send({"op": "set_level", "level": "warning"})
    for client in (quiet, loud):
        client.send("{broken")
    assert "invalid JSON" in loud.expect(op="status")["msg"]
    assert quiet.call("/rosapi/get_time")["op"] == "service_response"
    assert quiet.backlog == []  # nothing but the reply arrived
    loud.send({"op": "set_level", "level": "none"})
    loud.send("{broken")
    assert loud.call("/rosapi/get_time")["result"] is True
    assert loud.backlog == []


def test_a_malformed_call_with_an_id_gets_a_failed_service_response(raw):
    client = raw()
    client.send({"op": "call_service", "id": "c7", "service": 42})
    reply = client.expect(op="service_response", id="c7")
    assert reply["result"] is False
    assert "field 'service' must be a string" in reply["values"]
    client.send({"op": "call_service", "id": "c8", "service": "/rosapi/get_time", "args": "x"})
    assert "'args' must be an object or a list" in client.expect(id="c8")["values"]


def test_a_malformed_goal_with_an_id_gets_a_failed_action_result(raw):
    client = raw()
    client.send({"op": "send_action_goal", "id": "g1", "action": "/fib", "args": [1]})
    reply = client.expect(op="action_result", id="g1")
    assert reply["result"] is False and reply["status"] == 6
    assert "field 'args' must be an object" in reply["values"]


def test_several_objects_in_one_frame_and_one_object_split_across_frames(raw):
    client = raw()
    calls = [{"op": "call_service", "service": "/rosapi/get_ros_version", "id": f"m{i}"}
             for i in range(3)]
    client.send("".join(json.dumps(c) for c in calls[:2]))
    text = json.dumps(calls[2])
    client.send(text[:17])
    client.send(text[17:])
    replies = [client.expect(op="service_response", id=f"m{i}") for i in range(3)]
    assert all(r["result"] for r in replies)


def test_list_args_follow_the_request_fields_of_the_service(raw):
    client = raw()
    client.send({"op": "call_service", "service": "/rosapi/set_param", "id": "s",
                 "args": ["/speed", "0.07"]})
    assert client.expect(id="s")["result"] is True
    assert client.call("/rosapi/get_param", ["/speed"])["values"] == {"value": "0.07"}


def test_an_oversized_frame_closes_only_that_client(raw, server, caplog):
    big, bystander = raw(), raw()
    big.send("x" * (300 * KIB))
    with pytest.raises(ConnectionClosed) as closed:
        big.recv(3)
    assert closed.value.rcvd.code == 1009
    assert wait_until(lambda: any(
        "larger than the 262144 byte limit" in r.getMessage() for r in caplog.records))
    assert bystander.call("/rosapi/get_time")["result"] is True
    assert raw().call("/rosapi/get_time")["result"] is True


def test_a_client_that_vanishes_is_dropped_and_its_service_fails_waiting_callers(
    raw, server, caplog
):
    peer = raw_tcp_client(server.app.port)  # never reads, never answers pings
    peer.sendall(masked_text_frame(json.dumps(
        {"op": "advertise_service", "service": "/ghost", "type": "std_srvs/Trigger"})))
    assert wait_until(lambda: server.call(lambda: "/ghost" in server.app.bus.services))
    caller = raw()
    caller.send({"op": "call_service", "service": "/ghost", "id": "g"})
    reply = caller.expect(op="service_response", id="g", timeout=4)
    assert reply["result"] is False
    assert "disconnected" in reply["values"]
    assert server.call(lambda: "/ghost" not in server.app.bus.services)
    assert any(r.levelname == "WARNING" and "stopped answering pings" in r.getMessage()
               and r.getMessage().startswith("client ") for r in caplog.records)
    peer.close()


def test_a_close_without_a_status_code_is_a_normal_close_not_a_warning(server, caplog):
    """roslibpy closes with a close frame that has no status (code 1005): no news."""
    caplog.set_level(logging.INFO, logger="hrcc.bridge")
    before = server.call(lambda: len(server.app.bridge.sessions))
    peer = raw_tcp_client(server.app.port)
    assert wait_until(lambda: server.call(lambda: len(server.app.bridge.sessions)) > before)
    peer.sendall(bytes([0x88, 0x80]) + b"\0\0\0\0")  # FIN + close, masked, empty payload
    assert wait_until(lambda: server.call(lambda: len(server.app.bridge.sessions)) == before)
    ended = [r for r in caplog.records if "disconnected" in r.getMessage()]
    assert ended and all(r.levelname == "INFO" for r in ended), [r.getMessage() for r in ended]
    peer.close()


def test_a_client_that_drops_its_socket_leaves_nothing_behind(raw, server):
    client = raw()
    client.send({"op": "advertise", "topic": "/left", "type": "std_msgs/String", "latch": True})
    client.send({"op": "subscribe", "topic": "/other", "type": "std_msgs/String"})
    client.send({"op": "publish", "topic": "/left", "msg": {"data": "bye"}})
    assert client.call("/rosapi/topics")["values"]["topics"] == ["/left", "/other", "/rosout"]
    client.ws.socket.close()  # no close frame
    assert wait_until(lambda: server.call(lambda: list(server.app.bus.topics) == ["/rosout"]))
    assert server.call(lambda: len(server.app.bridge.sessions)) == 0


def test_a_call_no_one_answers_times_out_with_result_false(raw):
    provider, caller = raw(), raw()
    provider.send({"op": "advertise_service", "service": "/silent", "type": "std_srvs/Trigger"})
    provider.call("/rosapi/get_time")  # the advertise has been handled
    started = time.monotonic()
    reply = caller.call("/silent", {}, "t1", timeout=0.5)
    assert time.monotonic() - started < 3
    assert reply["result"] is False
    assert reply["values"] == "Service /silent did not answer within 0.5 s"
    request = provider.expect(op="call_service", service="/silent")
    provider.send({"op": "service_response", "id": request["id"], "values": {}, "result": True})
    assert caller.silent(0.3)  # a late answer goes nowhere
