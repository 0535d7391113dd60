#!/usr/bin/env python3
"""Mutation testing of fan_ros/core and fan_ros/bagio with mutmut (`make mutants`).

mutmut rewrites the files it mutates, so it never runs in a developer's checkout: this script copies the
working tree (tracked files plus untracked ones git does not ignore) into build/mutants/tree, writes the mutmut
configuration there (tree/pyproject.toml; the repo itself has none) and runs `mutmut run` in that copy.
mutmut keeps its results in build/mutants/tree/mutants/, so a second run is incremental: it re-tests only
mutants of functions whose source changed, and survivors of functions that new or edited tests now cover.
A run stopped part-way (Ctrl-C) resumes where it stopped. `--fresh` throws the results away first.
mutmut re-tests every mutant of a function that a changed test file covered; after only adding tests,
`--retest-survivors` re-tests just the mutants judged and not caught before (survived, no tests, suspicious) and
keeps the earlier kills (a test added cannot un-kill a mutant), which measures the kill rate before and after
new tests over the same mutants.

Afterwards it prints a summary (mutants, killed, survived, timed out, no tests, kill rate, per module) and
writes build/mutants/summary.json, build/mutants/summary.md and build/mutants/survivors.txt (every survivor
with its diff). Kill rate = (killed + timed out) / (all mutants - skipped): a mutant that no selected test
runs ("no tests") counts as not killed; mutants not checked yet (a run stopped part-way) are left out.

Groups (`--group NAME`, default core): what is mutated, which tests run against it, and how mutmut isolates a
mutant's test run. `core` is core + bagio (above; mutmut's default fork runner). The others (issue 29) run in a
folder of their own, build/mutants/<group>/ (tree, summaries), so their results never mix with core's:
  runtime      fan_ros/policy/runtime.py against test/policy/test_runtime.py and test_absolute_actions.py
  stats_client fan_ros/ros/stats_client.py against test/ros/test_stats_client.py (real rclpy in the test)
  calibration  fan_ros/calibration/*.py against test/calibration/
  report       fan_ros/study/report.py against test/study/test_report.py
  tasks        sim_bridge/tasks/*.py against test/sim_bridge/test_rubrics.py and test_task_geometry.py (PyBullet
               DIRECT; not test_tasks.py, 6 min of expert rollouts per mutant of a shared function)
The groups whose tests bring torch, rclpy or PyBullet use mutmut's `forkserver` isolation: mutmut's main process
never imports pytest, a server process imports the tests once (collection) and forks a fresh child per mutant,
so no child inherits an initialised ROS context, a PyBullet connection or torch's thread pools from the stats run
(the default fork runner forks from the process that ran the whole suite). `--sample N [--seed S]` judges a
random sample of N mutants per module (fixed seed; the same N and S pick the same mutants), for modules too
large to run whole.

Usage: tools/mutants.py [--group NAME] [--modules GLOB ...] [--tests PATH ...] [--rev REV] [--max-children N]
                        [--fresh] [--sample N [--seed S]]
                        [--retest-survivors [--with-unchecked] [--names GLOB ...]] [--report-only]
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import os
import random
import shutil
import subprocess
import sys
import tempfile
import time
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Where the tree, the results and the summaries go (MUTANTS_OUT moves them, e.g. for a second run beside one).
OUT = Path(os.environ.get("MUTANTS_OUT", ROOT / "build" / "mutants")).resolve()
TREE = OUT / "tree"

#: What gets mutated: the two numpy/stdlib-and-bag-library layers every consumer builds on.
DEFAULT_MODULES = ["fan_ros/core/*.py", "fan_ros/bagio/*.py"]
#: The tests that exercise core and bagio in-process (mutmut maps each test to the functions it calls, in
#: this process only: a test that reaches core only through a `fan_ros` subprocess kills nothing here).
#: test/core and test/bagio are the suites of these two packages and take about 40 s; the others (calibration,
#: teleop, the stats CLI) add little in-process coverage of core/bagio and much time per mutant (each runs
#: every test that covers the mutated function), and test/nodes, test/policy, test/sim_bridge, test/hostile
#: bring ROS graphs, torch and PyBullet, which are slow and not fork-safe under mutmut's forking runner.
DEFAULT_TESTS = ["test/core", "test/bagio"]
#: Tests about the source text itself, which mutmut's trampolines change (core then imports mutmut).
DESELECT = ["test/core/test_core_imports_pure.py"]
#: Never mutated: the public names and error classes (declarations, no behaviour to kill).
DO_NOT_MUTATE = ["fan_ros/core/__init__.py", "fan_ros/core/errors.py", "fan_ros/bagio/errors.py",
                 "fan_ros/calibration/__init__.py", "fan_ros/calibration/errors.py"]


@dataclass(frozen=True)
class Group:
    modules: tuple[str, ...]
    tests: tuple[str, ...]
    #: mutmut's process_isolation: "fork" (from the process that collected the stats) or "forkserver"
    isolation: str = "fork"


#: `--group NAME`: the module sets of `make mutants` (see the docstring). Tests are in-process tests of the
#: module (mutmut maps tests to functions in its stats process only), never slow-marked files.
GROUPS = {
    "core": Group(tuple(DEFAULT_MODULES), tuple(DEFAULT_TESTS)),
    "runtime": Group(("fan_ros/policy/runtime.py",),
                     ("test/policy/test_runtime.py", "test/policy/test_absolute_actions.py"), "forkserver"),
    "stats_client": Group(("fan_ros/ros/stats_client.py",), ("test/ros/test_stats_client.py",), "forkserver"),
    "calibration": Group(("fan_ros/calibration/*.py",), ("test/calibration",)),
    "report": Group(("fan_ros/study/report.py",), ("test/study/test_report.py",)),
    # test_tasks.py is left out: it runs every task's expert in the simulator (6 min on the 2-core machine), and a
    # mutant of a function every task calls would run all of it; test_rubrics.py judges the rubrics on built frames
    # and near misses in seconds, test_task_geometry.py the shared geometry, the registry and what a rollout records
    "tasks": Group(("sim_bridge/tasks/*.py",),
                   ("test/sim_bridge/test_rubrics.py", "test/sim_bridge/test_task_geometry.py"), "forkserver"),
}
#: The mutant name `--sample` runs first: none has it, so mutmut generates the mutants and collects the stats,
#: then stops (it refuses a filter that matches nothing); the sample is drawn from the names generated.
NO_SUCH_MUTANT = "fan_ros_mutants_generate_only"


def set_out(group: str) -> None:
    """Where `group`'s tree and summaries live: OUT itself for core, OUT/<group> for the others."""
    global OUT, TREE
    if group != "core":
        OUT = OUT / group
    TREE = OUT / "tree"
