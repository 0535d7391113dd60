"""fan_ros.core.interop in-process: openpi's norm_stats.json both ways, `compare_assets` line by line, and the
refusals of malformed peer files naming the file, key and field (what the mutation run over interop.py found
tested only through `fan_ros` subprocesses, or not at all: bench/results/mutants.md)."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from conftest import ROOT
from fan_ros.core.errors import DimensionError, StatsFileError
from fan_ros.core.interop import (LEROBOT_FAN_Q99, compare_assets, from_lerobot, from_openpi, lerobot_q99, to_lerobot,
                                  to_openpi)
from fan_ros.core.stats_file import NormStats

SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"


@pytest.fixture(scope="module")
def stats() -> NormStats:
    return NormStats.load(SAMPLE)


def test_openpi_export_is_openpi_s_layout_with_fan_s_numbers(stats):
    data = json.loads(json.dumps(to_openpi(stats)))  # as a file holds it
    assert list(data) == ["norm_stats"] and sorted(data["norm_stats"]) == ["actions", "state"]
    for peer, key in (("actions", stats.action), ("state", stats.state)):
        assert sorted(data["norm_stats"][peer]) == ["mean", "q01", "q99", "std"]
        for field in ("mean", "std", "q01", "q99"):
            assert data["norm_stats"][peer][field] == getattr(key, field).tolist()


def test_openpi_import_keeps_the_coordinates_and_says_what_openpi_lacks(stats):
    back = from_openpi(json.loads(json.dumps(to_openpi(stats))), stats.action.names, "assets/norm_stats.json", "FAN")
    for ours, theirs in ((stats.action, back.action), (stats.state, back.state)):
        for field in ("q01", "q99", "mean", "std"):
            np.testing.assert_array_equal(getattr(theirs, field), getattr(ours, field))
        np.testing.assert_array_equal(theirs.min, ours.q01)  # no min/max in openpi: q01/q99 stand in, said so
        np.testing.assert_array_equal(theirs.max, ours.q99)
        assert theirs.count == 0 and theirs.names == ours.names
    assert back.protocol == "FAN" and back.eps == stats.eps
    assert back.provenance == {"imported_from": "openpi", "source": "assets/norm_stats.json",
                               "note": "openpi stores no min/max/count: set to q01/q99 and 0"}
    # the same normalized values: the coordinate system is the same
    x = np.linspace(-0.5, 0.5, 14)
    np.testing.assert_array_equal(back.normalizer("action", warn=False).normalize(x),
                                  stats.normalizer("action", warn=False).normalize(x))


def test_openpi_import_takes_names_per_key(stats):
    names = {"action": stats.action.names, "state": tuple(f"s{i}" for i in range(14))}
    back = from_openpi(to_openpi(stats), names, "f.json")
    assert back.state.names == names["state"] and back.action.names == stats.action.names


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.pop("norm_stats"), r"^f\.json: not an openpi norm_stats\.json \(no 'norm_stats' object\)$"),
    (lambda d: d["norm_stats"].pop("actions"), r"^f\.json: norm_stats\.actions is missing$"),
    (lambda d: d["norm_stats"].__setitem__("state", [1, 2]), r"^f\.json: norm_stats\.state must be an object, not list$"),
    (lambda d: d["norm_stats"]["state"].pop("std"), r"^f\.json: norm_stats\.state: 'std' is missing$"),
    (lambda d: d["norm_stats"]["actions"].__setitem__("q01", "0.1"), r"^f\.json: norm_stats\.actions\.q01: must be a list of numbers$"),
    (lambda d: d["norm_stats"]["actions"].__setitem__("q01", [True] * 14), r"^f\.json: norm_stats\.actions\.q01: must be a list of numbers$"),
    (lambda d: d["norm_stats"]["actions"].__setitem__("q01", [[0.0], [0.0, 1.0]] + [0.0] * 12), r"must be a list of numbers$"),
    (lambda d: d["norm_stats"]["actions"]["mean"].pop(), r"^f\.json: norm_stats\.actions\.mean: 13 values, but the embodiment has 14 dimensions$"),
    (lambda d: d["norm_stats"]["state"].__setitem__("std", [-1.0] * 14), r"^f\.json: norm_stats\.state: "),
])
def test_a_malformed_openpi_file_is_refused_naming_file_key_and_field(stats, edit, message):
    data = copy.deepcopy(to_openpi(stats))
    edit(data)
    with pytest.raises((StatsFileError, DimensionError), match=message):
        from_openpi(data, stats.action.names, "f.json")


def test_a_nested_list_of_the_right_size_is_read_flat(stats):
    data = copy.deepcopy(to_openpi(stats))
    data["norm_stats"]["actions"]["mean"] = [data["norm_stats"]["actions"]["mean"]]  # [[14 numbers]]
    back = from_openpi(data, stats.action.names, "f.json")
    np.testing.assert_array_equal(back.action.mean, stats.action.mean)


def test_compare_assets_is_silent_on_an_export_and_names_every_difference(stats):
    assert compare_assets(stats, json.loads(json.dumps(to_openpi(stats))), "openpi") == []
    assert compare_assets(stats, json.loads(json.dumps(to_lerobot(stats))), "lerobot") == []
    edited = copy.deepcopy(to_openpi(stats))
    edited["norm_stats"]["actions"]["q99"][3] += 1e-9
    edited["norm_stats"]["state"]["std"] = edited["norm_stats"]["state"]["std"][:13]
    edited["norm_stats"]["state"]["mean"] = ["x"] * 14
    del edited["norm_stats"]["state"]["q01"]
    lines = compare_assets(stats, edited, "openpi")
    n3 = stats.action.names[3]
    assert lines == [  # in the file's order: state, then actions
        "state.mean: not numbers",
        "state.std: 13 values, expected 14",
        "state.q01: missing",
        f"actions.q99[{n3}]: {stats.action.q99[3] + 1e-9!r} in the assets, {float(stats.action.q99[3])!r} expected",
    ]
    assert compare_assets(stats, {"norm_stats": {"state": to_openpi(stats)["norm_stats"]["state"]}}, "openpi") == ["actions: missing"]
    assert compare_assets(stats, [], "openpi") == ["not an openpi norm_stats.json (no 'norm_stats' object)"]
    assert compare_assets(stats, [], "lerobot") == ["not a LeRobot stats.json (expected an object)"]
    rewritten = copy.deepcopy(to_lerobot(stats))
    del rewritten["action"][LEROBOT_FAN_Q99]
    rewritten["observation.state"]["count"] = [1]  # bookkeeping, not a coordinate: never a difference
    assert compare_assets(stats, rewritten, "lerobot") == [
        "action.fan_ros_q99: missing (LeRobot's dataset writer drops it when it rewrites meta/stats.json on "
        "save_episode: export again after recording)"]


@pytest.mark.parametrize("count, ok", [([5], 5), (7, 7), ([0], 0), ([], None), ([1, 2], None), (-1, None), (True, None),
                                       (2**63, None), (2**63 - 1, 2**63 - 1), ("3", None), (1.0, None)])
def test_lerobot_counts_are_sample_counts(stats, count, ok):
    data = copy.deepcopy(to_lerobot(stats))
    data["action"]["count"] = count
    if ok is None:
        with pytest.raises(StatsFileError, match=r"^s\.json: action\.count: must be a sample count \(an integer >= 0, "
                                                 r"or a list of one\), not "):
            from_lerobot(data, stats.action.names, "s.json")
    else:
        assert from_lerobot(data, stats.action.names, "s.json").action.count == ok


def test_a_lerobot_file_without_counts_imports_with_count_zero(stats):
    data = copy.deepcopy(to_lerobot(stats))
    del data["action"]["count"]
    assert from_lerobot(data, stats.action.names, "s.json").action.count == 0


def test_lerobot_import_names_file_key_and_field(stats):
    data = copy.deepcopy(to_lerobot(stats))
    for field in ("mean", "std", "min", "max", "q01", "q99", LEROBOT_FAN_Q99):
        broken = copy.deepcopy(data)
        del broken["observation.state"][field]
        if field == LEROBOT_FAN_Q99:  # without it the file is LeRobot's own numbers: imported, and the difference said
            assert "differs_from_lerobot" in from_lerobot(broken, stats.action.names, "s.json").provenance
            continue
        with pytest.raises(StatsFileError, match=rf"^s\.json: observation\.state: '{field}' is missing$"):
            from_lerobot(broken, stats.action.names, "s.json")
    edited = copy.deepcopy(data)
    edited["action"][LEROBOT_FAN_Q99][2] += 1e-3
    with pytest.raises(StatsFileError, match=rf"^s\.json: action\.q99: differs from what fan_ros exports for its q01 and "
                                             rf"fan_ros_q99 in \['{stats.action.names[2]}'\] \(edited after export\?\)"):
        from_lerobot(edited, stats.action.names, "s.json")
    with pytest.raises(StatsFileError, match=r"^s\.json: not a LeRobot stats\.json \(expected an object\)$"):
        from_lerobot([], stats.action.names, "s.json")
    with pytest.raises(StatsFileError, match=r"^s\.json: action is missing$"):
        from_lerobot({"observation.state": data["observation.state"]}, stats.action.names, "s.json")


def test_a_lerobot_export_comes_back_exactly_and_says_from_where(stats):
    back = from_lerobot(json.loads(json.dumps(to_lerobot(stats))), stats.action.names, "meta/stats.json")
    assert back.fingerprint == stats.fingerprint
    assert back.provenance == {"imported_from": "lerobot", "source": "meta/stats.json",
                               "q99_restored_from": ["observation.state.fan_ros_q99", "action.fan_ros_q99"]}


def test_lerobot_s_own_numbers_come_with_the_difference_named(stats):
    data = copy.deepcopy(to_lerobot(stats))
    for entry in data.values():
        del entry[LEROBOT_FAN_Q99]
    entry = data["action"]
    entry["q01"][0] = entry["q99"][0] = 0.25  # a constant dim
    entry["min"][0] = entry["max"][0] = entry["mean"][0] = 0.25
    entry["std"][0] = 0.0
    notes = from_lerobot(data, stats.action.names, "s.json").provenance["differs_from_lerobot"]
    width = np.asarray(entry["q99"]) - np.asarray(entry["q01"])
    varying = width > 0
    worst = int(np.argmax(np.where(varying, 1e-6 / (width + 1e-6), -1.0)))
    assert notes["action"] == (
        "action: LeRobot's own q01/q99 (no fan_ros_q99: not a fan_ros export, or rewritten by LeRobot); FAN "
        f"normalizes with q99 - q01 + 1e-06, LeRobot with q99 - q01, so values LeRobot maps into [-1, 1] differ by up "
        f"to {2e-6 / (width[worst] + 1e-6):.3g} here ({stats.action.names[worst]}); constant dims "
        f"['{stats.action.names[0]}']: LeRobot divides by its eps 1e-8 there, 100x FAN's scale")
    assert notes["state"].startswith("observation.state: LeRobot's own q01/q99")
    all_constant = copy.deepcopy(data)
    s = all_constant["observation.state"]
    s["q99"] = list(s["q01"])
    s["max"] = s["min"] = s["mean"] = list(s["q01"])
    s["std"] = [0.0] * 14
    note = from_lerobot(all_constant, stats.action.names, "s.json").provenance["differs_from_lerobot"]["state"]
    assert "differ by up to" not in note and note.endswith("100x FAN's scale")


def test_lerobot_q99_makes_lerobot_s_denominator_fan_s():
    q01 = np.array([0.0, -1.0, 1.2, -2.5])
    q99 = np.array([0.5, 1.0, 1.2, -2.5 + 3e-7])
    written = lerobot_q99(q01, q99, 1e-6)
    fan = q99 - q01 + 1e-6
    achieved = written - q01
    assert np.all(np.abs(achieved - fan) <= np.abs((q01 + fan) - q01 - fan))  # never worse than the plain sum
    np.testing.assert_array_equal(achieved[:2], fan[:2])  # exact where a float gives it


def test_compare_assets_goes_on_after_a_missing_key_or_field_and_names_each_key_s_own_dims(stats):
    from fan_ros.core.statistics import KeyStats

    renamed = NormStats(stats.action, KeyStats(tuple(f"s{i}" for i in range(14)), *(getattr(stats.state, f) for f in
                        ("q01", "q99", "mean", "std", "min", "max")), stats.state.count), "FAN")
    data = copy.deepcopy(to_openpi(renamed))
    del data["norm_stats"]["state"]
    data["norm_stats"]["actions"]["mean"][0] += 1.0
    assert [line.split(":")[0] for line in compare_assets(renamed, data, "openpi")] == ["state", "actions.mean[left_joint1]"]
    data = copy.deepcopy(to_openpi(renamed))
    del data["norm_stats"]["state"]["mean"]
    data["norm_stats"]["state"]["q99"][2] += 1.0  # after the missing field, in the same key: still found
    assert [line.split(":")[0] for line in compare_assets(renamed, data, "openpi")] == ["state.mean", "state.q99[s2]"]


def test_lerobot_import_takes_names_per_key_and_names_meaningless_statistics(stats):
    names = {"action": stats.action.names, "state": tuple(f"s{i}" for i in range(14))}
    back = from_lerobot(to_lerobot(stats), names, "s.json")
    assert back.state.names == names["state"] and back.action.names == stats.action.names
    data = copy.deepcopy(to_lerobot(stats))
    data["action"]["std"][1] = -1.0
    with pytest.raises(StatsFileError, match=r"^s\.json: action: "):
        from_lerobot(data, stats.action.names, "s.json")
    data = copy.deepcopy(to_lerobot(stats))
    data["action"][LEROBOT_FAN_Q99] = data["action"][LEROBOT_FAN_Q99][:13]
    with pytest.raises(DimensionError, match=r"^s\.json: action\.fan_ros_q99: 13 values"):
        from_lerobot(data, stats.action.names, "s.json")
    data = copy.deepcopy(to_openpi(stats))
    del data["norm_stats"]["actions"]["q99"]
    with pytest.raises(StatsFileError, match=r"^s\.json: norm_stats\.actions: 'q99' is missing$"):
        from_openpi(data, stats.action.names, "s.json")


def test_the_note_on_lerobot_s_own_numbers_is_exact_for_a_narrow_dimension(stats):
    data = copy.deepcopy(to_lerobot(stats))
    for entry in data.values():
        del entry[LEROBOT_FAN_Q99]
    entry = data["action"]
    entry["q99"][5] = entry["q01"][5] + 2e-6  # eps is half this dimension's width
    entry["max"][5] = max(entry["max"][5], entry["q99"][5])
    note = from_lerobot(data, stats.action.names, "s.json").provenance["differs_from_lerobot"]["action"]
    width = entry["q99"][5] - entry["q01"][5]
    assert f"differ by up to {2e-6 / (width + 1e-6):.3g} here ({stats.action.names[5]})" in note
