"""``hrcc experiment gaps|blocks|drywall``: the paper's Tables 3, 4 and 5 (docs/experiments.md).

gaps     Table 3: block pick-and-place success versus gap, in the MuJoCo physics site, under
         the error model, the stud built into the first block's place in half the trials;
blocks   Table 4: placement RMSE/STD per axis against the independent truth, no gaps (the
         paper's Gazebo setting: ground-truth tags by default), read just before the release;
drywall  Table 5: the same for the panels on the deviated wall frame, in the MuJoCo drywall
         site (panels with mass held by the frame's magnets), just before the release and
         after settling; a panel that falls off the magnets or is pressed into the frame fails.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from hrcc.errors import HrccError

DEFAULTS = {  # per table: (errors, perception), as the paper ran it
    "gaps": ("default", "fused"),
    "blocks": ("none", "truth"),
    "drywall": ("none", "truth"),
}


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "experiment", help="reproduce the paper's experiments (Tables 3, 4, 5) in simulation",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("table", choices=sorted(DEFAULTS), help="which experiment")
    parser.add_argument("--trials", type=_positive, default=10,
                        help="trials per gap (gaps) or tasks (blocks, drywall); default 10")
    parser.add_argument("--gaps", default="10,5,3,1", help="gaps in mm (gaps); default 10,5,3,1")
    parser.add_argument("--seed", type=int, default=0, help="first seed; trial k uses seed+k")
    parser.add_argument("--errors", default=None, metavar="default|none|FILE.toml",
                        help="error model: default (gaps), none (blocks, drywall), or a TOML "
                        "file whose [errors] table overrides the defaults")
    parser.add_argument("--perception", choices=("single", "fused", "truth"), default=None,
                        help="one view per tag, several fused, or the tags' truth; default "
                        "fused (gaps), truth (blocks, drywall)")
    parser.add_argument("--conflicts", choices=("half", "all", "none"), default="half",
                        help="gaps: trials with the stud built into the first block's place; "
                        "default half (every other trial, as the paper)")
    parser.add_argument("--no-aware", dest="aware", action="store_false",
                        help="gaps: no extra views when the stud's 3σ along the gap exceeds it")
    parser.add_argument("--out", type=Path, default=Path("out/experiments"),
                        help="folder for the JSON, CSV and PNG files; default out/experiments")
    parser.set_defaults(func=run)


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected at least 1, got {value}")
    return value


def parse_gaps(text: str) -> list[float]:
    """'10,5,3,1' -> metres."""
    try:
        gaps = [float(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise HrccError(f"--gaps: expected millimetres separated by commas, got {text!r}") \
            from None
    if not gaps or any(not 0 < g < 100 for g in gaps):
        raise HrccError(f"--gaps: each gap must be between 0 and 100 mm, got {text!r}")
    return [g / 1000 for g in gaps]


def run(args) -> int:
    try:
        return _run(args)
    except HrccError as exc:
        print(f"hrcc experiment: {exc}", file=sys.stderr)
        return 2


def _run(args) -> int:
    from rich.console import Console

    from ..sim.errors import ErrorModel

    errors_name, perception = DEFAULTS[args.table]
    errors_name = args.errors or errors_name
    perception = args.perception or perception
    errors = ErrorModel.named(errors_name)
    gaps = parse_gaps(args.gaps) if args.table == "gaps" else []
    console = Console(width=max(140, Console().width))
    settings: dict[str, Any] = {
        "table": args.table, "trials": args.trials, "seed": args.seed, "errors": errors_name,
        "error_model": errors.to_dict(), "perception": perception, "aware": args.aware,
        "conflicts": args.conflicts,
    }
    from .runs import run_blocks, run_drywall, run_gaps

    if args.table == "gaps":
        written = run_gaps(console, gaps, args.trials, args.seed, errors, perception,
                           args.aware, settings, args.out, args.conflicts)
    elif args.table == "blocks":
        written = run_blocks(console, args.trials, args.seed, errors, perception, settings,
                             args.out)
    else:
        written = run_drywall(console, args.trials, args.seed, errors, perception, settings,
                              args.out)
    console.print("written: " + ", ".join(str(p) for p in written))
    return 0
