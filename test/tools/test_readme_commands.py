"""Every command the README shows works as written, in a fresh copy of the repository with the venv on PATH.

Rules the README follows so this can hold: ```bash blocks are run, in order, each as one bash script (a block
after `<!-- readme-test: background -->` is a set of nodes started together, checked to keep running and
stopped with Ctrl-C); ```text blocks are commands too long to run here (make demo, the full study) or needing a
ROS install: their `fan_ros` lines must parse with the real argument parser and their `make` targets exist.
Placeholders are in angle brackets and the test substitutes files it makes; an unknown placeholder fails.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT, ros_env

pytestmark = pytest.mark.slow  # (make test-fast skips it; make test and CI run it)

BLOCK = re.compile(r"(<!-- readme-test: (?P<mark>[a-z]+) -->\n)?```(?P<lang>[a-z]+)\n(?P<body>.*?)```", re.S)
PLACEHOLDER = re.compile(r"<[A-Za-z_][A-Za-z0-9_. ]*>")


def readme_blocks() -> list[tuple[str, str, str]]:
    """(language, marker, body) of every fenced block, in order."""
    text = (ROOT / "README.md").read_text()
    return [(m["lang"], m["mark"] or "", m["body"]) for m in BLOCK.finditer(text)]


def _write_foreign_bag(path: Path) -> None:
    """A bag as another tool records it: Float32MultiArray actions on /action, a 14-name JointState on
    /joint_states (names shuffled), written with mcap-ros2-support."""
    from mcap_ros2.writer import Writer

    from fan_ros.config import load_embodiment

    names = list(load_embodiment().names)
    rng = np.random.default_rng(0)
    with open(path, "wb") as f:
        writer = Writer(f)
        action = writer.register_msgdef("std_msgs/msg/Float32MultiArray",
                                        "std_msgs/MultiArrayLayout layout\nfloat32[] data\n"
                                        "================================================================================\n"
                                        "MSG: std_msgs/MultiArrayLayout\nstd_msgs/MultiArrayDimension[] dim\nuint32 data_offset\n"
                                        "================================================================================\n"
                                        "MSG: std_msgs/MultiArrayDimension\nstring label\nuint32 size\nuint32 stride\n")
        state = writer.register_msgdef("sensor_msgs/msg/JointState",
                                       "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n"
                                       "================================================================================\n"
                                       "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp\nstring frame_id\n"
                                       "================================================================================\n"
                                       "MSG: builtin_interfaces/Time\nint32 sec\nuint32 nanosec\n")
        for i in range(200):
            t = 10**9 + i * 10**7
            order = rng.permutation(14)
            writer.write_message("/joint_states", state, {"header": {"stamp": {"sec": t // 10**9, "nanosec": t % 10**9},
                                 "frame_id": ""}, "name": [names[k] for k in order],
                                 "position": [float(v) for v in rng.normal(size=14)[order]], "velocity": [], "effort": []},
                                 log_time=t, publish_time=t)
            writer.write_message("/action", action, {"layout": {"dim": [], "data_offset": 0},
                                                     "data": [float(v) for v in rng.normal(0, 0.05, 14)]},
                                 log_time=t, publish_time=t)
        writer.finish()


@pytest.fixture(scope="module")
def fresh_copy(tmp_path_factory) -> Path:
    """The repository's tracked and new files (what a clone of this state holds), with the venv linked in.
    The venv's bootstrap is brought up to date from the repository first (a no-op under `make test`): the README's
    `make venv` in the copy then finds it current and never reinstalls the shared venv from the copy's path."""
    bootstrap = subprocess.run([str(ROOT / "tools" / "bootstrap_venv.sh")], cwd=ROOT, capture_output=True, text=True,
                               timeout=900)
    assert bootstrap.returncode == 0, bootstrap.stderr[-3000:]
    out = tmp_path_factory.mktemp("readme") / "fan_ros"
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True, text=True,
                           check=True).stdout.split("\n")
    for name in filter(None, files):
        source = ROOT / name
        if source.is_file():
            (out / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, out / name)
    (out / ".venv").symlink_to(ROOT / ".venv")
    (out / "build").mkdir()
    _write_foreign_bag(out / "build" / "other_tool.mcap")
    _write_lerobot_dataset(out / "build" / "lerobot_dataset")
    return out


#: the task of the LeRobot dataset the README's `<task name>` stands for
LEROBOT_TASKS = ["press the button", "stack the bowls"]


