"""`fan_ros stats verify FILE --against DIR`: exit 0 only when a training asset folder (openpi or LeRobot
layout) holds exactly the frozen statistics; otherwise non-zero, naming the differing dims."""

import json

from conftest import ROOT, run_fan_ros

SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"


def export(fmt, out, *extra):
    code, _, err = run_fan_ros("stats", "export", SAMPLE, "--format", fmt, "-o", out, *extra)
    assert code == 0, err


def test_openpi_assets_exported_from_the_file_verify_and_an_edited_dim_is_named(tmp_path):
    assets = tmp_path / "assets" / "piper"  # <assets_dir>/<asset_id>/norm_stats.json
    export("openpi", assets)
    code, out, err = run_fan_ros("stats", "verify", SAMPLE, "--against", assets)
    assert code == 0 and "holds exactly the frozen statistics" in out and "openpi format" in out, err
    data = json.loads((assets / "norm_stats.json").read_text())
    data["norm_stats"]["actions"]["q99"][8] += 1e-9  # right_joint2, a hair off
    data["norm_stats"]["state"]["mean"][6] = 0.0
    (assets / "norm_stats.json").write_text(json.dumps(data))
    code, out, _ = run_fan_ros("stats", "verify", SAMPLE, "--against", assets)
    assert code == 1 and "2 difference(s)" in out
    assert "actions.q99[right_joint2]" in out and "state.mean[left_gripper]" in out


def test_lerobot_meta_stats_and_layouts(tmp_path):
    dataset = tmp_path / "dataset"
    export("lerobot", dataset / "meta")
    code, out, err = run_fan_ros("stats", "verify", SAMPLE, "--against", dataset)  # finds meta/stats.json
    assert code == 0 and "lerobot format" in out, err
    # assets exported in the ALOHA layout hold what openpi's model sees of the calibration set, not FAN's numbers
    model_view = ("--calibration", ROOT / "bags" / "calibration" / "sample", "--action-horizon", "50")
    export("openpi", tmp_path / "aloha", "--layout", "aloha", *model_view)
    assert (tmp_path / "aloha" / "fan_ros_layout.json").is_file()
    code, out, _ = run_fan_ros("stats", "verify", SAMPLE, "--against", tmp_path / "aloha", "--layout", "aloha", *model_view)
    assert code == 0, out
    code, _, err = run_fan_ros("stats", "verify", SAMPLE, "--against", tmp_path / "aloha", "--layout", "aloha")
    assert code == 2 and "pass --calibration" in err
    code, out, _ = run_fan_ros("stats", "verify", SAMPLE, "--against", tmp_path / "aloha")
    assert code == 1 and "actions.q01[left_joint2]" in out and "actions.q99[right_gripper]" in out
    data = json.loads((dataset / "meta" / "stats.json").read_text())
    del data["action"]["q01"]
    (dataset / "meta" / "stats.json").write_text(json.dumps(data))
    code, out, _ = run_fan_ros("stats", "verify", SAMPLE, "--against", dataset)
    assert code == 1 and "action.q01: missing" in out
    code, _, err = run_fan_ros("stats", "verify", SAMPLE, "--against", tmp_path / "empty_nothing")
    assert code == 2 and "no such folder" in err


def test_a_lerobot_dataset_round_trip_and_the_rewrite_after_recording(tmp_path):
    """The README's LeRobot guide: the export copied into a dataset's meta/, verified and imported from the dataset
    folder (its meta/stats.json) with the same fingerprint; after LeRobot's writer re-aggregated the file on
    save_episode (fan_ros_q99 gone, the quantiles an envelope), verify names why and import says what differs."""
    from fan_ros.core.stats_file import NormStats

    export("lerobot", tmp_path / "export")
    dataset = tmp_path / "dataset"
    (dataset / "meta").mkdir(parents=True)
    (dataset / "meta" / "stats.json").write_text((tmp_path / "export" / "stats.json").read_text())
    code, out, err = run_fan_ros("stats", "verify", SAMPLE, "--against", dataset)
    assert code == 0 and "holds exactly" in out, err
    code, out, err = run_fan_ros("stats", "import", dataset, "-o", tmp_path / "back.json")
    assert code == 0 and "meta/stats.json" in out and "note:" not in out, err
    assert NormStats.load(tmp_path / "back.json").fingerprint == NormStats.load(SAMPLE).fingerprint

    data = json.loads((dataset / "meta" / "stats.json").read_text())
    for entry in data.values():  # what aggregate_stats keeps of it after one more episode
        del entry["fan_ros_q99"]
        entry["q99"] = [v + 0.01 for v in entry["q99"]]
        entry["count"] = [entry["count"][0] + 100]
    (dataset / "meta" / "stats.json").write_text(json.dumps(data))
    code, out, _ = run_fan_ros("stats", "verify", SAMPLE, "--against", dataset)
    assert code == 1 and "action.fan_ros_q99: missing (LeRobot's dataset writer drops it" in out
    assert "action.q99[left_joint1]" in out
    code, out, err = run_fan_ros("stats", "import", dataset, "-o", tmp_path / "lerobots.json", "--protocol", "dataset")
    assert code == 0, err
    assert out.count("note: ") == 2 and "LeRobot's own q01/q99 (no fan_ros_q99" in out and "differ by up to" in out
    # a folder with none (or two) of the files is refused naming what it looked for
    code, _, err = run_fan_ros("stats", "import", tmp_path / "export", "--format", "openpi", "-o", tmp_path / "x.json")
    assert code == 2 and "norm_stats.json (openpi)" in err and "in openpi format" in err
