"""``hrcc serve --sim blocks --physics``: a real server process, its RSI driver streaming to the
simulated controller, the MuJoCo site following the controller's cycles; tasks driven over
rosbridge with the Rhino client.

* With the scan, two blocks are placed; where the physics let them settle (the site's state in
  the server's journal) is within a few millimetres of the robot's own as-built record, 2 mm
  lower (the release height): the kinematic site would keep it at the release pose, the
  physics drops it onto the floor.
* A co-worker who adjusts block-1's suggestion into the stud (the adaptation overridden by
  hand) makes the held block touch the stud during the place: the physics stops the robot,
  the execution ends aborted and the fault prompt names the collision with the stud.
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from hrcc import wire
from hrcc.examples import blocks_model
from hrcc.frames import translation_matrix
from hrcc.model import BimModel
from hrcc.schema import Key
from hrcc_rhino.client import HrccClient
from hrcc_server.journal import Journal
from hrcc_server.workflow.engine import SITE_SNAPSHOT

from ..conftest import ROOT, run_hrcc
from ..processes import stop_process

RELEASE_HEIGHT = 0.002  # m: the Targets are drawn above the floor (section 5.1)
PLACED = ("block-1", "block-2")  # a short task: the other two blocks are out of its scope
SEED = 1  # the stud built 102 mm toward the blocks: into block-1's place


def served_model() -> BimModel:
    """The block case as a user draws it for the physics: Targets 2 mm above the floor (on
    it, the held block would touch the floor before its release), two of them in scope."""
    model = blocks_model()
    lift = translation_matrix([0.0, 0.0, RELEASE_HEIGHT])
    for target in model.targets_in_order():
        target.mesh = target.mesh.transformed(lift)
        target.grip_frame = lift @ target.grip_frame
        if target.id not in PLACED:
            target.attributes[Key.RELATED] = "false"
    return model


def serve(log: Path, *args: str) -> tuple[subprocess.Popen, str]:
    with log.open("w") as stderr:  # a file: a pipe nobody reads would block the server's log
        process = subprocess.Popen(
            [sys.executable, "-m", "hrcc_rhino.cli", "serve", "--port", "0", "--no-mesh-server",
             "--sim", "blocks", "--physics", "--seed", str(SEED), "--tcp-speed", "2.0", *args],
            stdout=subprocess.PIPE, stderr=stderr, text=True, cwd=ROOT)
    line = process.stdout.readline()
    match = re.fullmatch(r"listening on (ws://127\.0\.0\.1:\d+)\n", line)
    if not match:
        stop_process(process)
        pytest.fail(f"unexpected first line {line!r}: {log.read_text()[-3000:]}")
    return process, match.group(1)


def wait_for_end(client: HrccClient, timeout: float = 240) -> dict:
    deadline = time.monotonic() + timeout
    while (client.latest(wire.STATUS_TOPIC) or {}).get("state") not in wire.FINAL_STATES:
        assert time.monotonic() < deadline, client.latest(wire.STATUS_TOPIC)
        time.sleep(0.2)
    return client.latest(wire.STATUS_TOPIC)


def health(client: HrccClient) -> dict:
    return client.call_service(wire.HEALTH_SERVICE, wire.HEALTH_TYPE, {})["parts"]["physics"]


def test_a_served_task_places_blocks_where_the_physics_lets_them_settle(tmp_path):
    process, url = serve(tmp_path / "serve.log", "--approve", "auto",
                         "--journal", str(tmp_path / "journal"))
    began = time.monotonic()
    try:
        with HrccClient(url, client_name="physics-test") as client:
            faults: list[dict] = []
            client.on_prompt(lambda m: faults.append(m) if m.get("open") and
                             m.get("kind") == "fault" else None)
            client.on_status()
            client.push(served_model())
            assert client.call_service(wire.START_TASK_SERVICE, wire.START_TASK_TYPE,
                                       {"scan": True})["success"]
            status = wait_for_end(client)
            took = time.monotonic() - began
            physics = health(client)
            records = {r.design_id: r.frame for r in client.as_built().records}
    finally:
        stop_process(process)
    stderr = (tmp_path / "serve.log").read_text()
    assert status["state"] == "done", (status, faults, stderr[-3000:])
    assert not faults
    assert physics["alive"] and physics["cycles"] > 1000, physics
    assert physics["missed_cycles"] == 0 and not physics["failures"], physics
    print(f"served task {took:.0f} s; physics: {physics['detail']}")

    settled = Journal(tmp_path / "journal").snapshot(SITE_SNAPSHOT)
    assert set(settled["placed"]) == set(PLACED)
    assert settled["quantities"] == {"block": 2}
    for design_id in PLACED:
        pose = np.asarray(settled["placed"][design_id])
        dropped = pose[:3, 3] - records[design_id][:3, 3]
        # released 2 mm above the floor, it lands on it: down by the release height
        assert dropped[2] == pytest.approx(-RELEASE_HEIGHT, abs=0.0005), dropped
        assert np.linalg.norm(dropped[:2]) < 0.002, dropped
        assert np.degrees(np.arccos(np.clip(pose[2, 2], -1, 1))) < 0.5  # flat on the floor
        # its centre 50 mm above the floor: where the kinematic site would keep it, at the
        # release pose (52 mm), is not where it is
        assert abs(pose[2, 3] - 0.05) < 0.0005, pose


def test_a_block_pushed_into_the_stud_stops_the_robot_with_a_collision_fault(tmp_path):
    """The co-worker overrides the adaptation: block-1 adjusted 1.5 mm past its clearance,
    into the stud (within the planner's 2 mm contact tolerance at the place, so it plans)."""
    process, url = serve(tmp_path / "serve.log", "--approve", "remote")
    try:
        with HrccClient(url, client_name="physics-test") as client:
            client.on_status()
            client.push(served_model())
            assert client.call_service(wire.START_TASK_SERVICE, wire.START_TASK_TYPE,
                                       {"scan": True})["success"]
            prompt, adjusted = None, False
            while True:
                prompt = client.wait_for_prompt(timeout=120, after=prompt and prompt["prompt_id"])
                if prompt["kind"] == "fault":
                    break
                if prompt["kind"] == "accept_suggestion" and not adjusted:
                    into = prompt["suggestion"]["clearance_m"] + 0.0015
                    client.decide(prompt, "adjust", translation=[-into, 0.0, 0.0])
                    adjusted = True
                else:
                    client.decide(prompt, prompt["choices"][0])
            physics = health(client)
            client.decide(prompt, "abort")
            status = wait_for_end(client)
    finally:
        stop_process(process)
    assert prompt["target"] == "block-1", prompt
    assert "collision detected: the held block touched the stud" in prompt["message"], prompt
    assert prompt["data"] == {"status": "aborted", "kind": "collide_stud"}
    assert status["state"] == "stopped"
    first = physics["failures"][0]
    assert (first["cause"], first["phase"]) == ("collide_stud", "place"), physics


@pytest.mark.parametrize("args, culprit", [
    (["--sim", "none", "--physics"], "--physics needs --sim blocks or --sim drywall, not "
     "--sim none"),
    (["--sim", "blocks", "--errors", "default"], "--errors default draws the physics site's "
     "errors: it needs --physics"),
    (["--sim", "blocks", "--physics", "--errors", "nowhere.toml"], "nowhere.toml: no such"),
])
def test_physics_options_that_cannot_serve_are_named_with_exit_2(args, culprit):
    result = run_hrcc("serve", "--port", "0", "--no-mesh-server", *args, timeout=60)
    assert result.returncode == 2, result.stderr
    assert culprit in result.stderr and "Traceback" not in result.stderr
    assert "listening" not in result.stdout
