"""The browser twin's speed, each figure beside a baseline measured in the same run.

    .venv/bin/python benchmarks/gui.py [--seconds 10] [--components 1000] [--cpu-seconds 20]

1. Latency: ``/joint_states`` published at 62.5 Hz on a real rosbridge server (the robot
   description latched beside it) until the GUI's scene update for it goes out (the robot's
   joint frames handed to viser), p50/p99; baseline: the same messages until a bare roslibpy
   subscriber's callback — the transport's own share. Aim: p99 <= 20 ms.
2. A model of N components (boxes on every role) pushed with the Rhino client until it is
   fully drawn in headless Chromium (every scene message applied, then two animation frames);
   baseline: the same meshes added to a bare viser server directly. Aim: <= 3 s for 1,000.
3. CPU of ``hrcc gui`` (its own process, a Chromium page watching) while ``hrcc serve`` (its
   own process) runs a drywall task with the auto policy and streams ``/joint_states``:
   percent of one core. Aim: <= 10 %.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "gui"))
sys.path.insert(0, str(ROOT / "tests"))
from helpers import CHROMIUM, CHROMIUM_ARGS, VIEWPORT  # noqa: E402
from processes import stop_process  # noqa: E402

PERIOD_S = 1 / 62.5


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q)) if values else float("nan")


# -- 1. latency ---------------------------------------------------------------------------------

def latency(seconds: float) -> dict[str, list[float]]:
    from hrcc import wire
    from hrcc_rhino.client import HrccClient
    from hrcc_server.app import BackgroundServer, ServerApp
    from hrcc_server.bridge import BridgeConfig
    from hrcc_server.description import robot_description
    from hrcc_server.gui.app import GuiApp
    from hrcc_server.gui.options import GuiSettings

    app = ServerApp(BridgeConfig(port=0))
    background = BackgroundServer(app)
    background.start()
    bus = app.bus
    bus.advertise(wire.JOINT_STATES_TOPIC, wire.JOINT_STATE_TYPE)
    bus.advertise(wire.ROBOT_DESCRIPTION_TOPIC, wire.STRING_TYPE, latch=True)
    bus.publish(wire.ROBOT_DESCRIPTION_TOPIC, {"data": robot_description()})
    sent: dict[int, float] = {}
    bare: list[float] = []
    gui_out: list[float] = []
    observer = HrccClient(app.url, client_name="bench")
    observer.subscribe(wire.JOINT_STATES_TOPIC, wire.JOINT_STATE_TYPE,
                       lambda msg: bare.append(time.perf_counter() - sent[msg["seq"]]))
    gui = GuiApp(GuiSettings(url=app.url, port=0))
    receive, latest = gui.feed._on_joints, {}

    def received(msg: dict) -> None:  # which message the GUI holds now
        latest["seq"] = msg.get("seq")
        receive(msg)

    gui.feed._on_joints = received  # before start: the feed subscribes it when it connects
    gui.start()
    wait(lambda: gui.renderer.robot is not None, 30, "the robot description in the GUI")
    move = gui.renderer.move_robot

    def timed_move(joints: dict[str, float]) -> None:  # the GUI's worker draws the latest
        move(joints)
        if latest.get("seq") in sent:
            gui_out.append(time.perf_counter() - sent[latest.pop("seq")])

    gui.renderer.move_robot = timed_move
    names = ["joint_e1", *(f"joint_a{i}" for i in range(1, 7))]
    count = int(seconds / PERIOD_S)
    start = time.perf_counter()
    for seq in range(count):
        q = [1.0 + 0.5 * np.sin(seq / 50)] + [0.3 * np.sin(seq / 40 + i) for i in range(6)]
        sent[seq] = time.perf_counter()
        bus.publish(wire.JOINT_STATES_TOPIC, {"seq": seq, "name": names, "position": q})
        time.sleep(max(0.0, start + (seq + 1) * PERIOD_S - time.perf_counter()))
    time.sleep(0.5)
    gui.stop()
    observer.close()
    background.stop()
    return {"bare roslibpy subscriber": bare, "GUI scene update out": gui_out}


# -- 2. a big model drawn ---------------------------------------------------------------------

def big_model(n: int):
    from hrcc.examples import drywall_model
    from hrcc.meshes import box
    from hrcc.model import BimModel, Component

    roles = ("Target", "As-Built", "As-Designed", "Virtual Collision")
    base = list(drywall_model())
    components = [c for c in base if c.role != "Target"][: max(0, n - 4)]
    components += [c for c in base if c.role == "Target"]
    for i in range(n - len(components)):
        x, y = 0.2 * (i % 40), 0.2 * (i // 40) - 2.0
        role = roles[i % 4] if i % 4 else "As-Built"
        components.append(Component(
            name=f"bench-{i}", layer=role, mesh=box((x, y, 2.0), (x + 0.1, y + 0.1, 2.1)),
            attributes={"Id": f"bench-{i}"}, object_id=f"00000000-0000-4000-8000-{i:012d}",
            role=role))
    return BimModel(components, layers=list(roles) + ["Materials"], units="Meters",
                    source="bench.3dm")


def drawn_in_browser(page, marker: str, timeout: float = 120) -> None:
    page.get_by_text(marker).wait_for(timeout=timeout * 1000)
    page.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")


def model_drawn(n: int) -> dict[str, float]:
    import viser
    from hrcc_rhino.client import HrccClient
    from hrcc_server.app import BackgroundServer
    from hrcc_server.gui.app import GuiApp
    from hrcc_server.gui.options import GuiSettings
    from hrcc_server.robot_server import ServerOptions, build_server, load_server_config
    from playwright.sync_api import sync_playwright

    model = big_model(n)
    meshes = [(c.mesh.vertices.astype(np.float32), c.mesh.faces.astype(np.uint32))
              for c in model if c.mesh is not None]
    out: dict[str, float] = {}
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        # Baseline: the same meshes straight into a bare viser server.
        with contextlib.redirect_stdout(io.StringIO()):
            bare = viser.ViserServer("127.0.0.1", 0, verbose=False)
        page = browser.new_page(viewport=VIEWPORT)
        page.goto(f"http://127.0.0.1:{bare.get_port()}")
        wait(lambda: bare.get_clients(), 30, "the bare viser page")
        start = time.perf_counter()
        for i, (vertices, faces) in enumerate(meshes):
            bare.scene.add_mesh_simple(f"/m/{i}", vertices, faces, color=(200, 40, 40))
        bare.gui.add_markdown(f"drawn {len(meshes)} bare")
        drawn_in_browser(page, f"drawn {len(meshes)} bare")
        out["bare viser server"] = time.perf_counter() - start
        page.close()
        bare.stop()

        config = load_server_config()
        config["bridge"].port = 0
        robot = build_server(ServerOptions(config=config, scenario=None, scan=False))
        background = BackgroundServer(robot.app)
        background.start()
        client = HrccClient(robot.app.url, client_name="bench")
        gui = GuiApp(GuiSettings(url=robot.app.url, port=0)).start()
        page = browser.new_page(viewport=VIEWPORT)
        page.goto(f"http://127.0.0.1:{gui.settings.port}")
        page.get_by_text("connected to the robot server").wait_for(timeout=30000)
        start = time.perf_counter()
        client.push(model, check=False)
        pushed = time.perf_counter() - start
        wait(lambda: len(gui.renderer.drawn_keys()) >= len(meshes), 120, "the GUI's scene")
        sent = time.perf_counter() - start
        gui.server.gui.add_markdown(f"drawn {len(meshes)} hrcc")
        drawn_in_browser(page, f"drawn {len(meshes)} hrcc")
        out["hrcc push -> GUI drawn"] = time.perf_counter() - start
        out["  of which: the push (Rhino client -> server)"] = pushed
        out["  of which: until the GUI server sent the scene"] = sent
        page.close()
        gui.stop()
        client.close()
        background.stop()
        browser.close()
    return out


# -- 3. CPU while the robot moves ---------------------------------------------------------------

def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def gui_cpu(seconds: float) -> dict[str, float]:
    """Server and GUI each in a process of its own, as on a site: only the GUI is measured."""
    from hrcc.examples import drywall_model
    from hrcc_rhino.client import HrccClient
    from playwright.sync_api import sync_playwright

    hrcc = [sys.executable, "-m", "hrcc_rhino.cli"]
    server = subprocess.Popen([*hrcc, "serve", "--sim", "drywall", "--approve", "auto",
                               "--no-mesh-server", "--port", "0", "--tcp-speed", "0.5"],
                              stdout=subprocess.PIPE, text=True, cwd=ROOT)
    bridge = _line_with(server, "listening on").split()[-1]
    gui = subprocess.Popen([*hrcc, "gui", "--url", bridge, "--port", "0"],
                           stdout=subprocess.PIPE, text=True, cwd=ROOT)
    url = _line_with(gui, "gui on").split()[-1]
    client = HrccClient(bridge, client_name="bench")
    client.on_status()
    client.push(drywall_model())
    # The controller streams /joint_states at 62.5 Hz at rest too: count only changed poses.
    joints: list[float] = []
    last: list[list[float]] = [[]]

    def moved(msg: dict) -> None:
        if msg["position"] != last[0]:
            joints.append(time.perf_counter())
            last[0] = msg["position"]

    client.subscribe("/joint_states", "sensor_msgs/JointState", moved)
    # The scan finds the stacks: without it the twin has no material to plan with.
    client.call_service("/hrcc/start_task", "hrcc_msgs/StartTask", {"scan": True})
    out: dict[str, float] = {}
    try:
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport=VIEWPORT)
            page.goto(url)
            page.get_by_text("connected to the robot server").wait_for(timeout=60000)
            # Only the slices in which the controller streams (the robot moves) count.
            moving_cpu = moving_wall = 0.0
            moving_joints, deadline = 0, time.perf_counter() + 240
            while moving_wall < seconds and time.perf_counter() < deadline:
                cpu0, wall0, count0 = cpu_seconds(gui.pid), time.perf_counter(), len(joints)
                time.sleep(0.5)
                wall = time.perf_counter() - wall0
                if (len(joints) - count0) / wall >= 40:
                    moving_cpu += cpu_seconds(gui.pid) - cpu0
                    moving_wall += wall
                    moving_joints += len(joints) - count0
            if not moving_wall:
                raise SystemExit("benchmark: the robot never moved")
            out["hrcc gui process, % of one core"] = 100 * moving_cpu / moving_wall
            out["seconds of motion measured"] = moving_wall
            out["changed joint states per second meanwhile"] = moving_joints / moving_wall
            browser.close()
    finally:
        client.close()
        for process in (gui, server):
            stop_process(process)  # a task may still be moving: no figure depends on it
    return out


def _line_with(process: subprocess.Popen, text: str) -> str:
    for line in process.stdout:
        if text in line:
            return line.strip()
    raise SystemExit(f"benchmark: the process ended before printing {text!r}")


def wait(condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise SystemExit(f"benchmark: timed out waiting for {what}")
        time.sleep(0.02)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="latency run (s)")
    parser.add_argument("--components", type=int, default=1000)
    parser.add_argument("--cpu-seconds", type=float, default=20.0)
    parser.add_argument("--parts", default="latency,model,cpu")
    args = parser.parse_args()
    console = Console()
    parts = args.parts.split(",")
    if "latency" in parts:
        with console.status("latency: /joint_states at 62.5 Hz ..."):
            samples = latency(args.seconds)
        table = Table(title="/joint_states publish -> ... (ms)")
        for column in ("path", "samples", "p50", "p99", "max"):
            table.add_column(column)
        for name, values in samples.items():
            ms = [v * 1000 for v in values]
            table.add_row(name, str(len(ms)), f"{percentile(ms, 50):.2f}",
                          f"{percentile(ms, 99):.2f}", f"{max(ms):.2f}" if ms else "-")
        console.print(table)
        console.print("the GUI asks for /joint_states throttled to 25 ms (every second message "
                      "of the 62.5 Hz stream: a display's rate); aim: GUI p99 <= 20 ms")
    if "model" in parts:
        with console.status(f"a {args.components}-component model drawn in Chromium ..."):
            times = model_drawn(args.components)
        table = Table(title=f"{args.components} components until drawn in headless Chromium")
        table.add_column("path")
        table.add_column("seconds")
        table.add_column("ratio")
        base = times["bare viser server"]
        for name, value in times.items():
            table.add_row(name, f"{value:.2f}", f"{value / base:.2f}x")
        console.print(table)
        console.print("aim: hrcc push -> GUI drawn <= 3 s for 1,000 components")
    if "cpu" in parts:
        with console.status("CPU of hrcc gui while the robot moves ..."):
            cpu = gui_cpu(args.cpu_seconds)
        table = Table(title="hrcc gui while the simulated robot executes")
        table.add_column("figure")
        table.add_column("value")
        for name, value in cpu.items():
            table.add_row(name, f"{value:.1f}" if isinstance(value, float) else str(value))
        console.print(table)
        console.print("aim: <= 10 % of one core")


if __name__ == "__main__":
    main()
