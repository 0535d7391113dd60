"""`fan_ros demo` (what `make demo` runs): the live pipeline in the simulator (fan_ros.cli.live_demo), or with
--offline the offline FAN path end to end on the sample bags (OFFLINE_STEPS)."""

from __future__ import annotations

import argparse
import datetime as _dt
import json
from pathlib import Path

from .main import main as fan_ros

ROOT = Path(__file__).resolve().parents[2]

OFFLINE_STEPS = """\
With --offline, the offline FAN path on the sample bags instead:
1. freeze q(C) from the calibration bags (`fan_ros stats compute`),
2. verify its fingerprint (`fan_ros stats verify`),
3. show why it matters on a task stream (`fan_ros stats protocols`),
4. export it for openpi and LeRobot training (`fan_ros stats export`), and import both back.
Outputs go to a fresh folder under build/demo/ (frozen files are never overwritten).
"""


def step(title: str, argv: list[str]) -> None:
    print(f"\n=== {title}\n$ fan_ros {' '.join(argv)}", flush=True)
    code = fan_ros(argv)
    if code != 0:
        raise SystemExit(f"demo: step '{title}' failed with exit code {code}")


def register(sub: argparse._SubParsersAction) -> None:
    from . import live_demo

    p = sub.add_parser("demo", help="the main job end to end on the simulated robot (what `make demo` runs); "
                       "--offline: the statistics path on the sample bags",
                       description=f"{live_demo.__doc__}\n{OFFLINE_STEPS}",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("-o", "--output", help="output folder (default: build/demo/<time>)")
    p.add_argument("--offline", action="store_true", help="the offline path on the sample bags (default: the live "
                   "pipeline)")
    p.add_argument("--bags", default=str(ROOT / "bags"), help="with --offline: the sample bags folder (default: bags/)")
    live_demo.add_arguments(p.add_argument_group("the live pipeline"))
    p.set_defaults(func=cmd_demo)


def cmd_demo(args: argparse.Namespace) -> int:
    if not args.offline:
        from .live_demo import run

        return run(args)
    return offline(args)


def offline(args: argparse.Namespace) -> int:
    bags = Path(args.bags)
    out = Path(args.output) if args.output else ROOT / "build" / "demo" / _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    calibration = bags / "calibration" / "sample"
    stream = [bags / "tasks" / f"{t}.mcap" for t in ("press_button", "stack_bowls", "push_box")]
    for path in [calibration, *stream]:
        if not path.exists():
            raise SystemExit(f"demo: {path} is missing; remake the sample bags with `make bags`")
    stats = out / "stats" / "sample_calibration.json"
    step("freeze q(C) from the calibration set", ["stats", "compute", str(calibration), "-o", str(stats)])
    step("verify the frozen file", ["stats", "verify", str(stats)])
    step("compare the protocols on a task stream",
         ["stats", "protocols", "--calibration", str(stats), "--stream", *map(str, stream), "-o", str(out / "protocols")])
    for fmt in ("openpi", "lerobot"):
        step(f"export for {fmt}", ["stats", "export", str(stats), "--format", fmt, "-o", str(out / fmt)])
        step(f"import the {fmt} export back", ["stats", "import", str(out / fmt), "-o", str(out / "stats" / f"from_{fmt}.json")])
    fingerprints = {json.loads(p.read_text())["fingerprint"] for p in (out / "stats").glob("*.json")}
    if len(fingerprints) != 1:
        raise SystemExit(f"demo: round trips changed the coordinate system: {sorted(fingerprints)}")
    report = json.loads((out / "protocols" / "report.json").read_text())
    ans2 = max(a["max"] for a in report["protocols"]["ANS-II"]["amplification_vs_fan"] if a["max"] is not None)
    print(f"""
=== done
calibration bags : {calibration}
frozen stats     : {stats}
fingerprint      : {fingerprints.pop()} (identical after openpi and LeRobot round trips)
protocol report  : {out / 'protocols' / 'report.md'} (+ report.json, intervals.png)
exports          : {out / 'openpi' / 'norm_stats.json'}, {out / 'lerobot' / 'stats.json'}
ANS-II (first-task statistics) amplifies normalized motion up to {ans2:.1f}x relative to FAN on this stream.""")
    return 0