#: Copied into the tree besides what mutmut copies itself (test/, setup.cfg, pyproject.toml).
ALSO_COPY = ["config", "bags", "tools", "resource", "package.xml", "setup.py", "msg_specs", "pytest.ini"]


def _rel(path: Path) -> str:
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def log(msg: str) -> None:
    print(f"mutants: {msg}", flush=True)


def working_tree_files(root: Path = ROOT) -> list[str]:
    out = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=root,
                         check=True, capture_output=True).stdout.decode()
    return sorted({p for p in out.split("\0") if p and (root / p).is_file()})


def sync_tree(source: Path, files: list[str]) -> None:
    """Make TREE a copy of `files` under `source`. A file is rewritten only when its content differs, so an
    unchanged file keeps the mtime mutmut compares to decide whether its mutants must be regenerated; files
    gone from the source go from the tree."""
    keep = set(files)
    copied = 0
    for rel in files:
        src, dst = source / rel, TREE / rel
        data = src.read_bytes()
        if dst.is_file() and dst.read_bytes() == data:
            continue
        dst.parent.mkdir(parents=True, exist_ok=True)
        dst.write_bytes(data)
        shutil.copymode(src, dst)
        copied += 1
    removed = 0
    for path in sorted(TREE.rglob("*"), reverse=True):
        rel = path.relative_to(TREE).as_posix()
        if rel.split("/")[0] in ("mutants", "pyproject.toml") or "__pycache__" in rel.split("/"):
            continue
        if path.is_file() and rel not in keep:
            path.unlink()
            removed += 1
        elif path.is_dir() and not any(path.iterdir()):
            path.rmdir()
    log(f"tree {_rel(TREE)}: {copied} file(s) changed, {removed} removed, {len(files)} in all")


