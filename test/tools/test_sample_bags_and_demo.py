"""The committed sample bags, the frozen sample statistics and the demo agree with the code that makes them."""

import copy
import dataclasses
import hashlib
import re
import json
import subprocess
import sys

import numpy as np

from conftest import ROOT, run_fan_ros
from fan_ros.bagio.dataset import compute_bag_stats, load_episodes
from fan_ros.bagio.reader import bag_info
from fan_ros.core.stats_file import NormStats


def digest(folder):
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*.mcap"))}


#: How far a number of a regenerated sample bag may lie from the committed one (rad, m, and the same for the
#: few other floats). The generator's numbers come out of numpy's elementwise math (the min-jerk polynomial's
#: powers), which takes other code paths with and without AVX-512 and then differs in the last bits: measured
#: at most 1.4e-14 between the committed bags (an AVX-512 machine) and an AVX2 AMD EPYC. 1e-9 is 5 orders of
#: magnitude above that and as far below any change of what the generator makes (its inputs are given to 0.01,
#: a seed moves poses by up to 0.05 rad, one control step of motion is ~1e-2 rad).
VALUE_TOLERANCE = 1e-9


def _differences(a, b, where: str) -> list[str]:
    """Where two decoded messages differ: floats by more than VALUE_TOLERANCE, anything else at all."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        if type(a) is not type(b):
            return [f"{where}: {type(a).__name__} != {type(b).__name__}"]
        return [d for f in dataclasses.fields(a) for d in _differences(getattr(a, f.name), getattr(b, f.name),
                                                                         f"{where}.{f.name}")]
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        if a.shape != b.shape or a.dtype != b.dtype:
            return [f"{where}: {a.dtype}{a.shape} != {b.dtype}{b.shape}"]
        if a.dtype.kind == "f":
            gap = float(np.max(np.abs(a - b), initial=0.0))
            return [] if gap <= VALUE_TOLERANCE else [f"{where}: differs by {gap:.3g}"]
        return [] if np.array_equal(a, b) else [f"{where}: {a} != {b}"]
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        if len(a) != len(b):
            return [f"{where}: {len(a)} != {len(b)} elements"]
        return [d for i, (x, y) in enumerate(zip(a, b)) for d in _differences(x, y, f"{where}[{i}]")]
    if isinstance(a, float) and isinstance(b, float):
        return [] if abs(a - b) <= VALUE_TOLERANCE else [f"{where}: {a!r} != {b!r}"]
    return [] if type(a) is type(b) and a == b else [f"{where}: {a!r} != {b!r}"]


def bag_differences(committed, regenerated) -> list[str]:
    """What differs between two folders of bags, read with fan_ros.bagio: the same files, metadata, topics with
    their types and counts, and message by message the same topic, type, log time and decoded fields (stamps,
    names, lengths exactly; floats within VALUE_TOLERANCE). A message with the same bytes is the same message."""
    from fan_ros.bagio.reader import decode, read_messages

    names = sorted(digest(committed)), sorted(digest(regenerated))
    if names[0] != names[1]:
        return [f"bag files {names[0]} != {names[1]}"]
    out = []
    for name in names[0]:
        a, b = committed / name, regenerated / name
        info_a, info_b = bag_info(a), bag_info(b)
        if info_a.metadata != info_b.metadata:
            out.append(f"{name}: metadata {info_a.metadata} != {info_b.metadata}")
        if info_a.topics != info_b.topics or (info_a.start_ns, info_a.end_ns) != (info_b.start_ns, info_b.end_ns):
            out.append(f"{name}: topics {info_a.topics} != {info_b.topics}")
            continue
        for i, (x, y) in enumerate(zip(read_messages(a), read_messages(b), strict=True)):
            if (x.topic, x.typename, x.log_time_ns) != (y.topic, y.typename, y.log_time_ns):
                out.append(f"{name} message {i}: {(x.topic, x.typename, x.log_time_ns)} != {(y.topic, y.typename, y.log_time_ns)}")
            elif x.data != y.data:
                out.extend(f"{name} message {i} ({x.topic} at {x.log_time_ns} ns){d}"
                           for d in _differences(decode(x), decode(y), ""))
            if len(out) > 20:
                return out
    return out


def test_sample_bags_are_deterministic_and_match_the_committed_ones(sample_bags, tmp_path):
    again = tmp_path / "again"
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "make_sample_bags.py"), "-o", str(again)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert digest(again) == digest(sample_bags)  # on one machine: the same bytes
    # across machines: the same messages, their numbers within VALUE_TOLERANCE (see there)
    stale = bag_differences(ROOT / "bags", sample_bags)
    assert not stale, "bags/ is stale: run `make bags` and commit\n" + "\n".join(stale)


def test_the_bag_comparison_tells_a_changed_value_from_float_noise(tmp_path):
    """The comparison above is no blank cheque: a number off by 1e-6, or a stamp off by 1 ns, is reported; one
    off by 1e-12 is not."""
    from fan_ros.bagio.reader import decode, read_messages
    from fan_ros.bagio.writer import BagWriter

    source = ROOT / "bags" / "calibration" / "sample" / "trajectory_00.mcap"
    messages = [(m.topic, decode(m), m.log_time_ns) for m in read_messages(source)]

    def rewrite(folder, change):
        path = folder / "calibration" / "sample" / "trajectory_00.mcap"
        path.parent.mkdir(parents=True)
        with BagWriter(path, metadata=bag_info(source).metadata.get("fan_ros", {})) as writer:
            for i, (topic, msg, t) in enumerate(messages):
                writer.write(topic, change(copy.deepcopy(msg)) if i == 500 and topic == "teleop/action" else msg, t)
        return folder

    def nudged(by):
        def change(msg):
            msg.values[3] += by
            return msg
        return change

    base = rewrite(tmp_path / "base", lambda m: m)
    assert messages[500][0] == "teleop/action"
    close = rewrite(tmp_path / "close", nudged(1e-12))  # ~70x what two CPUs were measured to differ by
    assert digest(close) != digest(base) and bag_differences(base, close) == []
    off = bag_differences(base, rewrite(tmp_path / "off", nudged(1e-6)))
    assert len(off) == 1 and "message 500 (teleop/action" in off[0] and ".values: differs by 1e-06" in off[0], off

    def later(msg):
        msg.header.stamp.nanosec += 1
        return msg

    late = bag_differences(base, rewrite(tmp_path / "late", later))
    assert len(late) == 1 and ".header.stamp.nanosec:" in late[0], late


def test_committed_sample_stats_are_q_of_the_sample_calibration_set(embodiment):
    frozen = NormStats.load(ROOT / "config" / "stats" / "sample_calibration.json")
    recomputed = compute_bag_stats([ROOT / "bags" / "calibration" / "sample"], embodiment)
    assert recomputed.protocol == frozen.protocol == "FAN"
    assert recomputed.fingerprint == frozen.fingerprint
    assert [b["sha256"] for b in recomputed.provenance["bags"]] == [b["sha256"] for b in frozen.provenance["bags"]]


def test_tasks_differ_in_motion_ranges_and_single_arm_tasks_keep_the_left_arm_still(embodiment):
    widths = {}
    for task in ("press_button", "stack_bowls", "push_box", "place_cola"):
        path = ROOT / "bags" / "tasks" / f"{task}.mcap"
        assert bag_info(path).kind == "demonstrations"
        episodes = load_episodes(path, embodiment)
        assert len(episodes) == 10
        actions = np.concatenate([e.actions for e in episodes])
        if task != "place_cola":
            assert np.all(actions[:, :7] == 0.0)
        widths[task] = np.quantile(actions, 0.99, axis=0) - np.quantile(actions, 0.01, axis=0)
    right_joints = slice(7, 13)
    # press_button is narrow where push_box is wide (joint1), the kind of difference the protocols react to
    assert widths["push_box"][7] > 4 * widths["press_button"][7]
    assert np.all(widths["press_button"][right_joints] < widths["stack_bowls"][right_joints])


def test_streaming_selection_gives_the_same_file_as_in_memory(tmp_path):
    small = tmp_path / "bounded.json"
    code, out, err = run_fan_ros("stats", "compute", ROOT / "bags" / "calibration" / "sample", "-o", small,
                                 "--max-memory-mb", "0.01")
    assert code == 0, err
    frozen = NormStats.load(ROOT / "config" / "stats" / "sample_calibration.json")
    assert NormStats.load(small).fingerprint == frozen.fingerprint


def test_demo_runs_the_offline_path(tmp_path):
    out = tmp_path / "demo"
    proc = subprocess.run([sys.executable, "-m", "fan_ros.cli.main", "demo", "--offline", "-o", str(out)], capture_output=True, text=True,
                          timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "identical after openpi and LeRobot round trips" in proc.stdout
    fingerprints = {json.loads(p.read_text())["fingerprint"] for p in (out / "stats").glob("*.json")}
    assert len(fingerprints) == 1
    assert (out / "protocols" / "intervals.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "openpi" / "norm_stats.json").is_file() and (out / "lerobot" / "stats.json").is_file()


def test_bag_info_describes_a_recording(fan_ros_cli):
    code, out, err = fan_ros_cli("bag", "info", ROOT / "bags" / "tasks" / "place_cola.mcap")
    assert code == 0, err
    assert "kind      demonstrations" in out
    assert "teleop/action" in out and "fan_ros_msgs/msg/HybridAction" in out
    assert re.search(r"^teleop/action\s+1000\s+fan_ros_msgs/msg/HybridAction", out, re.M)
    assert re.search(r"^left/joint_states_single\s+3305\s+sensor_msgs/msg/JointState", out, re.M)


def test_episodes_at_actions_pair_each_action_with_its_state(embodiment):
    path = ROOT / "bags" / "tasks" / "press_button.mcap"
    every = load_episodes(path, embodiment)
    paired = load_episodes(path, embodiment, at_actions=True)
    assert len(paired) == len(every) == 10
    for a, b in zip(every, paired):
        np.testing.assert_array_equal(a.actions, b.actions)
        assert len(b.states) == len(b.actions) < len(a.states)
        # each paired state is one of the recorded states of that episode
        assert all((a.states == row).all(axis=1).any() for row in b.states[:: max(1, len(b.states) // 10)])
