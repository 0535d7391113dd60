#!/usr/bin/env python3
"""The hand-made mutants of issue 29, applied one at a time to a copy of the tree and run against their tests.

Each mutant is one exact text replacement in one file (the text must occur exactly once, so a mutant that no
longer matches the code is reported as stale instead of silently testing nothing) and the test files that are
meant to kill it, run with `-m "not slow"` (what `make test-fast` runs). The copy lives in
build/handmade_mutants/tree (MUTANTS_OUT/../handmade_mutants with MUTANTS_OUT set), never the checkout; a probe
first runs every test file unmutated and must pass. Prints a markdown table (also written to
build/handmade_mutants/table.md): killed (the tests failed), survived (they passed) or stale.

Usage: tools/handmade_mutants.py [--only ID ...] [--tests PATH ...] [-k EXPRESSION] [--list]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
from mutants import working_tree_files  # noqa: E402

OUT = (Path(os.environ["MUTANTS_OUT"]).parent / "handmade_mutants" if os.environ.get("MUTANTS_OUT")
       else ROOT / "build" / "handmade_mutants").resolve()
TREE = OUT / "tree"


@dataclass(frozen=True)
class Mutant:
    id: str
    what: str  # the survivor of issue 29, in its words
    path: str
    old: str
    new: str
    tests: tuple[str, ...]


MUTANTS = [
    Mutant("press-any-depth", "button counted as pressed at any depth", "sim_bridge/tasks/contact.py",
           "f.button_depth >= BUTTON_PRESSED_DEPTH", "f.button_depth >= 0", ("test/sim_bridge/test_rubrics.py",)),
    Mutant("rubric-while", "a rubric passing several stages in one frame (Rubric.update with a while loop)",
           "sim_bridge/tasks/base.py",
           "        if k < len(self.stages) and self.stages[k].reached(frame):\n"
           "            self.reached.append((self.stages[k].name, frame.t))",
           "        while k < len(self.stages) and self.stages[k].reached(frame):\n"
           "            self.reached.append((self.stages[k].name, frame.t))\n"
           "            k = len(self.reached)", ("test/sim_bridge/test_rubrics.py",)),
    Mutant("push-box-30cm", "push_box goal tolerance 3 cm -> 30 cm", "sim_bridge/tasks/contact.py",
           "abs(b[1] - self.GOAL_Y) < 0.03", "abs(b[1] - self.GOAL_Y) < 0.30", ("test/sim_bridge/test_rubrics.py",)),
    Mutant("accept-first-only", "PolicyRuntime.accept checks the expected fingerprint only until the first "
           "statistics were accepted", "fan_ros/policy/runtime.py",
           "if self.expected is not None and stats.fingerprint != self.expected:",
           "if self.expected is not None and self.pipeline is None and stats.fingerprint != self.expected:",
           ("test/policy/test_runtime.py",)),
    Mutant("client-asks-once", "the stats client never asks again after its first call",
           "fan_ros/ros/stats_client.py",
           "    def _on_response(self, future) -> None:\n        self._pending = None\n",
           "    def _on_response(self, future) -> None:\n", ("test/ros/test_stats_client.py",)),
    Mutant("client-ignores-success", "the service's `success` flag never looked at", "fan_ros/ros/stats_client.py",
           "if not response.success:", "if False:", ("test/ros/test_stats_client.py",)),
    Mutant("eval-on-demo-seeds", "study: evaluating on the demonstrations' own seeds", "fan_ros/study/runner.py",
           "return range(EVAL_SEED_BASE, EVAL_SEED_BASE + int(rollouts))",
           "return range(DEMO_FIRST_SEED, DEMO_FIRST_SEED + int(rollouts))", ("test/study/test_seeds.py",)),
    Mutant("rollouts-diagonal", "study: rollout count of the diagonal (rollouts_other instead of rollouts)",
           "fan_ros/study/runner.py", "return config.rollouts if (task == stage - 1 or stage == tasks)",
           "return config.rollouts if (stage == tasks)", ("test/study/test_seeds.py",)),
    Mutant("rollouts-final-row", "study: rollout count of the final row (rollouts_other instead of rollouts)",
           "fan_ros/study/runner.py", "return config.rollouts if (task == stage - 1 or stage == tasks)",
           "return config.rollouts if (task == stage - 1)", ("test/study/test_seeds.py",)),
    Mutant("bwt-sign", "sign of BWT in study/report.py", "fan_ros/study/report.py",
           '"BWT": metrics.backward_transfer(run["scores"])', '"BWT": -metrics.backward_transfer(run["scores"])',
           ("test/study/test_report.py",)),
    Mutant("paired-sign", "sign of FAN-minus-baseline paired differences", "fan_ros/study/report.py",
           'm: t_interval([metric_of[(stream, reference, s)][m] - metric_of[(stream, protocol, s)][m]',
           'm: t_interval([metric_of[(stream, protocol, s)][m] - metric_of[(stream, reference, s)][m]',
           ("test/study/test_report.py",)),
    Mutant("stage2-no-replay", "stage 2 never replays (replay_batches stays 0)", "fan_ros/policy/continual.py",
           "steps, buffer_available=buffer is not None)", "steps, buffer_available=False)",
           ("test/policy/test_heads_and_continual.py",)),
    Mutant("freeze-primitives-only", "calibration: freeze refuses only when primitives are missing (range items "
           "not enforced)", "fan_ros/calibration/session.py",
           "        missing = self.progress.missing_required\n        try:\n            bags = bag_files(",
           "        missing = tuple(i for i in self.progress.missing_required\n"
           "                        if self.checklist.item(i).kind == \"primitive\")\n"
           "        try:\n            bags = bag_files(",
           ("test/calibration/test_session.py",)),
    Mutant("coverage-with-grippers", "calibration: the coverage report includes the grippers",
           "fan_ros/calibration/session.py",
           "joints = [d for d, g in enumerate(self.embodiment.gripper_mask) if not g]",
           "joints = [d for d, g in enumerate(self.embodiment.gripper_mask)]", ("test/calibration/test_session.py",)),
    Mutant("forced-is-the-flag", "calibration: provenance `forced` records the flag instead of \"items were "
           "missing\"", "fan_ros/calibration/session.py", '"forced": bool(missing or lag)', '"forced": bool(force)',
           ("test/calibration/test_session.py",)),
    Mutant("teleop-ignores-seed", "TeleoperatedExpert ignores its seed", "sim_bridge/teleoperator.py",
           "np.random.SeedSequence([int(s) for s in np.atleast_1d(seed)] + [0x4A4D])",
           "np.random.SeedSequence([0x4A4D])", ("test/sim_bridge/test_teleoperator.py",)),
    Mutant("server-fingerprint-unchecked", "a policy server stating another fingerprint is not refused (a fast "
           "test, not only the slow test_openpi_deploy.py)", "fan_ros/policy/remote.py",
           'stats_fingerprint=self.codec.fingerprint or "",',
           'stats_fingerprint=str(metadata.get("fan_stats_fingerprint", "")),',
           ("test/policy/test_absolute_actions.py",)),
    Mutant("msg-fingerprint-unchecked", "a stats message whose fingerprint does not match its numbers is accepted "
           "(a fast test, not only the slow test_hostile_inputs.py)", "fan_ros/ros/conversions.py",
           "if stats.fingerprint != msg.fingerprint:", "if False:",
           ("test/ros/test_conversions.py", "test/ros/test_stats_client.py")),
]


def pytest(tests: tuple[str, ...], env: dict[str, str], extra: tuple[str, ...] = ()) -> tuple[int, float, str]:
    started = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", "-m", "not slow",
                           *extra, *tests], cwd=TREE, env=env, capture_output=True, text=True, timeout=900)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("FAILED") or ln.startswith("ERROR")]
    return proc.returncode, time.monotonic() - started, (lines[0] if lines else proc.stdout.strip().splitlines()[-1])


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", nargs="+", metavar="ID", help="only these mutants")
    ap.add_argument("--list", action="store_true", help="list the mutants and exit")
    ap.add_argument("--tests", nargs="+", help="run these test files instead of each mutant's own")
    ap.add_argument("-k", dest="keyword", help="pytest -k EXPRESSION (e.g. to leave a new test out: a 'before')")
    args = ap.parse_args()
    chosen = [m for m in MUTANTS if not args.only or m.id in args.only]
    if args.list:
        for m in chosen:
            print(f"{m.id}: {m.path}: {m.what}")
        return 0
    shutil.rmtree(TREE, ignore_errors=True)
    for rel in working_tree_files():
        (TREE / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, TREE / rel)
    env = dict(os.environ, PYTHONPATH=str(TREE), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    extra = ("-k", args.keyword) if args.keyword else ()
    tests_of = {m.id: tuple(args.tests) if args.tests else m.tests for m in chosen}
    probe_tests = tuple(dict.fromkeys(t for m in chosen for t in tests_of[m.id]))
    rc, seconds, last = pytest(probe_tests, env, extra)
    print(f"probe (no mutant): {len(probe_tests)} test files, rc {rc}, {seconds:.0f} s: {last}", flush=True)
    if rc != 0:
        print("the unmutated tests must pass first", file=sys.stderr)
        return 2
    rows = ["| mutant | file | what | tests (`-m 'not slow'`) | result |", "|---|---|---|---|---|"]
    failed = 0
    for m in chosen:
        path = TREE / m.path
        original = path.read_text()
        count = original.count(m.old)
        if count != 1:
            result = f"stale: the text occurs {count} times"
            failed += 1
        else:
            path.write_text(original.replace(m.old, m.new))
            try:
                rc, seconds, last = pytest(tests_of[m.id], env, extra)
            finally:
                path.write_text(original)
            if rc == 1:
                result = f"killed ({seconds:.0f} s): {last.removeprefix('FAILED ')}"
            else:
                result = f"{'survived' if rc == 0 else f'error rc {rc}'} ({seconds:.0f} s): {last}"
                failed += 1
        print(f"{m.id}: {result}", flush=True)
        shown = ", ".join(tests_of[m.id]) + (f" -k {args.keyword!r}" if args.keyword else "")
        rows.append(f"| {m.id} | {m.path} | {m.what} | {shown} | {result.replace('|', '/')} |")
    OUT.mkdir(parents=True, exist_ok=True)
    (OUT / "table.md").write_text("\n".join(rows) + "\n")
    print("\n".join(rows))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