def sync_from(rev: str | None) -> None:
    """Copy the working tree (rev None) or the committed tree of `rev` into TREE."""
    if rev is None:
        sync_tree(ROOT, working_tree_files())
        return
    with tempfile.TemporaryDirectory(prefix="mutants-src-") as tmp:
        archive = subprocess.run(["git", "archive", rev], cwd=ROOT, check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=archive, check=True)
        files = sorted(p.relative_to(tmp).as_posix() for p in Path(tmp).rglob("*") if p.is_file())
        sync_tree(Path(tmp), files)


def toml_list(items: list[str]) -> str:
    return "[" + ", ".join(json.dumps(i) for i in items) + "]"


def write_config(modules: list[str], tests: list[str], isolation: str = "fork") -> None:
    pytest_args = (["-q", "-p", "no:cacheprovider", "-p", "fan_ros_mutants_plugin"]
                   + [f"--ignore={d}" for d in DESELECT])
    text = "\n".join([
        "# written by tools/mutants.py for `make mutants`; edit that script, not this copy",
        "[tool.mutmut]",
        # the whole package is copied (so every import resolves inside the tree), only `modules` is mutated
        f"source_paths = {toml_list(['fan_ros', 'sim_bridge'])}",
        f"only_mutate = {toml_list(modules)}",
        f"do_not_mutate = {toml_list(DO_NOT_MUTATE)}",
        f"also_copy = {toml_list(ALSO_COPY)}",
        f"pytest_add_cli_args_test_selection = {toml_list(tests)}",
        f"pytest_add_cli_args = {toml_list(pytest_args)}",
        # the tree lies inside the checkout's git repository: git would answer for the checkout, not the copy
        "use_git_change_detection = false",
        f"process_isolation = {json.dumps(isolation)}",
        "",
    ])
    path = TREE / "pyproject.toml"
    if not path.is_file() or path.read_text() != text:
        path.write_text(text)


def make_sample_bags(env: dict[str, str]) -> Path:
    """The sample bags, made once per run by the unmutated copy (see tools/fan_ros_mutants_plugin.py)."""
    out = OUT / "sample_bags"
    shutil.rmtree(out, ignore_errors=True)
    subprocess.run([sys.executable, "tools/make_sample_bags.py", "-o", str(out)], cwd=TREE, check=True,
                   env=dict(env, PYTHONPATH=str(TREE)), stdout=subprocess.DEVNULL)
    return out


#: mutmut's exit codes that mean the tests caught the mutant (killed, pytest's internal error, timeouts).
CAUGHT = {1, 3, 36, 24, -24, 152, 255}


def _module_of(meta: Path) -> str:
    return meta.relative_to(TREE / "mutants").as_posix()[: -len(".meta")]


def _function_of(mutant: str) -> str:
    return mutant.rpartition(".")[2].rsplit("__mutmut_", 1)[0]


def verdicts() -> dict[str, tuple[int | None, str | None, Path]]:
    """Every mutant's cached exit code, with the hash of its function when it was judged and its .meta file."""
    out = {}
    for meta in (TREE / "mutants").rglob("*.py.meta"):
        data = json.loads(meta.read_text())
        hashes = data.get("hash_by_function_name", {})
        for name, code in data["exit_code_by_key"].items():
            out[name] = (code, hashes.get(_function_of(name)), meta)
    return out


