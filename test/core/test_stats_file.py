import json

import numpy as np
import pytest

from fan_ros.core import FingerprintMismatchError, MissingKeyError, NormStats, StatsFileError, compute_key_stats
from fan_ros.core.stats_file import FORMAT

NAMES = [f"left_joint{i}" for i in range(14)]


def make_stats(seed=0, protocol="FAN"):
    rng = np.random.default_rng(seed)
    action = compute_key_stats(rng.normal(size=(500, 14)), NAMES)
    state = compute_key_stats(rng.uniform(-1, 1, size=(800, 14)), NAMES)
    return NormStats(action, state, protocol, {"source": "calibration bags", "bags": [{"path": "a.mcap"}]})


def test_file_round_trip_keeps_every_number_and_the_fingerprint(tmp_path):
    stats = make_stats()
    path = stats.save(tmp_path / "cal.json")
    data = json.loads(path.read_text())
    assert data["format"] == FORMAT == "fan_ros/norm_stats@1"
    assert data["fingerprint"].startswith("sha256:") and len(data["fingerprint"]) == 7 + 64
    assert set(data["action"]) == {"names", "q01", "q99", "mean", "std", "min", "max", "count"}
    loaded = NormStats.load(path)
    assert loaded.fingerprint == stats.fingerprint
    for key in ("action", "state"):
        for field in ("q01", "q99", "mean", "std", "min", "max"):
            np.testing.assert_array_equal(getattr(loaded.key(key), field), getattr(stats.key(key), field))
    assert loaded.provenance == stats.provenance


def test_fingerprint_covers_names_quantiles_and_eps_only():
    a = make_stats(0)
    b = NormStats(a.action, a.state, "other-label", {"different": "provenance"})
    assert a.fingerprint == b.fingerprint  # provenance and label do not define the coordinates
    shifted = a.action.with_quantiles(a.action.q01, a.action.q99 + 1e-12)
    assert NormStats(shifted, a.state, "FAN").fingerprint != a.fingerprint
    assert NormStats(a.action, a.state, "FAN", eps=1e-5).fingerprint != a.fingerprint
    swapped = NormStats(a.state, a.action, "FAN")
    assert swapped.fingerprint != a.fingerprint


