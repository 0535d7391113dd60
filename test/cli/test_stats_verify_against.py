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
    # assets exported in the ALOHA layout hold the frozen statistics in that layout, not in FAN's
    export("openpi", tmp_path / "aloha", "--layout", "aloha")
    assert (tmp_path / "aloha" / "fan_ros_layout.json").is_file()
    code, out, _ = run_fan_ros("stats", "verify", SAMPLE, "--against", tmp_path / "aloha", "--layout", "aloha")
    assert code == 0, out
    code, out, _ = run_fan_ros("stats", "verify", SAMPLE, "--against", tmp_path / "aloha")
    assert code == 1 and "actions.q01[left_joint2]" in out and "actions.q99[right_gripper]" in out
    data = json.loads((dataset / "meta" / "stats.json").read_text())
    del data["action"]["q01"]
    (dataset / "meta" / "stats.json").write_text(json.dumps(data))
    code, out, _ = run_fan_ros("stats", "verify", SAMPLE, "--against", dataset)
    assert code == 1 and "action.q01: missing" in out
    code, _, err = run_fan_ros("stats", "verify", SAMPLE, "--against", tmp_path / "empty_nothing")
    assert code == 2 and "no such folder" in err