def restore_verdicts(before: dict[str, tuple[int | None, str | None, Path]], retested: set[str]) -> int:
    """After a survivors-only run: mutmut resets every verdict of a function whose tests' file changed. Put back
    the verdicts of the mutants this run did not re-test, where the function is unchanged (same hash): a mutant
    the earlier tests caught stays caught when tests were only added, and one not re-tested (outside --names)
    keeps its old verdict (so the kill rate is then a lower bound)."""
    restored = 0
    by_meta: dict[Path, list[tuple[str, int]]] = defaultdict(list)
    now = verdicts()
    for name, (code, digest, meta) in before.items():
        if (code is not None and name not in retested and name in now and now[name][0] is None
                and now[name][1] == digest):
            by_meta[meta].append((name, code))
    for meta, items in by_meta.items():
        data = json.loads(meta.read_text())
        for name, code in items:
            data["exit_code_by_key"][name] = code
            restored += 1
        meta.write_text(json.dumps(data, indent=4))
    return restored


def run_mutmut(max_children: int, env: dict[str, str], names: list[str] | None = None) -> int:
    cmd = ["nice", "-n", os.environ.get("MUTANTS_NICE", "10"), sys.executable, "-m", "mutmut", "run",
           "--max-children", str(max_children), *(names or [])]
    log(f"running {' '.join(cmd[3:10])}{f' ({len(names)} named mutants)' if names else ''} in {_rel(TREE)} (nice {cmd[2]}; "
        f"ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']})")
    return subprocess.run(cmd, cwd=TREE, env=env).returncode


