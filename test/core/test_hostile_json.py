"""JSON inputs that used to hang or crash a reader: FIFOs and devices posing as stats files, files too large,
and documents nested deeper than the parser's recursion limit. Each is one clear error naming the file."""

import os

import pytest

from conftest import run_fan_ros
from fan_ros.core.errors import StatsFileError
from fan_ros.core.jsonio import MAX_JSON_BYTES, parse_json, read_json
from fan_ros.core.stats_file import NormStats


def test_a_fifo_or_a_device_is_refused_without_reading(tmp_path):
    fifo = tmp_path / "stats.json"
    os.mkfifo(fifo)  # reading it would block forever: no writer ever comes
    with pytest.raises(StatsFileError, match="not a regular file"):
        NormStats.load(fifo)
    zero = tmp_path / "zero.json"
    zero.symlink_to("/dev/zero")  # reading it would fill memory
    with pytest.raises(StatsFileError, match="not a regular file"):
        NormStats.load(zero)
    code, _, err = run_fan_ros("stats", "verify", fifo, timeout=30)
    assert code != 0 and "not a regular file" in err and "Traceback" not in err


def test_deep_nesting_and_size_are_errors_not_crashes(tmp_path):
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000 + "]" * 100_000)
    with pytest.raises(StatsFileError, match="nested too deeply"):
        NormStats.load(deep)
    code, _, err = run_fan_ros("stats", "verify", deep, timeout=30)
    assert code != 0 and "nested too deeply" in err and "Traceback" not in err
    with pytest.raises(StatsFileError, match="more than the 10 accepted"):
        parse_json('{"a": [1, 2, 3]}', "msg", StatsFileError, max_bytes=10)
    big = tmp_path / "big.json"
    with open(big, "wb") as f:
        f.truncate(MAX_JSON_BYTES + 1)  # sparse: no disk used
    with pytest.raises(StatsFileError, match="bytes, more than"):
        read_json(big, StatsFileError)
    assert parse_json('{"ok": [1]}', "msg") == {"ok": [1]}
