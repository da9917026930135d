"""Table 5's negative controls: the drywall task (default errors, fused perception, the closed
loop) with the flange's F/T sensor biased by +50 N along the tool's axis or zeroed (a dead
channel). Each must end in a named fault of the guarded place before any panel is pressed on:
no panel's peak force against the frame may pass 160 N (what the jaws' pads hold).

    .venv/bin/python benchmarks/drywall_controls.py              # seeds 0-4, both controls
    .venv/bin/python benchmarks/drywall_controls.py --trials 2   # a quick look

Printed: per control and seed, each panel's outcome and its peak force against the frame;
the count of tasks that ended in the expected fault.
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

from hrcc_server.drivers.guarded import SENSOR_BIAS, SENSOR_DEAD
from hrcc_server.experiment.trials import run_drywall_trial
from hrcc_server.planning.robot import RobotModel
from hrcc_server.sim.errors import ErrorModel
from hrcc_server.sim.physics_ft import SensorErrors
from hrcc_server.workflow.engine import Sensing

CONTROLS = {
    "biased +50 N": (SensorErrors(bias=(0.0, 0.0, 50.0, 0.0, 0.0, 0.0)), SENSOR_BIAS),
    "zeroed": (SensorErrors(zeroed=True), SENSOR_DEAD),
}


def _task(args: tuple[str, int]) -> tuple[str, int, list[dict], float]:
    name, seed = args
    began = time.perf_counter()
    result = run_drywall_trial(RobotModel.load(), seed, ErrorModel.named("default"), "fused",
                               Sensing.GUARDED, sensor=CONTROLS[name][0])
    return name, seed, result.panels, time.perf_counter() - began


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    jobs = [(name, seed) for name in CONTROLS for seed in range(args.trials)]
    with ProcessPoolExecutor(args.workers) as pool:
        results = list(pool.map(_task, jobs))
    for name, (_, fault) in CONTROLS.items():
        mine = [r for r in results if r[0] == name]
        faulted = sum(1 for _, _, panels, _ in mine if panels and panels[-1]["outcome"] == fault)
        peak = max((p["peak_force_n"] for _, _, panels, _ in mine for p in panels), default=0.0)
        print(f"{name}: {faulted} of {len(mine)} tasks ended in {fault}; the most any panel "
              f"was pressed against the frame: {peak:.1f} N")
        for _, seed, panels, wall in mine:
            print(f"  seed {seed} ({wall:.0f} s): " + "; ".join(
                f"{p['id']} {p['outcome']} ({p['peak_force_n']} N)" for p in panels))


if __name__ == "__main__":
    main()
