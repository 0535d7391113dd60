"""The hostile-input table (issue 11): one row per input a careful attacker or an unlucky user could hand to
fan_ros, the command or API it goes to, and the one outcome allowed.

Outcomes:
- `Refused(cause)`: exit 2 and exactly one line on stderr that names the file, topic or parameter (the input
  the row built, unless the row says otherwise) and matches `cause`; no traceback. An API row raises the
  FanError subclass it names, with a message naming the input.
- `Correct(out)`: the right result (exit 0, stdout matching `out`, and the row's own check of what was written).
- For `fan_ros serve` frames: `Reply` (an action chunk), `ErrorFrame(cause)` (one text line, then the
  connection closed with 1011; the server keeps serving) or `Closed(code)` (refused by the websocket layer
  before the frame is read). After every frame the server must still answer /healthz.

A traceback (an exception out of the in-process CLI), a hang (pytest's timeout), a silent acceptance (exit 0
where a refusal is due) or more than 1 GiB allocated (tracemalloc's peak) fails the row. Other hostile tests stay beside this table: test/core/test_hostile_json.py
(FIFOs, /dev/zero, 100,000-deep JSON, forged-fingerprint files), test/policy/test_serve.py (oversized frames,
API keys, edited checkpoints), test/bagio/test_truncated_recover.py and test_chunk_decode.py (torn and rotted
bags), test/bagio/test_lerobot_source.py (malformed datasets).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import socket
import struct
import time
import tracemalloc
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pytest

from conftest import ROOT, ServeProcess
from fan_ros.cli.main import main as fan_ros_main

pytestmark = pytest.mark.slow  # (make test-fast skips it; make test and CI run it)

SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"
CAL_BAG = ROOT / "bags" / "calibration" / "sample" / "trajectory_00.mcap"
TASK_BAG = ROOT / "bags" / "tasks" / "press_button.mcap"
MAGIC = b"\x89MCAP0\r\n"
ROOT_USER = os.geteuid() == 0


# -- outcomes ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Refused:
    cause: str  # regex the one error line must match
    names: str = "{input}"  # what the line must name ({input}: the path the row built)
    check: Callable[["Ctx"], None] | None = None  # what must hold afterwards (nothing written, nothing changed)


@dataclass(frozen=True)
class Correct:
    out: str  # regex stdout must match
    check: Callable[["Ctx"], None] | None = None  # what must hold afterwards (files written, left alone)


@dataclass(frozen=True)
class Raises:
    error: str  # the FanError subclass's name
    cause: str
    names: str = "{input}"


@dataclass(frozen=True)
class Returns:
    check: Callable[[Any], bool]
    what: str


@dataclass(frozen=True)
class Reply:
    shape: tuple[int, int] = (4, 14)


@dataclass(frozen=True)
class ErrorFrame:
    cause: str


@dataclass(frozen=True)
class Closed:
    code: int


@dataclass
class Ctx:
    """What a row builds its input in: a fresh folder, the session's checkpoint, a port that is taken."""

    tmp: Path
    checkpoint: Path | None = None
    busy_port: int = 0
    input: Path | None = None
    notes: dict[str, Any] = field(default_factory=dict)

    def path(self, name: str) -> Path:
        self.input = self.tmp / name
        return self.input

    def file(self, name: str, data: str | bytes) -> Path:
        path = self.path(name)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data if isinstance(data, bytes) else data.encode("utf-8"))
        return path

    def stats(self, edit: Callable[[dict], Any] | None = None, *, reseal: bool = False, name: str = "stats.json",
              dump: Callable[[dict], str] = json.dumps) -> Path:
        """The sample statistics, edited; `reseal`: with both hashes recomputed (a careful forger: neither is a
        secret), so only the meaning checks can refuse it."""
        doc = sample_doc()
        if edit:
            edit(doc)
        if reseal:
            reseal_doc(doc)
        return self.file(name, dump(doc))

    def bag(self, data: bytes, name: str = "bag.mcap") -> Path:
        return self.file(name, data)

    def ckpt(self, meta: Callable[[dict], Any] | None = None, *, meta_text: str | None = None,
             weights: Callable[[Path], Any] | None = None, name: str = "policy") -> Path:
        """A copy of the session's checkpoint with metadata.json and/or model.safetensors replaced."""
        folder = self.tmp / name
        shutil.copytree(self.checkpoint, folder)
        path = folder / "metadata.json"
        if meta or meta_text is not None:
            data = json.loads(path.read_text())
            if meta:
                meta(data)
            path.write_text(json.dumps(data) if meta_text is None else meta_text)
        if weights:
            weights(folder / "model.safetensors")
        self.input = folder
        return folder

    def dataset(self, name: str = "ds", **kw: Any) -> Path:
        self.input = write_lerobot(self.tmp / name, **kw)
        return self.input


def sample_doc() -> dict:
    return json.loads(SAMPLE.read_text())


def reseal_doc(doc: dict) -> None:
    from fan_ros.core.errors import DimensionError, StatsFileError
    from fan_ros.core.stats_file import _key_from_json, content_hash_of, fingerprint_of

    try:
        doc["fingerprint"] = fingerprint_of(_key_from_json(doc["action"], "action", "x"),
                                            _key_from_json(doc["state"], "state", "x"), float(doc["eps"]))
    except (DimensionError, StatsFileError, TypeError, ValueError):
        pass  # the numbers cannot make statistics at all: keep the old fingerprint
    doc["content_hash"] = content_hash_of(doc)


def set_dims(doc: dict, key: str, field_name: str, values: list) -> None:
    doc[key][field_name] = values


def every_dim(doc: dict, transform: Callable[[str, list], list]) -> None:
    for key in ("action", "state"):
        for name, value in list(doc[key].items()):
            if isinstance(value, list):
                doc[key][name] = transform(name, value)


# -- inputs of several rows ----------------------------------------------------------------------------------
def mcap_footer_at(data: bytes) -> int:
    at = len(data) - len(MAGIC) - 29  # footer record: opcode, length, summary start, summary offset start, crc
    assert data[at] == 0x02 and data[-8:] == MAGIC
    return at


def bag_with_footer_pointing_off_the_file() -> bytes:
    data = bytearray(TASK_BAG.read_bytes())
    struct.pack_into("<Q", data, mcap_footer_at(data) + 9, 1 << 62)
    return bytes(data)