def report(started: float | None) -> dict:
    """Read mutmut's results in the tree (in-process: its API is pinned with mutmut==3.10.0) and write them."""
    os.chdir(TREE)
    from mutmut.mutation.diff_apply import get_diff_for_mutant
    from mutmut.mutation.data import SourceFileMutationData
    from mutmut.stats import status_by_exit_code
    from mutmut.utils.file_utils import walk_mutatable_files

    per_module: dict[str, Counter] = defaultdict(Counter)
    survivors: list[tuple[str, str, str]] = []
    for path in walk_mutatable_files():
        if not (Path("mutants") / (str(path) + ".meta")).exists():
            continue
        m = SourceFileMutationData(path=path)
        m.load()
        for name, code in m.exit_code_by_key.items():
            status = status_by_exit_code[code]
            per_module[str(path)][status] += 1
            if status in ("survived", "no tests", "suspicious"):
                survivors.append((str(path), name, status))
    total = sum(per_module.values(), Counter())

    def rate(c: Counter) -> float:
        checked = sum(c.values()) - c["skipped"] - c["not checked"]
        return 100.0 * (c["killed"] + c["timeout"]) / checked if checked else 0.0

    summary = {
        "tool": "mutmut " + _version(),
        "mutants": sum(total.values()), "killed": total["killed"], "survived": total["survived"],
        "timeout": total["timeout"], "no_tests": total["no tests"], "suspicious": total["suspicious"],
        "skipped": total["skipped"], "not_checked": total["not checked"], "kill_rate_percent": round(rate(total), 1),
        "wall_s": round(time.monotonic() - started) if started is not None else None,
        "modules": {p: dict(c, kill_rate_percent=round(rate(c), 1)) for p, c in sorted(per_module.items())},
    }
    (OUT / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")

    with open(OUT / "survivors.txt", "w", encoding="utf-8") as f:
        f.write(f"# {len(survivors)} mutants not killed (survived, no tests, suspicious); "
                f"`cd {TREE} && {sys.executable} -m mutmut show NAME` shows one\n")
        for path, name, status in sorted(survivors):
            try:
                diff = get_diff_for_mutant(name, path=path)
            except Exception as e:  # a diff we cannot render must not lose the rest of the list
                diff = f"(no diff: {e})"
            f.write(f"\n## {name}: {status}\n{diff}\n")

    cols = ["killed", "survived", "timeout", "no tests", "suspicious", "not checked"]
    lines = ["| module | mutants | " + " | ".join(cols) + " | kill rate |", "|---" * (len(cols) + 3) + "|"]
    for p, c in sorted(per_module.items()):
        lines.append(f"| {p} | {sum(c.values())} | " + " | ".join(str(c[k]) for k in cols) + f" | {rate(c):.1f}% |")
    lines.append(f"| **all** | {sum(total.values())} | " + " | ".join(str(total[k]) for k in cols)
                 + f" | {rate(total):.1f}% |")
    (OUT / "summary.md").write_text("\n".join(lines) + "\n")

    print("\n".join(lines))
    print(f"mutants: {summary['mutants']}  killed: {summary['killed']}  survived: {summary['survived']}  "
          f"timed out: {summary['timeout']}  no tests: {summary['no_tests']}  suspicious: {summary['suspicious']}  "
          f"not checked: {summary['not_checked']}  kill rate: {summary['kill_rate_percent']}%")
    log(f"survivors with diffs: {_rel(OUT / 'survivors.txt')}; "
        f"summary: {_rel(OUT / 'summary.json')}, {_rel(OUT / 'summary.md')}")
    return summary


def sample_names(args: argparse.Namespace, env: dict[str, str]) -> list[str]:
    """The mutants of `--sample N --seed S` that have no verdict yet: N per module matching --modules (all of a
    smaller module), drawn from its sorted mutant names with random.Random(f"{S}:{module}")."""
    if not any(any(fnmatch.fnmatch(_module_of(meta), g) for g in args.modules)
               for meta in (TREE / "mutants").rglob("*.py.meta")):
        log("generating the mutants and collecting the stats first (mutmut then refuses the filter "
            f"{NO_SUCH_MUTANT!r}, which matches nothing: expected)")
        run_mutmut(args.max_children, env, [NO_SUCH_MUTANT])
    by_module: dict[str, list[str]] = defaultdict(list)
    now = verdicts()
    for name, (_, _, meta) in now.items():
        module = _module_of(meta)
        if any(fnmatch.fnmatch(module, g) for g in args.modules):
            by_module[module].append(name)
    chosen = []
    for module, names in sorted(by_module.items()):
        picked = sorted(random.Random(f"{args.seed}:{module}").sample(sorted(names), min(args.sample, len(names))))
        todo = [n for n in picked if now[n][0] is None]
        log(f"sample of {module}: {len(picked)} of {len(names)} mutants (seed {args.seed}), {len(todo)} to judge")
        chosen += todo
        # mutants outside the sample: no verdict, so the summary leaves them out ("not checked")
        stray = [n for n in names if n not in set(picked) and now[n][0] is not None]
        if stray:
            log(f"{module}: {len(stray)} mutant(s) outside this sample have a verdict from an earlier run; "
                "the summary counts them too (--fresh to measure the sample alone)")
    (OUT / "sample.txt").write_text(f"# --sample {args.sample} --seed {args.seed}\n" + "".join(
        f"{n}\n" for module, names in sorted(by_module.items())
        for n in sorted(random.Random(f"{args.seed}:{module}").sample(sorted(names), min(args.sample, len(names))))))
    return chosen


def _version() -> str:
    from importlib.metadata import version

    return version("mutmut")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--group", choices=sorted(GROUPS), default="core",
                    help="which modules, tests and isolation (default core: core + bagio); results in "
                         "build/mutants/<group>/ for groups other than core")
    ap.add_argument("--modules", nargs="+", help="globs of files to mutate (repo paths; default: the group's)")
    ap.add_argument("--tests", nargs="+", help="test files or folders to run (default: the group's)")
    ap.add_argument("--sample", type=int, metavar="N",
                    help="judge only a random sample of N mutants per module (drawn with --seed from every mutant "
                         "of the module; mutants of the sample judged before keep their verdict)")
    ap.add_argument("--seed", type=int, default=0, help="the seed of --sample (default 0)")
    ap.add_argument("--max-children", type=int, default=int(os.environ.get("MUTANTS_JOBS", "1")))
    ap.add_argument("--fresh", action="store_true", help="drop earlier results and start over")
    ap.add_argument("--rev", help="mutate this commit's tree (e.g. HEAD) instead of the working tree, so that "
                                  "uncommitted edits in the checkout stay out of the run")
    ap.add_argument("--report-only", action="store_true", help="only summarise the results already there")
    ap.add_argument("--retest-survivors", action="store_true",
                    help="after adding tests (and changing no existing test or product code): re-test only the "
                         "mutants not caught last time and keep the earlier kills, instead of everything that "
                         "mutmut's change detection resets")
    ap.add_argument("--with-unchecked", action="store_true",
                    help="with --retest-survivors: also test the mutants not checked yet (new mutants of functions "
                         "changed since the last run, whose earlier verdicts mutmut dropped)")
    ap.add_argument("--names", nargs="+", metavar="GLOB",
                    help="with --retest-survivors: only the survivors whose mutmut name matches one of these")
    args = ap.parse_args()
    group = GROUPS[args.group]
    args.modules = args.modules or list(group.modules)
    args.tests = args.tests or list(group.tests)
    set_out(args.group)
    for m in args.modules:
        if not any(fnmatch.fnmatch(p, m) for p in working_tree_files()):
            ap.error(f"--modules {m}: matches no file of the checkout")

    if not args.report_only:
        if args.fresh and TREE.exists():
            shutil.rmtree(TREE)
        TREE.mkdir(parents=True, exist_ok=True)
        sync_from(args.rev)
        # exists before mutmut starts: PYTHONPATH names it, and a path missing at startup is never searched
        (TREE / "mutants").mkdir(exist_ok=True)
        write_config(args.modules, args.tests, group.isolation)
        env = dict(os.environ)
        env.setdefault("ROS_DOMAIN_ID", str(random.randint(1, 100)))
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        env["FAN_ROS_MUTANTS_SAMPLE_BAGS"] = str(make_sample_bags(env))
        # subprocesses the tests start (`python tools/...`) import fan_ros from the mutated copy too; tools/
        # holds the pytest plugin (both exist before mutmut starts, or Python would never search them)
        env["PYTHONPATH"] = os.pathsep.join([str(TREE / "mutants"), str(TREE / "tools")])
        started = time.monotonic()
        names = None
        if args.retest_survivors:
            before = verdicts()
            names = sorted(n for n, (code, _, meta) in before.items()
                           # not checked yet: a normal run's job, or with --with-unchecked this one's (a normal run
                           # would also re-test every mutant that edited tests cover)
                           if (code is None and args.with_unchecked or code is not None and code not in CAUGHT)
                           and any(fnmatch.fnmatch(_module_of(meta), g) for g in args.modules)
                           and (not args.names or any(fnmatch.fnmatch(n, g) for g in args.names)))
            if not names:
                log("no survivors to re-test")
                report(started)
                return 0
        elif args.sample:
            names = sample_names(args, env)
            if not names:
                log(f"every mutant of the sample ({args.sample} per module, seed {args.seed}) has a verdict")
                report(started)
                return 0
        rc = run_mutmut(args.max_children, env, names)
        if args.retest_survivors:
            log(f"kept {restore_verdicts(before, set(names or []))} earlier verdict(s) of mutants not re-tested that "
                "mutmut's test-change detection had reset")
        if rc != 0:
            log(f"mutmut run exited {rc}; the results so far stay in {_rel(TREE)}/mutants")
            return rc
    else:
        started = None
    report(started)
    return 0


if __name__ == "__main__":
    sys.exit(main())