def _write_lerobot_dataset(root: Path) -> None:
    """A LeRobot v3.0 dataset as LeRobot writes one (meta/info.json, meta/stats.json, meta/tasks.parquet,
    data/chunk-000/file-000.parquet): 50 episodes of 20 frames, 14-D action and observation.state named as our
    embodiment's; its stats.json holds LeRobot's own statistics (min, max, mean, std, count, q01..q99)."""
    import json

    import pyarrow as pa
    import pyarrow.parquet as pq

    from fan_ros.config import load_embodiment

    names = list(load_embodiment().names)
    rng = np.random.default_rng(3)
    episodes, length = 50, 20
    n = episodes * length
    episode = np.repeat(np.arange(episodes), length)

    def lists(values: np.ndarray) -> pa.Array:
        return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1)), values.shape[1])

    feature = {"dtype": "float32", "shape": [14], "names": names}
    (root / "meta").mkdir(parents=True)
    (root / "meta" / "info.json").write_text(json.dumps({
        "codebase_version": "v3.0", "fps": 30, "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "features": {"action": feature, "observation.state": dict(feature)}}))
    pq.write_table(pa.table({"task_index": pa.array(np.arange(len(LEROBOT_TASKS))),
                             "__index_level_0__": pa.array(LEROBOT_TASKS)}), root / "meta" / "tasks.parquet")
    (root / "data" / "chunk-000").mkdir(parents=True)
    columns = {"action": rng.normal(0, 0.01, (n, 14)).astype(np.float32),
               "observation.state": rng.normal(0, 0.3, (n, 14)).astype(np.float32)}
    (root / "meta" / "stats.json").write_text(json.dumps({key: {
        "min": x.min(0).tolist(), "max": x.max(0).tolist(), "mean": x.mean(0).tolist(), "std": x.std(0).tolist(),
        "count": [n], **{f"q{q:02d}": np.quantile(x, q / 100, axis=0).tolist() for q in (1, 10, 50, 90, 99)}}
        for key, x in columns.items()}))
    pq.write_table(pa.table({
        "action": lists(columns["action"]),
        "observation.state": lists(columns["observation.state"]),
        "episode_index": pa.array(episode), "frame_index": pa.array(np.tile(np.arange(length), episodes)),
        "index": pa.array(np.arange(n)), "task_index": pa.array(episode % len(LEROBOT_TASKS)),
    }), root / "data" / "chunk-000" / "file-000.parquet")


def _substitute(body: str, copy: Path) -> str:
    values = {"<your_bag.mcap>": str(copy / "build" / "other_tool.mcap"), "<action_topic>": "/action",
              "<joint_state_topic>": "/joint_states", "<lerobot_dataset>": str(copy / "build" / "lerobot_dataset"),
              "<task name>": LEROBOT_TASKS[0]}
    for key, value in values.items():
        body = body.replace(key, value)
    left = PLACEHOLDER.findall(body)
    assert not left, f"README placeholders the test does not know: {left}"
    return body


def _env(domain: int) -> dict[str, str]:
    env = ros_env(domain)
    env["PATH"] = f"{ROOT / '.venv' / 'bin'}{os.pathsep}{env.get('PATH', '')}"
    env["VIRTUAL_ENV"] = str(ROOT / ".venv")
    return env


def _run_background(body: str, copy: Path, env: dict[str, str]) -> None:
    lines = [line.split("  #")[0].strip() for line in body.splitlines()]
    nodes = [line for line in lines if line and not line.startswith(("export ", "#"))]
    assert nodes, "a background block starts nodes"
    procs = [subprocess.Popen(["bash", "-c", line], cwd=copy, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                              text=True, start_new_session=True) for line in nodes]
    outputs: list[list[str]] = [[] for _ in procs]
    readers = [threading.Thread(target=lambda p=p, out=out: out.extend(iter(p.stdout.readline, "")), daemon=True)
               for p, out in zip(procs, outputs)]
    for reader in readers:
        reader.start()
    try:
        # the nodes found each other (the policy got the statistics and joint states) when it says it acts
        deadline = time.monotonic() + 90
        while not any("acting under sha256:" in line for out in outputs for line in list(out)):
            for line, proc, out in zip(nodes, procs, outputs):
                assert proc.poll() is None, f"`{line}` ended: {''.join(out)[-2000:]}"
            assert time.monotonic() < deadline, "the policy never acted: " + " | ".join("".join(o)[-600:] for o in outputs)
            time.sleep(0.1)
        for line, proc, out in zip(nodes, procs, outputs):
            assert proc.poll() is None, f"`{line}` ended: {''.join(out)[-2000:]}"
    finally:
        for proc in procs:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGINT)
        for line, proc in zip(nodes, procs):
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                os.killpg(proc.pid, signal.SIGKILL)
                pytest.fail(f"`{line}` did not stop on Ctrl-C")


def test_the_readme_follows_the_rules_this_test_relies_on():
    blocks = readme_blocks()
    assert {lang for lang, _, _ in blocks} <= {"bash", "text"}
    assert sum(lang == "bash" for lang, _, _ in blocks) >= 5
    text = (ROOT / "README.md").read_text()
    assert "../" not in text and "shared/" not in text  # nothing outside the repository
    for target in re.findall(r"\]\(([^)#]+)\)", text):
        assert (ROOT / target).exists(), f"the README links to {target}, which is not in the repository"


#: the README's bash blocks, in order: each is one test (its own timeout, its own line in the report), all run
#: in one fresh copy because later blocks use what earlier ones made
BASH_BLOCKS = [(mark, body) for lang, mark, body in readme_blocks() if lang == "bash"]
_failed_blocks: list[int] = []


@pytest.mark.parametrize("index", range(len(BASH_BLOCKS)), ids=lambda i: f"block{i + 1}")
def test_each_bash_block_of_the_readme_runs_in_a_fresh_copy(fresh_copy, ros_domain, index):
    if _failed_blocks:
        pytest.fail(f"not run: README bash block {_failed_blocks[0] + 1} failed, and this one builds on what it makes")
    mark, body = BASH_BLOCKS[index]
    _failed_blocks.append(index)  # until it has passed
    env = _env(ros_domain)
    body = _substitute(body, fresh_copy)
    if "make venv" in body:  # the copy's bootstrap must agree with the repository's: nothing to rebuild
        probe = subprocess.run(["make", "venv"], cwd=fresh_copy, env=env, capture_output=True, text=True, timeout=120)
        assert probe.returncode == 0 and "up to date" in probe.stderr, probe.stderr[-2000:]
    if mark == "background":
        _run_background(body, fresh_copy, env)
    else:
        proc = subprocess.run(["bash", "-euo", "pipefail", "-c", body], cwd=fresh_copy, env=env, capture_output=True,
                              text=True, timeout=280)
        assert proc.returncode == 0, f"README block failed:\n{body}\n--- stdout\n{proc.stdout[-3000:]}\n--- stderr\n{proc.stderr[-3000:]}"
    _failed_blocks.remove(index)


def test_the_readme_blocks_leave_what_they_promise(fresh_copy):
    """(After every block above: a test file's tests run in order.)"""
    assert not _failed_blocks, "a README block failed"
    for produced in ("build/tour/my_calibration.json", "build/tour/recovered.mcap", "build/live/policy.mcap",
                     "build/policies/press_small/metadata.json", "build/live/joints.png", "build/live/front.gif",
                     "build/tour/assets/pi05_piper/piper/norm_stats.json",  # the openpi guide's exports
                     "build/tour/assets/pi05_piper_aloha/piper/fan_ros_layout.json"):
        assert (fresh_copy / produced).exists(), produced
    # the LeRobot guide: the dataset's meta/stats.json gives back the frozen file
    from fan_ros.core.stats_file import NormStats

    frozen = NormStats.load(fresh_copy / "build" / "tour" / "my_calibration.json")
    assert NormStats.load(fresh_copy / "build" / "tour" / "from_dataset.json").fingerprint == frozen.fingerprint


def test_every_command_shown_but_not_run_parses(fresh_copy):
    from fan_ros.cli.main import build_parser

    targets = set(re.findall(r"^([a-z][a-z-]*):", (ROOT / "Makefile").read_text(), re.M))
    checked = 0
    for lang, _, body in readme_blocks():
        if lang != "text":
            continue
        for line in body.replace("\\\n", " ").splitlines():
            command = line.split("  #")[0].strip()
            if command.startswith("fan_ros "):
                argv = shlex.split(PLACEHOLDER.sub("PLACEHOLDER", command))[1:]
                try:
                    build_parser().parse_args(argv)
                except SystemExit as exc:
                    pytest.fail(f"README command does not parse ({exc.code}): {command}")
                checked += 1
            elif command.startswith("make "):
                assert command.split()[1] in targets, command
                checked += 1
    assert checked >= 5