def test_edited_numbers_are_refused(tmp_path):
    path = make_stats().save(tmp_path / "cal.json")
    data = json.loads(path.read_text())
    data["action"]["q99"][3] += 0.001
    path.write_text(json.dumps(data))
    with pytest.raises(StatsFileError, match="edited after freezing"):
        NormStats.load(path)


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda d: d.update(format="openpi"), "unknown format"),
        (lambda d: d["state"].pop("q01"), "'state.q01' is missing"),
        (lambda d: d.pop("eps"), "'eps' is missing"),
        (lambda d: d["action"]["q01"].pop(), "expected shape"),
        (lambda d: d["action"].update(q01=["x"] * 14), "list of numbers"),
        (lambda d: d["action"].update(count=1.5), "integer"),
    ],
)
def test_malformed_files_name_the_problem(tmp_path, mutate, message):
    data = make_stats().to_json()
    mutate(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(StatsFileError, match=message) as info:
        NormStats.load(path)
    assert str(path) in str(info.value)


def test_not_json_and_missing_file(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text("{not json")
    with pytest.raises(StatsFileError, match="not valid JSON"):
        NormStats.load(path)
    with pytest.raises(StatsFileError, match="no such statistics file"):
        NormStats.load(tmp_path / "absent.json")


def test_frozen_files_are_never_overwritten(tmp_path):
    path = make_stats(0).save(tmp_path / "cal.json")
    before = path.read_bytes()
    with pytest.raises(StatsFileError, match="never overwritten"):
        make_stats(1).save(path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cal.json"]  # no temp file left behind


def test_require_fingerprint_guards_against_mixing():
    stats = make_stats(0)
    stats.require_fingerprint(stats.fingerprint, "checkpoint")
    with pytest.raises(FingerprintMismatchError, match="checkpoint"):
        stats.require_fingerprint(make_stats(1).fingerprint, "checkpoint")


def test_the_content_hash_covers_every_member_and_survives_reformatting(tmp_path):
    """Finding 4 of issue 11: mean, std, min, max, count and provenance were covered by nothing."""
    from fan_ros.core.stats_file import content_hash_of

    stats = make_stats()
    path = stats.save(tmp_path / "cal.json")
    data = json.loads(path.read_text())
    assert data["content_hash"] == content_hash_of(data) == stats.content_hash
    assert NormStats.load(path).loaded_content_hash == data["content_hash"]
    (tmp_path / "flat.json").write_text(json.dumps(data, separators=(",", ":"), sort_keys=True))
    assert NormStats.load(tmp_path / "flat.json").fingerprint == stats.fingerprint  # formatting is not content
    for edit in (lambda d: d["state"]["mean"].__setitem__(0, 0.25), lambda d: d["action"].update(count=7),
                 lambda d: d["state"]["max"].__setitem__(2, 99.0), lambda d: d["provenance"]["bags"][0].update(path="b.mcap")):
        edited = json.loads(path.read_text())
        edit(edited)
        (tmp_path / "edited.json").write_text(json.dumps(edited))
        with pytest.raises(StatsFileError, match="content hash .* does not match the file's contents") as info:
            NormStats.load(tmp_path / "edited.json")
        assert str(tmp_path / "edited.json") in str(info.value)


def test_files_from_before_content_hashes_still_load_with_the_same_fingerprint(tmp_path):
    from conftest import ROOT

    data = json.loads((ROOT / "config" / "stats" / "sample_calibration.json").read_text())
    data.pop("content_hash")
    (tmp_path / "old.json").write_text(json.dumps(data, indent=2))
    old = NormStats.load(tmp_path / "old.json")
    assert old.loaded_content_hash is None
    # the coordinate fingerprint's definition is unchanged: checkpoints, bags and exports made before still match
    assert old.fingerprint == data["fingerprint"] == "sha256:904f774be925b098d8b9985d6ff3c8846352ca060611268ea1bfd436757ed8e4"
    assert old.to_json()["content_hash"] == json.loads((ROOT / "config" / "stats" / "sample_calibration.json").read_text())["content_hash"]


# -- behaviour the mutation run (make mutants) found untested ---------------------------------------------------


def test_save_makes_missing_folders_and_names_a_file_in_the_way(tmp_path):
    stats = make_stats(0)
    path = stats.save(tmp_path / "config" / "stats" / "cal.json")
    assert NormStats.load(path).fingerprint == stats.fingerprint
    assert sorted(p.name for p in path.parent.iterdir()) == ["cal.json"]
    (tmp_path / "plain").write_text("a file, not a folder")
    with pytest.raises(StatsFileError) as info:
        stats.save(tmp_path / "plain" / "sub" / "cal.json")
    assert str(info.value) == f"{tmp_path / 'plain' / 'sub' / 'cal.json'}: cannot create it ({tmp_path / 'plain'} is a file, not a folder)"


def test_loads_reads_what_dumps_writes_and_names_its_source():
    stats = make_stats(0)
    back = NormStats.loads(stats.dumps(), "fan/norm_stats")
    assert back.fingerprint == stats.fingerprint and back.loaded_content_hash == stats.content_hash
    assert back.to_json() == stats.to_json()
    with pytest.raises(StatsFileError, match="^fan/norm_stats: "):
        NormStats.loads("{not json", "fan/norm_stats")
    with pytest.raises(StatsFileError, match="^<string>: "):
        NormStats.loads("[]")


def test_require_fingerprint_says_which_two_coordinate_systems_differ():
    stats = make_stats(0)
    other = make_stats(1).fingerprint
    for expected, shown in ((other, other), ("", "<none>")):
        with pytest.raises(FingerprintMismatchError) as info:
            stats.require_fingerprint(expected, "checkpoint")
        assert str(info.value) == (f"checkpoint was made under statistics {shown}, but these are {stats.fingerprint}: "
                                   "refusing to mix coordinate systems")


def test_from_json_errors_name_the_source_the_key_and_the_cause():
    doc = make_stats(0).to_json()
    cases = [
        ("a stats file must hold a JSON object", []),
        ("'provenance' must be an object", {**doc, "provenance": ["calibration bags"]}),
        ("'content_hash' must be 'sha256:' and 64 hex digits, not 'sha256:abc'", {**doc, "content_hash": "sha256:abc"}),
        ("'action.q01' must be a list of numbers", {**doc, "action": {**doc["action"], "q01": "0.1"}}),
        ("'state' must be an object", {**doc, "state": [1, 2]}),
        ("eps must be a positive number no larger than 0.001, got 0.5", {**doc, "eps": 0.5}),
    ]
    for cause, data in cases:
        with pytest.raises(StatsFileError) as info:
            NormStats.from_json(data, "cal.json")
        assert str(info.value).startswith(f"cal.json: {cause}"), str(info.value)
        assert str(info.value).count("cal.json") == 1  # named once, also where the check lies deeper
    with pytest.raises(StatsFileError, match="^<json>: a stats file must hold a JSON object$"):
        NormStats.from_json(None)
    with pytest.raises(MissingKeyError, match=r"stats key 'images' does not exist; keys are \('action', 'state'\)"):
        make_stats(0).key("images")


def test_a_file_with_its_own_eps_loads_with_that_eps(tmp_path):
    stats = make_stats(0)
    own = NormStats(stats.action, stats.state, "FAN", dict(stats.provenance), eps=1e-4)
    back = NormStats.load(own.save(tmp_path / "eps.json"))
    assert back.eps == 1e-4 and back.fingerprint == own.fingerprint != stats.fingerprint


def test_the_normalizer_of_a_file_uses_its_eps_and_reports_near_constant_dimensions():
    from fan_ros.core import DegenerateDimensionWarning

    stats = make_stats(0)
    q99 = stats.action.q99.copy()
    q99[2] = stats.action.q01[2]  # a constant dimension (a clamped arm)
    action = stats.action.with_quantiles(stats.action.q01, q99)
    own = NormStats(action, stats.state, "FAN", eps=1e-4)
    with pytest.warns(DegenerateDimensionWarning, match="left_joint2"):
        normalizer = own.normalizer("action")
    assert normalizer.eps == 1e-4
    np.testing.assert_array_equal(normalizer.q01, action.q01)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert own.normalizer("state").eps == 1e-4 and own.normalizer("action", warn=False).eps == 1e-4
