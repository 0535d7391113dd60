"""fan_ros.core.jsonio at its edges: the exact nesting and size limits, a key twice, errors that name the input,
and atomic writes (what the mutation run over it showed no test held: bench/results/mutants.md)."""

from __future__ import annotations

import json
import os

import pytest

from fan_ros.core.errors import FanError, StatsFileError
from fan_ros.core.jsonio import MAX_JSON_BYTES, MAX_JSON_DEPTH, parse_json, read_json, write_json_atomic, write_text_atomic


def nested(kind: str, depth: int) -> str:
    """`depth` levels of lists ("[[...]]") or objects ({"a": {"a": ...}}) around a 0."""
    if kind == "list":
        return "[" * depth + "0" + "]" * depth
    return '{"a": ' * depth + "0" + "}" * depth


@pytest.mark.parametrize("kind", ["list", "object"])
def test_nesting_up_to_the_limit_is_read_and_one_more_level_is_refused(kind):
    value = parse_json(nested(kind, MAX_JSON_DEPTH), "doc")
    for _ in range(MAX_JSON_DEPTH):
        value = value[0] if kind == "list" else value["a"]
    assert value == 0
    with pytest.raises(StatsFileError, match=rf"^doc: JSON nested too deeply \(more than {MAX_JSON_DEPTH} levels\)$"):
        parse_json(nested(kind, MAX_JSON_DEPTH + 1), "doc", StatsFileError)


def test_a_deep_branch_beside_shallow_ones_is_found():
    doc = '{"flat": [1, 2], "deep": ' + nested("list", MAX_JSON_DEPTH) + ', "more": {"x": [3]}}'
    with pytest.raises(StatsFileError, match="nested too deeply"):
        parse_json(doc, "doc", StatsFileError)
    assert parse_json('{"flat": [1, 2], "more": {"x": [3]}}', "doc") == {"flat": [1, 2], "more": {"x": [3]}}


def test_the_size_limit_is_inclusive():
    assert parse_json("[1]", "doc", max_bytes=3) == [1]
    with pytest.raises(StatsFileError, match=r"^doc: 4 bytes of JSON, more than the 3 accepted$"):
        parse_json("[10]", "doc", StatsFileError, max_bytes=3)


def test_a_key_twice_in_one_object_is_refused_with_the_key():
    with pytest.raises(StatsFileError, match=r"^doc: key 'q01' appears twice in one JSON object \(readers disagree on "
                                             r"which one counts\); refusing it$"):
        parse_json('{"q01": 1, "q99": 2, "q01": 3}', "doc", StatsFileError)
    assert parse_json('{"a": {"q01": 1}, "b": {"q01": 2}}', "doc") == {"a": {"q01": 1}, "b": {"q01": 2}}  # two objects


def test_malformed_json_names_the_input():
    with pytest.raises(StatsFileError, match=r"^doc: not valid JSON \(Expecting"):
        parse_json('{"a": ', "doc", StatsFileError)


def test_read_json_names_the_file_and_the_cause(tmp_path):
    good = tmp_path / "good.json"
    good.write_text('{"name": "café"}', encoding="utf-8")
    assert read_json(good) == {"name": "café"}
    with pytest.raises(FanError, match=rf"^{tmp_path}/absent.json: no such file$"):  # the default wording
        read_json(tmp_path / "absent.json")
    with pytest.raises(StatsFileError, match=rf"^{tmp_path}/absent.json: no stats here$"):
        read_json(tmp_path / "absent.json", StatsFileError, missing="no stats here")
    with pytest.raises(StatsFileError, match="not a regular file"):
        read_json(tmp_path, StatsFileError)
    bad_bytes = tmp_path / "latin1.json"
    bad_bytes.write_bytes(b'{"name": "caf\xe9"}')
    with pytest.raises(StatsFileError, match=rf"^{bad_bytes}: cannot read \("):
        read_json(bad_bytes, StatsFileError)
    broken = tmp_path / "broken.json"
    broken.write_text("[1, 2")
    with pytest.raises(StatsFileError, match=rf"^{broken}: not valid JSON"):
        read_json(broken, StatsFileError)


def test_read_json_s_size_limit_is_inclusive_and_checked_before_reading(tmp_path):
    at_limit, over = tmp_path / "at.json", tmp_path / "over.json"
    with open(at_limit, "wb") as f:  # a number padded with spaces to exactly the limit: read and parsed
        f.write(b"7" + b" " * (MAX_JSON_BYTES - 1))
    assert read_json(at_limit) == 7
    with open(over, "wb") as f:
        f.truncate(MAX_JSON_BYTES + 1)  # sparse: refused on its size alone
    with pytest.raises(StatsFileError, match=rf"^{over}: {MAX_JSON_BYTES + 1} bytes, more than the {MAX_JSON_BYTES} accepted"):
        read_json(over, StatsFileError)


def test_atomic_writes_replace_the_file_and_leave_nothing_beside_it(tmp_path):
    path = tmp_path / "results.json"
    path.write_text("old")
    assert write_json_atomic(path, {"a": [1, 2]}) == path
    assert path.read_text() == json.dumps({"a": [1, 2]}, indent=1) + "\n" and read_json(path) == {"a": [1, 2]}
    assert write_text_atomic(tmp_path / "note.txt", "é\n") == tmp_path / "note.txt"
    assert (tmp_path / "note.txt").read_bytes() == "é\n".encode("utf-8")
    assert sorted(os.listdir(tmp_path)) == ["note.txt", "results.json"]  # no .partial left


def test_bytes_that_are_not_utf8_and_a_path_through_a_file_are_named_errors(tmp_path):
    with pytest.raises(StatsFileError, match=r"^doc: not valid JSON \("):
        parse_json(b'{"a": "\xff"}', "doc", StatsFileError)
    (tmp_path / "a_file").write_text("{}")
    inside = tmp_path / "a_file" / "x.json"  # a path through a file: neither missing nor readable
    with pytest.raises(StatsFileError, match=rf"^{inside}: cannot read \(.*Not a directory"):
        read_json(inside, StatsFileError)