def bag_whose_first_chunk_claims_a_terabyte() -> bytes:
    """The chunk record's uncompressed-size field says 2^40 bytes; the zstd frame and the CRC are intact."""
    import io

    from mcap.reader import make_reader

    data = bytearray(TASK_BAG.read_bytes())
    first = min(make_reader(io.BytesIO(bytes(data))).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    struct.pack_into("<Q", data, first.chunk_start_offset + 1 + 8 + 8 + 8, 1 << 40)
    return bytes(data)


#: Nested aliases: nine levels of nine, 9^9 strings once expanded (a billion laughs).
BILLION_LAUGHS = "a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n" + "".join(
    f"{n}: &{n} [*{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}, *{p}]\n" for p, n in zip("abcdefgh", "bcdefghi"))

#: Half of each state dimension's joint range in the PiPER-X embodiment, in its dimension order.
HALF_RANGES = [0.0] * 14


def _half_ranges() -> list[float]:
    from fan_ros.config import load_embodiment

    e = load_embodiment()
    return [float(v) for v in (e.upper_limits - e.lower_limits) / 2]


HALF_RANGES[:] = _half_ranges()


def fifo(c: Ctx, name: str) -> Path:
    path = c.path(name)
    os.mkfifo(path)
    return path


def planted_link(c: Ctx) -> Path:
    """An export folder whose temporary file name is a symlink to a file outside it (victim.txt)."""
    folder = c.tmp / "export"
    folder.mkdir()
    victim = c.file("victim.txt", "precious")
    c.notes["victim"] = "precious"
    (folder / "norm_stats.json.partial").symlink_to(victim)
    c.input = folder
    return folder


def same_statistics_as(reference: Path, output: str = "out.json") -> Callable[[Ctx], None]:
    def check(c: Ctx) -> None:
        from fan_ros.core.stats_file import NormStats

        ref = c.tmp / "reference.json"
        assert fan_ros_main(["stats", "compute", str(reference), "-o", str(ref), "--protocol", "dataset"]) == 0
        assert NormStats.load(c.tmp / output).fingerprint == NormStats.load(ref).fingerprint
    return check


def rosbag2_folder(c: Ctx, metadata: str | None, dir_metadata: bool = False) -> Path:
    folder = c.path("rosbag2_session")
    folder.mkdir()
    shutil.copyfile(CAL_BAG, folder / "rosbag2_session_0.mcap")
    if dir_metadata:
        (folder / "metadata.yaml").mkdir()
    elif metadata is not None:
        (folder / "metadata.yaml").write_text(metadata)
    return folder


def write_lerobot(root: Path, names: list[str] | None = None, info: Callable[[dict], Any] | None = None,
                  info_text: str | None = None, tasks=("press the button", "stäck the böwls ✓")) -> Path:
    """A small LeRobot v3.0 dataset (4 episodes x 30 frames) written with pyarrow."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from fan_ros.config import load_embodiment

    rng = np.random.default_rng(0)
    episodes, length = 4, 30
    n = episodes * length
    feature = {"dtype": "float32", "shape": [14], "names": list(names or load_embodiment().names)}
    meta = {"codebase_version": "v3.0", "fps": 30, "features": {"action": feature, "observation.state": dict(feature)},
            "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"}
    if info:
        info(meta)
    (root / "meta").mkdir(parents=True)
    (root / "meta" / "info.json").write_text(json.dumps(meta) if info_text is None else info_text)
    pq.write_table(pa.table({"task_index": pa.array(np.arange(len(tasks))), "__index_level_0__": pa.array(list(tasks))}),
                   root / "meta" / "tasks.parquet")
    episode = np.repeat(np.arange(episodes), length)

    def lists(values: np.ndarray) -> Any:
        return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1)), 14)

    (root / "data" / "chunk-000").mkdir(parents=True)
    pq.write_table(pa.table({"action": lists(rng.normal(0, 0.02, (n, 14)).astype(np.float32)),
                             "observation.state": lists(rng.normal(0, 0.3, (n, 14)).astype(np.float32)),
                             "episode_index": pa.array(episode), "task_index": pa.array(episode % len(tasks)),
                             "frame_index": pa.array(np.arange(n))}),
                   root / "data" / "chunk-000" / "file-000.parquet")
    return root


def lerobot_with_fifo(c: Ctx) -> Path:
    root = c.dataset()
    os.mkfifo(root / "data" / "chunk-000" / "file-001.parquet")
    return root


def lerobot_with_link_out(c: Ctx) -> Path:
    root = c.dataset()
    outside = write_lerobot(c.tmp / "other")
    (root / "data" / "chunk-000" / "file-001.parquet").symlink_to(outside / "data" / "chunk-000" / "file-000.parquet")
    c.input = root
    return root


def bag_with_schema_name_bytes(prefix: bytes) -> bytes:
    """The task bag with its summary's copy of a schema name starting with `prefix` (same length: every offset
    holds; the summary's CRC is not checked when the summary is read)."""
    data = bytearray(TASK_BAG.read_bytes())
    name = b"sensor_msgs/msg/JointState"
    at = data.rfind(name)
    assert at > 0
    data[at:at + len(prefix)] = prefix
    return bytes(data)


def truncate_file(path: Path, keep: float = 0.5) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def weights_without_fingerprint(path: Path) -> None:
    from safetensors.torch import load_file, save_file

    save_file(load_file(str(path)), str(path))  # no metadata: the statistics it was saved under are unknown


def weights_with_nan(path: Path) -> None:
    from safetensors import safe_open
    from safetensors.torch import load_file, save_file

    with safe_open(str(path), framework="pt") as f:
        metadata = f.metadata()
    tensors = load_file(str(path))
    first = sorted(tensors)[0]
    tensors[first][0] = float("nan")
    save_file(tensors, str(path), metadata=metadata)


def export_legacy_folder(c: Ctx) -> Path:
    """An openpi export made before content hashes: the same statistics, a sidecar without a content hash."""
    out = c.path("legacy_export")
    assert fan_ros_main(["stats", "export", str(SAMPLE), "--format", "openpi", "-o", str(out)]) == 0
    sidecar = out / "fan_ros_norm_stats.json"
    doc = json.loads(sidecar.read_text())
    doc.pop("content_hash")
    sidecar.write_text(json.dumps(doc, indent=2) + "\n")
    c.notes["legacy_sidecar"] = sidecar.read_text()
    return out


def openpi_file(c: Ctx, edit: Callable[[dict], Any]) -> Path:
    from fan_ros.core.interop import to_openpi
    from fan_ros.core.stats_file import NormStats

    data = json.loads(json.dumps(to_openpi(NormStats.load(SAMPLE))))
    edit(data)
    return c.file("norm_stats.json", json.dumps(data))


def lerobot_stats_file(c: Ctx, edit: Callable[[dict], Any]) -> Path:
    from fan_ros.core.interop import to_lerobot
    from fan_ros.core.stats_file import NormStats

    data = json.loads(json.dumps(to_lerobot(NormStats.load(SAMPLE))))
    edit(data)
    return c.file("stats.json", json.dumps(data))


def unreadable_file(c: Ctx) -> Path:
    path = shutil.copyfile(SAMPLE, c.path("locked.json"))
    os.chmod(path, 0)
    return Path(path)


def absent(name: str) -> Callable[[Ctx], None]:
    def check(c: Ctx) -> None:
        assert not (c.tmp / name).exists(), f"{name} was written"
    return check


def unchanged(name: str, note: str) -> Callable[[Ctx], None]:
    def check(c: Ctx) -> None:
        assert (c.tmp / name).read_text() == c.notes[note], f"{name} was changed"
    return check


def out(c: Ctx, name: str = "out.json") -> str:
    return str(c.tmp / name)


# -- the CLI rows: (id, the input in words, argv builder, outcome) -------------------------------------------
V = ("stats", "verify")
CLI_ROWS: list[tuple[str, str, Callable[[Ctx], list], Any]] = [
    # stats files -> `stats verify` (and show / export / import / compute where they differ)
    ("stats-empty-file", "a 0-byte stats file", lambda c: [*V, c.file("s.json", "")], Refused("not valid JSON")),
    ("stats-whitespace", "only blanks and newlines", lambda c: [*V, c.file("s.json", "  \n\t\n")], Refused("not valid JSON")),
    ("stats-directory", "a directory where the file should be", lambda c: [*V, c.path("dir.json").mkdir() or c.input],
     Refused("not a regular file")),
    ("stats-dev-urandom", "a symlink to /dev/urandom (endless input)",
     lambda c: [*V, c.path("u.json").symlink_to("/dev/urandom") or c.input], Refused("not a regular file")),
    ("stats-dev-null", "a symlink to /dev/null", lambda c: [*V, c.path("n.json").symlink_to("/dev/null") or c.input],
     Refused("not a regular file")),
    ("stats-dangling-link", "a symlink to nothing", lambda c: [*V, c.path("d.json").symlink_to(c.tmp / "gone") or c.input],
     Refused("no such statistics file")),
    ("stats-missing", "a path that does not exist", lambda c: [*V, c.path("absent.json")], Refused("no such statistics file")),
    ("stats-no-permission", "mode 000 (root reads it anyway)", lambda c: [*V, unreadable_file(c)],
     Correct(r": OK sha256:") if ROOT_USER else Refused("Permission denied")),
    ("stats-bad-utf8", "bytes that are not UTF-8", lambda c: [*V, c.file("s.json", b"\xff\xfe" + SAMPLE.read_bytes())],
     Refused("cannot read .*utf-8")),
    ("stats-utf8-bom", "a UTF-8 byte-order mark before the JSON",
     lambda c: [*V, c.file("s.json", b"\xef\xbb\xbf" + SAMPLE.read_bytes())], Refused("not valid JSON .*BOM")),
    ("stats-truncated", "the first half of a stats file", lambda c: [*V, c.file("s.json", SAMPLE.read_bytes()[:4000])],
     Refused("not valid JSON")),
    ("stats-top-array", "a JSON array instead of an object", lambda c: [*V, c.file("s.json", "[1, 2]")],
     Refused("must hold a JSON object")),
    ("stats-top-null", "JSON null", lambda c: [*V, c.file("s.json", "null")], Refused("must hold a JSON object")),
    ("stats-duplicate-key", "'protocol' twice: Python keeps the last, other readers the first",
     lambda c: [*V, c.file("s.json", SAMPLE.read_text().rstrip()[:-1] + ', "protocol": "ANS-I"}')],
     Refused("key 'protocol' appears twice")),
    ("stats-duplicate-nested-key", "'q01' twice inside 'action'",
     lambda c: [*V, c.file("s.json", SAMPLE.read_text().replace('"action": {', '"action": {"q01": [0],', 1))],
     Refused("key 'q01' appears twice")),
    ("stats-nested-500", "provenance nested 500 levels (parses, then breaks whatever dumps or hashes it)",
     lambda c: [*V, c.stats(lambda d: d["provenance"].update(deep=json.loads("[" * 500 + "]" * 500)), reseal=False)],
     Refused(r"nested too deeply \(more than 100 levels\)")),
    ("stats-nested-200000", "provenance nested 200,000 levels (RecursionError in the parser)",
     lambda c: [*V, c.file("s.json", SAMPLE.read_text().replace('"provenance": {', '"provenance": {"x": ' + "[" * 200_000
                                                                 + "]" * 200_000 + ",", 1))],
     Refused("nested too deeply")),
    ("stats-nan", "NaN in q01", lambda c: [*V, c.stats(lambda d: d["action"]["q01"].__setitem__(0, float("nan")))],
     Refused(r"non-finite value for \['left_joint1'\]")),
    ("stats-infinity", "Infinity in std", lambda c: [*V, c.stats(lambda d: d["state"]["std"].__setitem__(3, float("inf")))],
     Refused("non-finite value")),
    ("stats-1e400", "1e400 (beyond float64) in max",
     lambda c: [*V, c.file("s.json", re.sub(r'("max": \[\s*)[-0-9.e]+', r"\g<1>1e400", SAMPLE.read_text(), count=1))],
     Refused(r"'action' is invalid: KeyStats.max: non-finite value for \['left_joint1'\]")),
    ("stats-huge-count", "count 10^30, both hashes recomputed",
     lambda c: [*V, c.stats(lambda d: d["action"].update(count=10**30), reseal=True)], Refused(r"'action.count' = .* is not a sample count")),
    ("stats-negative-count", "count -3, both hashes recomputed",
     lambda c: [*V, c.stats(lambda d: d["state"].update(count=-3), reseal=True)], Refused(r"'state.count' = -3 is not a sample count")),
    ("stats-bool-count", "count true", lambda c: [*V, c.stats(lambda d: d["action"].update(count=True), reseal=True)],
     Refused("'action.count' must be an integer")),
    ("stats-string-count", "count \"3495\"", lambda c: [*V, c.stats(lambda d: d["action"].update(count="3495"), reseal=True)],
     Refused("'action.count' must be an integer")),
    ("stats-eps-string", "eps \"1e-6\"", lambda c: [*V, c.stats(lambda d: d.update(eps="1e-6"))],
     Refused("eps must be a positive number")),
    ("stats-eps-zero", "eps 0, both hashes recomputed", lambda c: [*V, c.stats(lambda d: d.update(eps=0.0), reseal=True)],
     Refused("eps must be a positive number")),
    ("stats-protocol-object", "protocol {} (was printed as '{}')",
     lambda c: [*V, c.stats(lambda d: d.update(protocol={"a": 1}), reseal=True)], Refused("'protocol' must be a string")),
    ("stats-provenance-list", "provenance a list", lambda c: [*V, c.stats(lambda d: d.update(provenance=[1]), reseal=True)],
     Refused("'provenance' must be an object")),
    ("stats-format-next", "format fan_ros/norm_stats@2", lambda c: [*V, c.stats(lambda d: d.update(format="fan_ros/norm_stats@2"))],
     Refused("unknown format 'fan_ros/norm_stats@2'")),
    ("stats-no-fingerprint", "no fingerprint", lambda c: [*V, c.stats(lambda d: d.pop("fingerprint"))],
     Refused("'fingerprint' is missing")),
    ("stats-fingerprint-edited", "q99 widened, hashes left as frozen",
     lambda c: [*V, c.stats(lambda d: d["action"]["q99"].__setitem__(8, 9.0))], Refused("does not match the file's numbers")),
    ("stats-mean-edited", "mean edited (the fingerprint does not cover it)",
     lambda c: [*V, c.stats(lambda d: d["action"]["mean"].__setitem__(2, 0.5))], Refused("content hash .* does not match")),
    ("stats-std-negative-edited", "std -5 written by hand",
     lambda c: [*V, c.stats(lambda d: d["action"]["std"].__setitem__(2, -5.0))], Refused("negative std")),
    ("stats-count-edited", "count doubled", lambda c: [*V, c.stats(lambda d: d["action"].update(count=2 * d["action"]["count"]))],
     Refused("content hash .* does not match")),
    ("stats-provenance-edited", "provenance's source rewritten",
     lambda c: [*V, c.stats(lambda d: d["provenance"].update(source="somewhere else"))], Refused("content hash .* does not match")),
    ("stats-label-edited", "protocol label FAN -> ANS-I", lambda c: [*V, c.stats(lambda d: d.update(protocol="ANS-I"))],
     Refused("content hash .* does not match")),
    ("stats-content-hash-malformed", "content_hash 'sha256:xyz'",
     lambda c: [*V, c.stats(lambda d: d.update(content_hash="sha256:xyz"))], Refused("'content_hash' must be 'sha256:' and 64 hex")),
    ("stats-content-hash-null", "content_hash null", lambda c: [*V, c.stats(lambda d: d.update(content_hash=None))],
     Refused("'content_hash' must be 'sha256:'")),
    ("stats-before-content-hashes", "a file written before content hashes (none): still loads, and says so",
     lambda c: [*V, c.stats(lambda d: d.pop("content_hash"))], Correct(r": OK sha256:.*\n  no content hash")),
    ("stats-reformatted", "reindented, keys reordered, floats respelled: the same contents",
     lambda c: [*V, c.stats(dump=lambda d: json.dumps(dict(reversed(list(d.items()))), indent=0).replace("e-06", "E-6"))],
     Correct(r": OK sha256:.*\n  content sha256:[0-9a-f]{64}: intact")),
    ("stats-degenerate", "q99 == q01 on every action dim, both hashes recomputed: accepted and flagged",
     lambda c: [*V, c.stats(lambda d: d["action"].update(q99=list(d["action"]["q01"])), reseal=True)],
     Correct(r"note: action dims \['left_joint1', .*\] are near-constant")),
    ("stats-resealed-count-zero", "count 0, both hashes recomputed (verified)",
     lambda c: [*V, c.stats(lambda d: d["action"].update(count=0), reseal=True)], Refused("implausible: action: count 0")),
    ("stats-resealed-mean-outside", "a mean of 50 rad, outside [min, max], both hashes recomputed",
     lambda c: [*V, c.stats(lambda d: d["state"]["mean"].__setitem__(1, 50.0), reseal=True)],
     Refused(r"implausible: state: mean outside \[min, max\] for \['left_joint2'\]")),
    ("stats-resealed-q01-below-min", "q01 below min, both hashes recomputed",
     lambda c: [*V, c.stats(lambda d: d["action"]["q01"].__setitem__(7, d["action"]["min"][7] - 0.5), reseal=True)],
     Refused(r"action: quantiles outside \[min, max\] for \['right_joint1'\]")),
    ("stats-resealed-2e300", "widths of 2e300 on every dim, both hashes recomputed",
     lambda c: [*V, c.stats(lambda d: d["action"].update(q01=[-1e300] * 14, q99=[1e300] * 14, min=[-1e300] * 14, max=[1e300] * 14),
                            reseal=True)], Refused(r"action: values beyond \+/-10000")),
    ("stats-resealed-1.7e308", "q01/q99 of -/+1.7e308 (gave NaN joint targets), both hashes recomputed",
     lambda c: [*V, c.stats(lambda d: d["action"].update(q01=[-1.7e308] * 14, q99=[1.7e308] * 14, min=[-1.7e308] * 14,
                                                        max=[1.7e308] * 14), reseal=True)], Refused("values beyond")),
    ("stats-resealed-200x-range", "state widths of 200 joint ranges, both hashes recomputed",
     lambda c: [*V, c.stats(lambda d: d["state"].update(q01=[-600.0] * 14, q99=[600.0] * 14, min=[-600.0] * 14,
                                                       max=[600.0] * 14, mean=[0.0] * 14), reseal=True)],
     Refused(r"state: q99 - q01 over 100x the joint range")),
    ("stats-resealed-5x-range", "state widths of 5 joint ranges (degrees? another robot?): verified and flagged",
     lambda c: [*V, c.stats(lambda d: d["state"].update(q01=[-5.0 * h for h in HALF_RANGES], q99=[5.0 * h for h in HALF_RANGES],
                                                       min=[-5.0 * h for h in HALF_RANGES], max=[5.0 * h for h in HALF_RANGES],
                                                       mean=[0.0] * 14), reseal=True)],
     Correct(r"note: state: q99 - q01 over 3x the joint range")),
    ("stats-resealed-fan-exp-unexplained", "FAN-exp whose quantiles are 10x wider than its min/max",
     lambda c: [*V, c.stats(lambda d: (d.update(protocol="FAN-exp"), d["action"].update(
         q01=[10 * v for v in d["action"]["min"]], q99=[10 * v for v in d["action"]["max"]])), reseal=True)],
     Refused(r"quantiles before the 2.5x expansion outside")),
    ("verify-embodiment-billion-laughs", "--embodiment a 1.5 kB YAML of nested aliases (exhausted 2 GiB)",
     lambda c: [*V, str(SAMPLE), "--embodiment", str(c.file("laughs.yaml", BILLION_LAUGHS))], Refused("aliases .* are not accepted")),
    ("verify-embodiment-2mib", "--embodiment a 2 MiB YAML",
     lambda c: [*V, str(SAMPLE), "--embodiment", str(c.file("big.yaml", "# x\n" * (2**19 + 1)))], Refused("more than the 1048576")),
    ("verify-embodiment-fifo", "--embodiment a FIFO", lambda c: [*V, str(SAMPLE), "--embodiment", fifo(c, "e.yaml")],
     Refused("not a regular file")),
    ("export-planted-partial-link", "stats export into a folder where norm_stats.json.partial is a link to another file",
     lambda c: ["stats", "export", str(SAMPLE), "--format", "openpi", "-o", str(planted_link(c))],
     Correct("wrote .*norm_stats.json", unchanged("victim.txt", "victim"))),
    ("stats-unicode-names", "a dimension named left_jöint1, both hashes recomputed",
     lambda c: [*V, c.stats(lambda d: d["action"]["names"].__setitem__(0, "left_jöint1"), reseal=True)],
     Refused("not the piper_x_bimanual dimensions")),
    ("stats-fifteen-dims", "a 15th dimension in both keys, both hashes recomputed",
     lambda c: [*V, c.stats(lambda d: every_dim(d, lambda n, v: v + (["extra"] if n == "names" else [0.0])), reseal=True)],
     Refused("not the piper_x_bimanual dimensions")),
    ("stats-no-dims", "zero dimensions", lambda c: [*V, c.stats(lambda d: every_dim(d, lambda n, v: []), reseal=True)],
     Refused("names must be distinct non-empty strings")),
    ("stats-64mib", "a 64 MiB + 1 byte file (sparse)",
     lambda c: [*V, c.file("big.json", b"") and os.truncate(c.input, 64 * 2**20 + 1) or c.input], Refused("bytes, more than the")),
    ("verify-unknown-embodiment", "--embodiment ur5e", lambda c: [*V, str(SAMPLE), "--embodiment", "ur5e"],
     Refused("ur5e.yaml: no such file", names="ur5e")),
    ("verify-wrong-fingerprint", "--fingerprint of other statistics", lambda c: [*V, str(SAMPLE), "--fingerprint", "sha256:" + "0" * 64],
     Refused("refusing to mix coordinate systems", names="--fingerprint")),
    ("verify-against-a-file", "--against a regular file", lambda c: [*V, str(SAMPLE), "--against", str(SAMPLE)],
     Refused("not a folder", names=str(SAMPLE))),
    ("show-bad-file", "stats show of a file with a key twice",
     lambda c: ["stats", "show", c.file("s.json", '{"format": 1, "format": 2}')], Refused("appears twice")),
    ("export-under-a-file", "stats export -o a path below a regular file",
     lambda c: ["stats", "export", str(SAMPLE), "--format", "openpi", "-o", str(c.file("plain", "x") / "sub")],
     Refused("cannot write the export")),
    ("export-over-legacy", "re-export into its own export made before content hashes: accepted, sidecar untouched",
     lambda c: ["stats", "export", str(SAMPLE), "--format", "openpi", "-o", str(export_legacy_folder(c))],
     Correct("wrote .*norm_stats.json", unchanged("legacy_export/fan_ros_norm_stats.json", "legacy_sidecar"))),
    ("import-openpi-13-dims", "stats import of an openpi norm_stats.json with 13 dims",
     lambda c: ["stats", "import", str(openpi_file(c, lambda d: [v.update({f: x[:13] for f, x in v.items()})
                                                                  for v in d["norm_stats"].values()])), "-o", out(c)],
     Refused("13"), ),
    ("import-lerobot-negative-std", "stats import of a LeRobot stats.json with std -1",
     lambda c: ["stats", "import", str(lerobot_stats_file(c, lambda d: d["action"]["std"].__setitem__(0, -1.0))), "-o", out(c)],
     Refused("negative std")),
    ("import-lerobot-edited-q99", "stats import of a fan_ros LeRobot export whose q99 was edited, fan_ros_q99 kept",
     lambda c: ["stats", "import", str(lerobot_stats_file(c, lambda d: d["action"]["q99"].__setitem__(2, 0.5))), "-o", out(c)],
     Refused(r"action.q99: differs from what fan_ros exports .*left_joint3")),
    ("import-lerobot-short-fan-q99", "stats import of a LeRobot stats.json whose fan_ros_q99 has 13 values",
     lambda c: ["stats", "import", str(lerobot_stats_file(c, lambda d: d["action"]["fan_ros_q99"].pop())), "-o", out(c)],
     Refused("fan_ros_q99: 13 values")),
    ("import-unknown-name", "stats import of stats.txt", lambda c: ["stats", "import", str(c.file("stats.txt", "{}")), "-o", out(c)],
     Refused("cannot tell the format")),
    ("compute-output-below-a-file", "stats compute -o a path below a regular file",
     lambda c: ["stats", "compute", str(CAL_BAG), "-o", str(c.file("plain", "x") / "cal.json")], Refused("is a file, not a folder")),
    ("compute-max-memory-nan", "--max-memory-mb nan (was a ValueError traceback)",
     lambda c: ["stats", "compute", str(CAL_BAG), "-o", out(c), "--max-memory-mb", "nan"], Refused("positive", names="--max-memory-mb")),
    ("compute-max-memory-inf", "--max-memory-mb inf (was an OverflowError traceback)",
     lambda c: ["stats", "compute", str(CAL_BAG), "-o", out(c), "--max-memory-mb", "inf"], Refused("positive", names="--max-memory-mb")),
    ("compute-max-memory-negative", "--max-memory-mb -5 (was accepted)",
     lambda c: ["stats", "compute", str(CAL_BAG), "-o", out(c), "--max-memory-mb", "-5"], Refused("positive", names="--max-memory-mb")),
    # bags -> `stats compute`, `bag info`, `bag recover`
    ("bag-empty", "a 0-byte .mcap", lambda c: ["bag", "info", c.bag(b"")], Refused(r"not an MCAP file \(bad magic b''\)")),
    ("bag-random", "5000 random bytes", lambda c: ["stats", "compute", c.bag(np.random.default_rng(1).bytes(5000)), "-o", out(c)],
     Refused("not an MCAP file")),
    ("bag-magic-only", "the 8 magic bytes alone", lambda c: ["bag", "info", c.bag(MAGIC)],
     Refused("truncated MCAP file .*fan_ros bag recover")),
    ("bag-two-magics", "16 bytes: both magics, nothing between (was an OSError traceback)",
     lambda c: ["stats", "compute", c.bag(MAGIC + MAGIC), "-o", out(c)], Refused("damaged MCAP file")),
    ("bag-footer-off-the-file", "the footer's summary offset 2^62 (was an OSError traceback)",
     lambda c: ["bag", "info", c.bag(bag_with_footer_pointing_off_the_file())], Refused("damaged MCAP file .*points outside")),
    ("bag-cut-in-half", "a recording cut in half (a crashed recorder)",
     lambda c: ["stats", "compute", c.bag(CAL_BAG.read_bytes()[: CAL_BAG.stat().st_size // 2]), "-o", out(c)],
     Refused("truncated MCAP file .*fan_ros bag recover")),
    ("bag-chunk-claims-1tb", "a chunk header claiming 2^40 uncompressed bytes (zstd frame and CRC intact): the chunk "
     "contradicts itself (issue 27: sizes are compared, a budget kept)",
     lambda c: ["stats", "compute", c.bag(bag_whose_first_chunk_claims_a_terabyte()), "-o", out(c), "--protocol", "dataset"],
     Refused("declares 1099511627776 decompressed bytes, over the 268435456 this reader takes")),
    ("bag-fifo", "bag info of a FIFO named .mcap (hung)", lambda c: ["bag", "info", fifo(c, "pipe.mcap")],
     Refused("not a regular file")),
    ("bag-plot-fifo", "bag plot of a FIFO (hung)", lambda c: ["bag", "plot", fifo(c, "pipe.mcap"), "-o", out(c, "p.png")],
     Refused("not a regular file")),
    ("bag-rosbag2-metadata-aliases", "a rosbag2 metadata.yaml of nested aliases (a billion laughs)",
     lambda c: ["bag", "info", rosbag2_folder(c, BILLION_LAUGHS)], Refused("anchors or aliases", names="metadata.yaml")),
    ("bag-rosbag2-metadata-2mib", "a rosbag2 metadata.yaml of 2 MiB (was read whole)",
     lambda c: ["bag", "info", rosbag2_folder(c, "rosbag2_bagfile_information:\n" + "#" * (2 * 2**20))],
     Refused("more than the 1048576 a rosbag2 metadata file is read up to", names="metadata.yaml")),
    ("compute-label-trailing-blank", "--protocol 'FAN ' on a task bag (slipped past the FAN-only rule)",
     lambda c: ["stats", "compute", str(TASK_BAG), "-o", out(c), "--protocol", "FAN "],
     Refused(r"protocol label 'FAN ' is not one of .*did you mean 'FAN'\?", names="'FAN '")),
    ("compute-label-lower-case", "--protocol fan on a task bag", lambda c: ["stats", "compute", str(TASK_BAG), "-o", out(c), "--protocol", "fan"],
     Refused(r"protocol label 'fan' is not one of", names="'fan'")),
    ("compute-label-fan-exp-task-bag", "--protocol FAN-exp on a task bag", lambda c: ["stats", "compute", str(TASK_BAG), "-o", out(c),
                                                                               "--protocol", "FAN-exp"],
     Refused("FAN statistics come only from calibration data", names=str(TASK_BAG))),
    ("video-fps-nan", "bag video --fps nan (a traceback)", lambda c: ["bag", "video", str(CAL_BAG), "--camera", "cam_front", "--fps", "nan",
                                                                      "-o", out(c, "v.gif")], Refused("finite numbers", names="--fps")),
    ("bag-unicode-names", "a bag in a folder and file with non-ASCII names",
     lambda c: ["stats", "compute", str(c.file("ünï ✓/träj 0.mcap", CAL_BAG.read_bytes()).parent), "-o", out(c, "ünï ✓/stäts.json")],
     Correct(r"wrote .*stäts\.json")),
    ("bag-empty-folder", "stats compute of an empty folder", lambda c: ["stats", "compute", str(c.path("empty").mkdir() or c.input),
                                                                      "-o", out(c)], Refused("no .mcap files or rosbag2 directories")),
    ("bag-info-plain-folder", "bag info of a folder without metadata.yaml", lambda c: ["bag", "info", str(c.path("f").mkdir() or c.input)],
     Refused("a folder without a metadata.yaml file")),
    ("bag-rosbag2-metadata-dir", "a rosbag2 folder whose metadata.yaml is a directory",
     lambda c: ["bag", "info", rosbag2_folder(c, None, dir_metadata=True)], Refused("without a metadata.yaml file, so neither")),
    ("bag-rosbag2-empty-metadata", "a rosbag2 folder with an empty metadata.yaml",
     lambda c: ["stats", "compute", rosbag2_folder(c, ""), "-o", out(c)], Refused("cannot read rosbag2 directory")),
    ("bag-unknown-topic", "--action-topic a topic the bag lacks",
     lambda c: ["stats", "compute", str(CAL_BAG), "-o", out(c), "--action-topic", "/nope"], Refused("topic '/nope' is not in the bag",
                                                                                                names=str(CAL_BAG))),
    ("recover-not-mcap", "bag recover of random bytes (made an empty output)",
     lambda c: ["bag", "recover", c.bag(b"junk" * 100), "-o", out(c, "r.mcap")],
     Refused("not an MCAP file .*nothing to recover", check=absent("r.mcap"))),
    ("recover-output-below-file", "bag recover -o a path below a regular file (was a NotADirectoryError traceback)",
     lambda c: ["bag", "recover", c.bag(CAL_BAG.read_bytes()[:5000]), "-o", str(c.file("plain", "x") / "r.mcap")],
     Refused("cannot create it", names="plain/r.mcap")),
    ("bag-video-negative-scale", "bag video --scale -1", lambda c: ["bag", "video", str(CAL_BAG), "--camera", "cam_front", "--scale", "-1",
                                                                   "-o", out(c, "v.gif")], Refused("--scale", names="--scale")),
    # checkpoints -> `fan_ros serve` (a port already taken: a checkpoint that loads ends in 'cannot listen')
    ("ckpt-meta-empty", "metadata.json of 0 bytes", lambda c: ["serve", c.ckpt(meta_text=""), "--port", c.busy_port],
     Refused("metadata.json: not valid JSON")),
    ("ckpt-meta-dir", "metadata.json a directory",
     lambda c: ["serve", c.ckpt(weights=lambda w: ((w.parent / "metadata.json").unlink(), (w.parent / "metadata.json").mkdir())),
                "--port", c.busy_port], Refused("metadata.json: not a regular file")),
    ("ckpt-meta-duplicate-key", "'single_arm' twice in metadata.json",
     lambda c: ["serve", c.ckpt(meta_text=(c.checkpoint / "metadata.json").read_text().rstrip()[:-1] + ', "single_arm": false}'),
                "--port", c.busy_port], Refused("key 'single_arm' appears twice")),
    ("ckpt-tasks-string", "tasks \"press_button\" (was read as 12 one-letter tasks)",
     lambda c: ["serve", c.ckpt(lambda m: m.update(tasks="press_button")), "--port", c.busy_port], Refused("'tasks' must be a list")),
    ("ckpt-single-arm-string", "single_arm \"false\" (bool('false') is True)",
     lambda c: ["serve", c.ckpt(lambda m: m.update(single_arm="false")), "--port", c.busy_port], Refused("'single_arm' must be true or false")),
    ("ckpt-other-embodiment", "embodiment ur5e (was served as PiPER-X)",
     lambda c: ["serve", c.ckpt(lambda m: m.update(embodiment="ur5e")), "--port", c.busy_port], Refused("made for the embodiment 'ur5e'")),
    ("ckpt-observation-string", "model.observation \"x\" (was a TypeError traceback)",
     lambda c: ["serve", c.ckpt(lambda m: m["model"].update(observation="x")), "--port", c.busy_port],
     Refused("'model.observation' must be an object")),
    ("ckpt-observation-width", "model.observation.state_dim 20 against a 14-wide model (failed every request)",
     lambda c: ["serve", c.ckpt(lambda m: m["model"]["observation"].update(state_dim=20)), "--port", c.busy_port],
     Refused("describes 20 input features .* model.state_dim is 14")),
    ("ckpt-hidden-mismatch", "model.hidden 64 against 128-wide weights (torch's multi-line message)",
     lambda c: ["serve", c.ckpt(lambda m: m["model"].update(hidden=64)), "--port", c.busy_port], Refused("weights do not fit the model")),
    ("ckpt-weights-empty", "model.safetensors of 0 bytes", lambda c: ["serve", c.ckpt(weights=lambda w: w.write_bytes(b"")), "--port", c.busy_port],
     Refused("model.safetensors: cannot read weights")),
    ("ckpt-weights-truncated", "model.safetensors cut in half",
     lambda c: ["serve", c.ckpt(weights=truncate_file), "--port", c.busy_port], Refused("model.safetensors: cannot read weights")),
    ("ckpt-weights-header-2e62", "a safetensors header length of 2^62",
     lambda c: ["serve", c.ckpt(weights=lambda w: w.write_bytes(struct.pack("<Q", 1 << 62) + w.read_bytes()[8:])), "--port", c.busy_port],
     Refused("model.safetensors: cannot read weights")),
    ("ckpt-weights-dir", "model.safetensors a directory",
     lambda c: ["serve", c.ckpt(weights=lambda w: (w.unlink(), w.mkdir())), "--port", c.busy_port], Refused("not a regular file")),
    ("ckpt-weights-dev-zero", "model.safetensors -> /dev/zero",
     lambda c: ["serve", c.ckpt(weights=lambda w: (w.unlink(), w.symlink_to("/dev/zero"))), "--port", c.busy_port],
     Refused("not a regular file")),
    ("ckpt-weights-no-fingerprint", "weights re-saved without the fingerprint in their header",
     lambda c: ["serve", c.ckpt(weights=weights_without_fingerprint), "--port", c.busy_port], Refused("saved under statistics <none>")),
    ("serve-port-negative", "--port -1", lambda c: ["serve", str(c.checkpoint), "--port", "-1"], Refused("0..65535", names="--port")),
    ("serve-timeout-nan", "--timeout nan", lambda c: ["serve", str(c.checkpoint), "--timeout", "nan"], Refused("> 0", names="--timeout")),
    ("serve-unknown-layout", "--layout nowhere", lambda c: ["serve", str(c.checkpoint), "--layout", "nowhere", "--port", c.busy_port],
     Refused("no such layout", names="nowhere")),
    ("serve-port-taken", "a port another program holds: the checkpoint loads, listening fails",
     lambda c: ["serve", str(c.checkpoint), "--port", c.busy_port], Refused("cannot listen on 127.0.0.1", names="{busy_port}")),
    # LeRobot datasets -> `stats compute DATASET`
    ("lerobot-info-empty", "meta/info.json of 0 bytes", lambda c: ["stats", "compute", c.dataset(info_text=""), "-o", out(c), "--force"],
     Refused("info.json: not valid JSON", names="{input}/meta/info.json")),
    ("lerobot-info-duplicate-key", "'features' twice in meta/info.json",
     lambda c: ["stats", "compute", c.dataset(info_text='{"codebase_version": "v3.0", "features": {"action": {}}, "features": {}}'),
                "-o", out(c), "--force"], Refused("key 'features' appears twice", names="{input}/meta/info.json")),
    ("lerobot-unicode-names", "dimension names ür_0..ür_13 (another robot's)",
     lambda c: ["stats", "compute", c.dataset(names=[f"ür_{i}" for i in range(14)]), "-o", out(c), "--force"],
     Refused("not the 14 dimensions of the embodiment piper_x_bimanual")),
    ("lerobot-negative-shape", "feature shape [-14]",
     lambda c: ["stats", "compute", c.dataset(info=lambda i: i["features"]["action"].update(shape=[-14])), "-o", out(c), "--force"],
     Refused("has -14 dims")),
    ("lerobot-truncated-parquet", "its parquet file cut in half",
     lambda c: ["stats", "compute", truncate_file(c.dataset() / "data/chunk-000/file-000.parquet") or c.input, "-o", out(c), "--force"],
     Refused("file-000.parquet: not a readable parquet file")),
    ("lerobot-episodes-garbage", "--episodes abc", lambda c: ["stats", "compute", c.dataset(), "-o", out(c), "--force", "--episodes", "abc"],
     Refused("not an episode index", names="--episodes")),
    ("lerobot-episodes-backwards", "--episodes 5-2", lambda c: ["stats", "compute", c.dataset(), "-o", out(c), "--force", "--episodes", "5-2"],
     Refused("runs backwards", names="--episodes")),
    ("lerobot-episodes-huge", "--episodes 99999999999999999999 (beyond int64)",
     lambda c: ["stats", "compute", c.dataset(), "-o", out(c), "--force", "--episodes", "99999999999999999999"],
     Refused("beyond 9223372036854775807", names="--episodes")),
    ("lerobot-episodes-vast-range", "--episodes 0-99999999999 (a range that would exhaust memory)",
     lambda c: ["stats", "compute", c.dataset(), "-o", out(c), "--force", "--episodes", "0-99999999999"],
     Refused("at most 1,000,000 can be selected", names="--episodes")),
    ("lerobot-unknown-task", "--task fly", lambda c: ["stats", "compute", c.dataset(), "-o", out(c), "--force", "--task", "fly"],
     Refused(r"task\(s\) \['fly'\] not in its meta/tasks")),
    ("lerobot-unicode-task", "--task with non-ASCII letters and a symbol: its frames only",
     lambda c: ["stats", "compute", c.dataset(), "-o", out(c), "--force", "--task", "stäck the böwls ✓"], Correct("wrote")),
    ("lerobot-with-topic", "--action-topic with a dataset", lambda c: ["stats", "compute", c.dataset(), "-o", out(c), "--action-topic", "x"],
     Refused("a LeRobot dataset has no topics")),
    ("lerobot-data-path-absolute", "data_path an absolute path (a traceback)",
     lambda c: ["stats", "compute", c.dataset(info=lambda i: i.update(data_path=str(c.tmp / "elsewhere" / "x.parquet"))),
                "-o", out(c), "--force"], Refused("leads outside the dataset", names="{input}/meta/info.json")),
    ("lerobot-data-path-dotdot", "data_path through .. (read another folder's frames under this provenance)",
     lambda c: ["stats", "compute", c.dataset(info=lambda i: i.update(data_path="../other/data/chunk-{chunk_index:03d}/"
                                                                                "file-{file_index:03d}.parquet")),
                "-o", out(c), "--force"], Refused("leads outside the dataset", names="{input}/meta/info.json")),
    ("lerobot-data-file-fifo", "a data file that is a FIFO (200 of 400 frames were read, exit 0)",
     lambda c: ["stats", "compute", lerobot_with_fifo(c), "-o", out(c), "--force"],
     Refused("that is not a regular file; refusing to skip or follow it", names="file-001.parquet")),
    ("lerobot-data-file-link-out", "a data file linked to a parquet file outside the dataset",
     lambda c: ["stats", "compute", lerobot_with_link_out(c), "-o", out(c), "--force"],
     Refused("outside the dataset", names="file-001.parquet")),
    ("bag-schema-name-not-utf8", "a schema name that is not UTF-8 (a traceback)",
     lambda c: ["bag", "info", c.bag(bag_with_schema_name_bytes(b"\xff\xfe"))], Refused("damaged MCAP file")),
    ("compute-schema-name-not-utf8", "stats compute of a bag whose schema name is not UTF-8",
     lambda c: ["stats", "compute", c.bag(bag_with_schema_name_bytes(b"\xff\xfe")), "-o", out(c), "--protocol", "dataset"],
     Refused("damaged MCAP file")),
    ("lerobot-with-a-bag", "a dataset and a bag together (named --episodes, which nobody gave)",
     lambda c: ["stats", "compute", c.dataset(), str(CAL_BAG), "-o", out(c)], Refused("a LeRobot dataset is read alone")),
]


@pytest.fixture(scope="module")
def busy_port():
    """A port this test module holds: `fan_ros serve` on it must fail to listen, after loading its checkpoint."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        yield s.getsockname()[1]


def _row_values(row) -> tuple:
    return tuple(row.values) if hasattr(row, "marks") else row  # a pytest.param row (one with a known defect) or a tuple


def _cli_params():
    return [pytest.param(*_row_values(row), id=_row_values(row)[0], marks=getattr(row, "marks", ())) for row in CLI_ROWS]


@pytest.mark.parametrize("name, what, build, expect", _cli_params())
def test_cli_row(name, what, build, expect, tmp_path, capsys, checkpoint, busy_port):
    c = Ctx(tmp_path, checkpoint, busy_port)
    argv = [str(a) for a in build(c)]
    capsys.readouterr()  # what building the input printed
    tracemalloc.start()
    try:
        code = fan_ros_main(argv)  # an exception out of here is a traceback: the row fails
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    # no input makes a command allocate more than 1 GiB (issue 27: 4.1 GB for a 124 kB bag)
    assert peak < 2**30, f"{what}: {peak / 2**20:.0f} MiB allocated"
    stdout, stderr = capsys.readouterr()
    if isinstance(expect, Refused):
        lines = stderr.strip().splitlines()
        assert code == 2, f"{what}: exit {code}, expected 2 (silent acceptance?)\nstdout: {stdout[-800:]}"
        assert len(lines) == 1 and "Traceback" not in stderr, f"{what}: not one line:\n{stderr}"
        assert re.search(expect.cause, lines[0]), f"{what}: {lines[0]!r} does not say {expect.cause!r}"
        named = expect.names.format(input=c.input, busy_port=busy_port)
        assert named in lines[0], f"{what}: {lines[0]!r} does not name {named!r}"
        assert lines[0].startswith(f"fan_ros {argv[0]}: error: ")
        if expect.check:
            expect.check(c)
    else:
        assert code == 0, f"{what}: exit {code}\n{stderr}"
        assert re.search(expect.out, stdout), f"{what}: stdout does not show {expect.out!r}:\n{stdout[-1500:]}"
        if expect.check:
            expect.check(c)


# -- API rows: what the nodes and `fan_ros serve` call, where a CLI would not reach it ---------------------------
def served(c: Ctx, **meta_edits: Any):
    from fan_ros.config import load_layout
    from fan_ros.policy.serving import ServedPolicy

    folder = c.ckpt(lambda m: m.update(meta_edits)) if meta_edits else c.ckpt()
    return ServedPolicy(str(folder), "node", load_layout("fan"))


def nan_policy(c: Ctx):
    from fan_ros.config import load_layout
    from fan_ros.policy.serving import ServedPolicy

    policy = ServedPolicy(str(c.ckpt(weights=weights_with_nan)), "node", load_layout("fan"))
    return policy.infer({"state": np.zeros(14), "prompt": "press_button"})


def stats_message(c: Ctx, **fields: Any):
    """A fan/norm_stats message (what stats_server publishes, latched) edited, as the policy node parses it."""
    from builtin_interfaces.msg import Time

    from fan_ros.core.stats_file import NormStats
    from fan_ros.ros.conversions import norm_stats_from_msg, norm_stats_msg

    msg = norm_stats_msg(NormStats.load(SAMPLE), Time())
    for name, value in fields.items():
        if name in ("q01", "std"):
            getattr(msg.action, name)[0] = value
        else:
            setattr(msg, name, value)
    c.input = Path("fan/norm_stats")
    return norm_stats_from_msg(msg)


def stats_file_api(c: Ctx, edit: Callable[[dict], Any]):
    from fan_ros.core.stats_file import NormStats

    return NormStats.load(c.stats(edit))


def demo_bag_with(c: Ctx, **metadata: Any):
    from fan_ros.bagio.writer import BagWriter
    from fan_ros.config import load_embodiment
    from fan_ros.demos.load import load_demos

    path = c.path("demos.mcap")
    with BagWriter(path, metadata={"kind": "demonstrations", "horizon": 120, "objects": ["button"], "control_hz": 30,
                                   **metadata}):
        pass
    return load_demos(path, load_embodiment())


def deploy_pipeline(c: Ctx, edit: Callable[[dict], Any]):
    from fan_ros.config import load_embodiment
    from fan_ros.core.deploy import ActionPipeline
    from fan_ros.core.stats_file import NormStats

    return ActionPipeline(NormStats.load(c.stats(edit, reseal=True)), load_embodiment())


def runtime_tick_with_chunk(chunk: Any):
    """A PolicyRuntime whose in-process backend answers `chunk` as it is (what a buggy backend could return)."""
    from fan_ros.config import load_embodiment
    from fan_ros.core.stats_file import NormStats
    from fan_ros.policy.remote import LocalPolicy
    from fan_ros.policy.runtime import PolicyRuntime

    stats = NormStats.load(SAMPLE)

    class Backend:
        cameras: list = []

        class metadata:
            fingerprint = stats.fingerprint

        def infer(self, observation):
            return chunk

    emb = load_embodiment()
    runtime = PolicyRuntime(LocalPolicy(Backend()), emb, expected=None, single_arm=False)
    runtime.accept(stats, "test")
    return runtime.tick(np.clip(np.zeros(emb.dim), emb.lower_limits, emb.upper_limits))


API_ROWS: list[tuple[str, str, Callable[[Ctx], Any], Any]] = [
    ("api-served-extra-metadata", "metadata.json with a key this version does not know: served as before",
     lambda c: served(c, notes="trained on a Tuesday").infer({"state": np.zeros(14)}),
     Returns(lambda r: r["actions"].shape == (4, 14) and np.isfinite(r["actions"]).all(), "a finite (4, 14) chunk")),
    ("api-nan-weights", "weights holding a NaN: the chunk is refused, never sent to a robot", nan_policy,
     Raises("NonFiniteError", "policy output", names="")),
    ("api-protocol-object", "metadata.json protocol {} (was str()-ed)", lambda c: served(c, protocol={"x": 1}),
     Raises("CheckpointError", "'protocol' must be a string", names="{input}/metadata.json")),
    ("api-legacy-stats", "a stats file without a content hash: loads, marked as such",
     lambda c: stats_file_api(c, lambda d: d.pop("content_hash")),
     Returns(lambda s: s.loaded_content_hash is None and s.fingerprint == json.loads(SAMPLE.read_text())["fingerprint"],
             "legacy stats with the frozen fingerprint")),
    ("api-msg-provenance-list", "fan/norm_stats whose provenance_json is a list (crashed dict(provenance) later)",
     lambda c: stats_message(c, provenance_json="[1, 2]"), Raises("StatsFileError", "'provenance' must be an object")),
    ("api-msg-provenance-duplicate", "fan/norm_stats whose provenance_json has a key twice",
     lambda c: stats_message(c, provenance_json='{"a": 1, "a": 2}'), Raises("StatsFileError", "appears twice")),
    ("api-msg-provenance-deep", "fan/norm_stats whose provenance_json nests 150 levels",
     lambda c: stats_message(c, provenance_json="[" * 150 + "]" * 150), Raises("StatsFileError", "nested too deeply")),
    ("api-msg-nan", "fan/norm_stats with a NaN q01", lambda c: stats_message(c, q01=float("nan")),
     Raises("StatsFileError", "non-finite")),
    ("api-msg-fingerprint", "fan/norm_stats claiming another fingerprint", lambda c: stats_message(c, fingerprint="sha256:" + "1" * 64),
     Raises("StatsFileError", "do not match the fingerprint")),
    ("api-demo-bag-control-hz-zero", "demonstration bag metadata control_hz 0 (a ZeroDivisionError traceback in train)",
     lambda c: demo_bag_with(c, control_hz=0), Raises("DemoBagError", r"control_hz 0 out of range")),
    ("api-demo-bag-horizon-text", "demonstration bag metadata horizon \"long\"",
     lambda c: demo_bag_with(c, horizon="long"), Raises("DemoBagError", r"horizon 'long' / control_hz .* are not numbers")),
    ("api-stats-plausibility-count-zero", "statistics of count 0 handed to the deploy pipeline",
     lambda c: deploy_pipeline(c, lambda d: d["action"].update(count=0)), Raises("StatsFileError", "cannot be acted under: action: count 0",
                                                                                  names="")),
    ("api-runtime-ragged-reply", "a runner whose chunk is ragged: the tick holds, nothing raises",
     lambda c: runtime_tick_with_chunk([[0.0] * 14, [0.0] * 13]),
     Returns(lambda d: d.targets is not None and d.hold.startswith("tick failed (ValueError"), "a hold at the measured position")),
]


@pytest.mark.parametrize("name, what, build, expect", [pytest.param(*row, id=row[0]) for row in API_ROWS])
def test_api_row(name, what, build, expect, tmp_path, checkpoint):
    from fan_ros.core.errors import FanError

    c = Ctx(tmp_path, checkpoint)
    if isinstance(expect, Raises):
        with pytest.raises(FanError) as info:
            build(c)
        assert type(info.value).__name__ == expect.error, f"{what}: {type(info.value).__name__}: {info.value}"
        assert re.search(expect.cause, str(info.value)), f"{what}: {info.value}"
        assert expect.names.format(input=c.input) in str(info.value), f"{what}: {info.value} does not name the input"
        assert "\n" not in str(info.value)
    else:
        result = build(c)
        assert expect.check(result), f"{what}: got {result!r}, expected {expect.what}"


# -- `fan_ros serve` over its websocket: frames and connections ---------------------------------------------------
@pytest.fixture(scope="module")
def server(checkpoint, tmp_path_factory):
    # with a key: clients on other machines must send it, loopback clients (all of these) need none
    proc = ServeProcess(checkpoint, None, tmp_path_factory.mktemp("hostile_serve") / "serve.log", "--api-key", "s3cret")
    try:
        yield proc.wait_healthy()
    finally:
        proc.stop()


def ndarray(data: bytes, dtype: Any, shape: Any) -> dict:
    """openpi's msgpack-numpy encoding of an array, with whatever the sender claims."""
    return {b"__ndarray__": True, b"data": data, b"dtype": dtype, b"shape": shape}


def pack(obj: Any) -> bytes:
    from openpi_client import msgpack_numpy

    return msgpack_numpy.packb(obj)


def obs(**fields: Any) -> bytes:
    return pack({"state": np.zeros(14), "prompt": "press_button", **fields})


FRAME_ROWS: list[tuple[str, str, Callable[[], Any], Any]] = [
    ("frame-good", "a well-formed observation", lambda: obs(), Reply()),
    ("frame-state-list", "state as a plain list of 14 floats", lambda: pack({"state": [0.1] * 14}), Reply()),
    ("frame-random", "100 random bytes", lambda: np.random.default_rng(2).bytes(100),
     ErrorFrame("not a msgpack-numpy observation")),
    ("frame-empty", "an empty binary frame", lambda: b"", ErrorFrame("not a msgpack-numpy observation")),
    ("frame-text", "a text frame", lambda: "hello", ErrorFrame("a text frame")),
    ("frame-list", "a msgpack list", lambda: pack([1, 2, 3]), ErrorFrame("observation must be a mapping")),
    ("frame-no-state", "no 'state'", lambda: pack({"prompt": "press_button"}), ErrorFrame("observation has no 'state'")),
    ("frame-state-13", "13 state values", lambda: pack({"state": np.zeros(13)}), ErrorFrame("expected 14 values")),
    ("frame-state-2d", "state of shape (2, 7)", lambda: pack({"state": np.zeros((2, 7))}), ErrorFrame("expected 14 values")),
    ("frame-state-strings", "14 strings", lambda: pack({"state": ["a"] * 14}), ErrorFrame("expected 14 real numbers")),
    ("frame-state-ragged", "a ragged nested list", lambda: pack({"state": [[1, 2], [3]]}), ErrorFrame("expected 14 values")),
    ("frame-state-nan", "NaN state", lambda: pack({"state": np.full(14, np.nan)}), ErrorFrame("non-finite")),
    ("frame-state-1e308", "1e308 in every dim (overflows float32)", lambda: pack({"state": np.full(14, 1e308)}),
     ErrorFrame("not finite")),
    ("frame-state-bools", "14 booleans (were cast to 1.0)", lambda: pack({"state": [True] * 14}), ErrorFrame("real numbers")),
    ("frame-state-complex", "complex state (the imaginary part was dropped)",
     lambda: pack({"state": ndarray(bytes(224), "<c16", [14])}), ErrorFrame("real numbers")),
    ("frame-object-array", "an object-dtype array over client bytes (segfaulted the server)",
     lambda: pack({"state": ndarray(b"\x41" * 112, "|O", [14])}), ErrorFrame("dtype object")),
    ("frame-structured-object", "a structured dtype with an object field",
     lambda: pack({"state": ndarray(b"\x41" * 112, {"names": ["a"], "formats": ["|O"]}, [14])}), ErrorFrame("refused")),
    ("frame-shape-lies", "shape (1000000,) over 8 bytes", lambda: pack({"state": ndarray(bytes(8), "<f8", [1_000_000])}),
     ErrorFrame("buffer is too small")),
    ("frame-huge-shape", "shape (2^40,) over 8 bytes", lambda: pack({"state": ndarray(bytes(8), "<f8", [1 << 40])}),
     ErrorFrame("not a msgpack-numpy observation")),
    ("frame-bad-dtype", "dtype 'nonsense'", lambda: pack({"state": ndarray(bytes(8), "nonsense", [1])}),
     ErrorFrame("not understood")),
    ("frame-deep", "arrays nested 100,000 deep", lambda: b"\x91" * 100_000 + b"\xc0", ErrorFrame("not a msgpack-numpy observation")),
    ("frame-map-claims-2e32", "a map header claiming 2^32 entries", lambda: b"\xdf\xff\xff\xff\xff",
     ErrorFrame("not a msgpack-numpy observation")),
    ("frame-int-keys", "an integer map key", lambda: pack({1: 2, "state": np.zeros(14)}), ErrorFrame("not a msgpack-numpy observation")),
    ("frame-images-list", "'images' a list", lambda: obs(images=[1, 2]), ErrorFrame("'images' must be a mapping")),
    ("frame-prompt-900k", "a 900 kB prompt (under the frame limit): ignored by a one-task model", lambda: obs(prompt="x" * 900_000),
     Reply()),
    ("frame-too-big", "one byte over the frame limit", lambda: b"\x00" * (1 + (1 << 20) + 4 * 640 * 480 * 3), Closed(1009)),
]


def exchange(url: str, frame: Any) -> tuple:
    import websockets
    import websockets.sync.client as ws
    from openpi_client import msgpack_numpy

    with ws.connect(url, max_size=None, open_timeout=30, close_timeout=5) as conn:
        conn.recv(timeout=30)  # the metadata
        conn.send(frame)
        try:
            reply = conn.recv(timeout=60)
        except websockets.ConnectionClosed as closed:
            return ("closed", closed.rcvd.code if closed.rcvd else None)
        if isinstance(reply, str):
            try:
                conn.recv(timeout=30)
                code = None
            except websockets.ConnectionClosed as closed:
                code = closed.rcvd.code if closed.rcvd else None
            return ("error", reply, code)
        return ("reply", msgpack_numpy.unpackb(reply))


@pytest.mark.parametrize("name, what, build, expect", [pytest.param(*row, id=row[0]) for row in FRAME_ROWS])
def test_frame_row(name, what, build, expect, server):
    got = exchange(server.url, build())
    if isinstance(expect, Reply):
        assert got[0] == "reply", f"{what}: {got}"
        assert got[1]["actions"].shape == expect.shape and np.isfinite(got[1]["actions"]).all()
    elif isinstance(expect, ErrorFrame):
        assert got[0] == "error", f"{what}: {got!r:.300}"
        _, text, code = got
        assert text.startswith("error: ") and "\n" not in text and "Traceback" not in text and ".py" not in text, text
        assert re.search(expect.cause, text), f"{what}: {text!r} does not say {expect.cause!r}"
        assert code == 1011, f"{what}: closed with {code}"
    else:
        assert got == ("closed", expect.code), f"{what}: {got!r:.300}"
    assert server.proc.poll() is None and server.healthy(), f"{what}: the server died\n{server.output()}"


def conn_header_claims_2e62(server) -> Any:
    """A raw frame header announcing 2^62 payload bytes, and no payload: refused on the header alone."""
    with socket.create_connection(("127.0.0.1", server.port), timeout=30) as sock:
        from fan_ros.policy.rawsocket import binary_frame_header, close_code, handshake

        rest = handshake(sock, server.port)
        sock.sendall(binary_frame_header(1 << 62))
        return close_code(sock, rest)


def conn_fragments_past_the_limit(server) -> Any:
    """A message sent as 64 KiB fragments adding up past the frame limit."""
    import websockets
    import websockets.sync.client as ws

    with ws.connect(server.url, max_size=None, open_timeout=30) as conn:
        conn.recv(timeout=30)
        try:
            conn.send(iter([b"\x00" * 65536] * 200))  # 13 MB, the limit is 4.7 MB
            conn.recv(timeout=60)
        except websockets.ConnectionClosed as closed:
            return closed.rcvd.code if closed.rcvd else None
    return "not closed"


def conn_idle_crowd(server) -> Any:
    """40 connections that say nothing (half an HTTP request, or a websocket that never sends) while a robot asks."""
    import websockets.sync.client as ws

    half_open = [socket.create_connection(("127.0.0.1", server.port), timeout=30) for _ in range(20)]
    try:
        for sock in half_open:
            sock.sendall(b"GET / HTTP/1.1\r\nHost: x\r\n")  # and never the rest
        idle = [ws.connect(server.url, max_size=None, open_timeout=30) for _ in range(20)]
        try:
            return exchange(server.url, obs())[0]
        finally:
            for conn in idle:
                conn.close()
    finally:
        for sock in half_open:
            sock.close()


def conn_leaves_mid_request(server) -> Any:
    """Clients that send a request and hang up at once, then a robot's request."""
    import websockets.sync.client as ws

    for _ in range(5):
        conn = ws.connect(server.url, max_size=None, open_timeout=30)
        conn.recv(timeout=30)
        conn.send(obs())
        conn.socket.close()  # no close handshake
    return exchange(server.url, obs())[0]


def conn_plain_http(server) -> Any:
    """A plain HTTP GET / (no upgrade): an HTTP error status, nothing else."""
    import urllib.error
    import urllib.request

    try:
        urllib.request.urlopen(f"http://127.0.0.1:{server.port}/", timeout=30)
    except urllib.error.HTTPError as exc:
        return exc.code
    return 200


def conn_wrong_key_from_loopback(server) -> Any:
    """A wrong Api-Key from this machine: loopback clients need none, so it is served."""
    from openpi_client.websocket_client_policy import WebsocketClientPolicy

    return WebsocketClientPolicy(host=server.url, api_key="wrong").infer({"state": np.zeros(14)})["actions"].shape


def conn_over_the_cap(server) -> Any:
    """MAX_CONNECTIONS open connections: one more is answered 503 before anything is read from it; once they
    close, a robot is served."""
    import websockets.exceptions
    import websockets.sync.client as ws

    from fan_ros.policy.serving import MAX_CONNECTIONS

    held = [ws.connect(server.url, max_size=None, open_timeout=30) for _ in range(MAX_CONNECTIONS)]
    try:
        for conn in held:
            conn.recv(timeout=30)  # the metadata: each one is being served
        try:
            ws.connect(server.url, max_size=None, open_timeout=30).close()
            refused = 101
        except websockets.exceptions.InvalidStatus as exc:
            refused = exc.response.status_code
    finally:
        for conn in held:
            conn.close()
    time.sleep(0.5)  # (the server counts a connection closed once its handler has returned)
    return refused, exchange(server.url, obs())[0]


CONN_ROWS = [
    ("conn-over-the-cap", "one connection more than the server takes", conn_over_the_cap, (503, "reply")),
    ("conn-header-claims-2e62", "a frame header announcing 2^62 bytes", conn_header_claims_2e62, 1009),
    ("conn-fragments-past-limit", "fragments adding up past the frame limit", conn_fragments_past_the_limit, 1009),
    ("conn-idle-crowd", "40 silent connections while a robot asks", conn_idle_crowd, "reply"),
    ("conn-leave-mid-request", "5 clients hanging up mid-request, then a robot", conn_leaves_mid_request, "reply"),
    ("conn-plain-http", "GET / without an upgrade", conn_plain_http, 426),
    ("conn-wrong-key-loopback", "a wrong Api-Key from loopback", conn_wrong_key_from_loopback, (4, 14)),
]


@pytest.mark.parametrize("name, what, run, expected", [pytest.param(*row, id=row[0]) for row in CONN_ROWS])
def test_connection_row(name, what, run, expected, server):
    assert run(server) == expected, what
    assert server.proc.poll() is None and server.healthy(), f"{what}: the server died\n{server.output()}"


def test_the_server_logged_no_traceback_and_stops_on_sigterm(server):
    """Every refusal above was a one-line log entry, not a traceback; SIGTERM still stops it."""
    log = server.log.read_text(errors="replace")
    assert "failed: error:" in log and "Traceback" not in log, log[-3000:]
    server.proc.terminate()
    assert server.proc.wait(timeout=30) == 0 and "fan_ros serve: stopped" in server.log.read_text()


def test_the_table_has_at_least_sixty_rows_of_every_kind():
    counts = {"cli": len(CLI_ROWS), "api": len(API_ROWS), "frames": len(FRAME_ROWS), "connections": len(CONN_ROWS)}
    assert sum(counts.values()) >= 60 and all(counts.values()), counts
    ids = [_row_values(row)[0] for row in CLI_ROWS] + [r[0] for r in API_ROWS + FRAME_ROWS + CONN_ROWS]
    assert len(ids) == len(set(ids)), "row ids must be unique"
