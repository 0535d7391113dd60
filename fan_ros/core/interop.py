"""Statistics in the formats of the peers, both ways.

- openpi: `norm_stats.json` = {"norm_stats": {"state"|"actions": {"mean", "std", "q01", "q99"}}}; openpi's
  quantile normalization uses the same eps (1e-6), so a FAN file exported there defines the same coordinates.
- LeRobot: `meta/stats.json` = {"observation.state"|"action": {"min", "max", "mean", "std", "count", "q01", "q99"}}.
  LeRobot's QUANTILES mode computes 2 (x - q01) / (q99 - q01) - 1, with its eps (1e-8) only where q99 == q01; FAN
  adds 1e-6 to every width. So the export writes the q99 that makes LeRobot's denominator FAN's (`lerobot_q99`)
  and keeps FAN's own q99 beside it under `fan_ros_q99`, which the import restores (same fingerprint).

Neither file names the dimensions. openpi's are in the embodiment's order. LeRobot's are in the order of the
dataset's feature names (meta/info.json): pass `columns` (the dataset's names per key, read by
fan_ros.bagio.lerobot.dataset_columns) and every vector is mapped by name, on import, export and comparison;
without it they are taken in the embodiment's order. The dimension count must match. openpi files carry no
min/max/count: import sets them from q01/q99 and count 0 and says so in the provenance, so nothing invented
passes as measured.
"""

from __future__ import annotations

from typing import Any, Mapping, Sequence

import numpy as np

from .embodiment import by_name
from .errors import DimensionError, NonFiniteError, StatsFileError
from .normalizer import DEFAULT_EPS
from .statistics import KeyStats
from .stats_file import NormStats

__all__ = ["to_openpi", "from_openpi", "to_lerobot", "from_lerobot", "lerobot_q99", "compare_assets", "column_order", "Columns",
           "OPENPI_KEYS",
           "LEROBOT_KEYS", "LEROBOT_FAN_Q99"]

#: Our key -> the peer's key.
OPENPI_KEYS = {"state": "state", "action": "actions"}
LEROBOT_KEYS = {"state": "observation.state", "action": "action"}
#: FAN's own q99 in an exported LeRobot stats.json, beside the q99 LeRobot reads. A list of numbers because LeRobot
#: turns every field of a feature's statistics into a tensor (a string would break its loader), and not named
#: q<digits>, so LeRobot's aggregate_stats (run by its dataset writer on every save_episode) drops it: a stats.json
#: LeRobot rewrote no longer claims to be fan_ros's export.
LEROBOT_FAN_Q99 = "fan_ros_q99"
#: How far around q01 + width + eps `lerobot_q99` looks for the best float (in ulps); one or two always suffice.
_Q99_SEARCH_ULPS = 4


def _floats(values: np.ndarray) -> list[float]:
    return [float(v) for v in values]


def to_openpi(stats: NormStats) -> dict[str, Any]:
    return {
        "norm_stats": {
            OPENPI_KEYS[key]: {f: _floats(getattr(stats.key(key), f)) for f in ("mean", "std", "q01", "q99")}
            for key in ("state", "action")
        }
    }


def lerobot_q99(q01: np.ndarray, q99: np.ndarray, eps: float) -> np.ndarray:
    """The q99 to write for LeRobot: the float c nearest q01 + (q99 - q01 + eps) for which LeRobot's float64
    denominator c - q01 comes closest to FAN's q99 - q01 + eps (the normalizer's own rounding of it).

    Equal whenever some float c gives that difference, so LeRobot's formula then returns FAN's values bit for bit
    (same operations in the same order, forward and inverse). It cannot be equal when |q01| is much larger than
    the width: every difference c - q01 is then a multiple of q01's ulp and FAN's denominator need not be (a
    constant joint at 1.2 rad: 1e-6 is not a multiple of 2^-52); the nearest one is then off by at most one ulp
    of max(|q01|, |q99|), which moves a normalized value n by at most (n + 1) ulp / (width + eps), what moving
    q99 by one ulp in FAN's own file would do (2e-10 relative for that joint, where its values sit at q01)."""
    target = q99 - q01 + eps  # FAN's denominator, rounded as QuantileNormalizer rounds it
    start = q01 + target
    best, error = start, np.abs((start - q01) - target)
    for direction in (np.inf, -np.inf):
        candidate = start
        for _ in range(_Q99_SEARCH_ULPS):
            candidate = np.nextafter(candidate, direction)
            candidate_error = np.abs((candidate - q01) - target)
            closer = candidate_error < error
            best, error = np.where(closer, candidate, best), np.where(closer, candidate_error, error)
    return best


#: A dataset's feature names per key ("state", "action"), in its column order.
Columns = Mapping[str, Sequence[str]]


def column_order(names: Sequence[str], file_names: Sequence[str], where: str) -> np.ndarray:
    """For each of `names`, its index among `file_names` (the same names in a file's order); DimensionError naming
    `where` and the names that do not map when the two are not one set of distinct names."""
    unknown = [n for n in file_names if n not in set(names)]
    if unknown or len(file_names) != len(names):
        raise DimensionError(f"{where}: names {list(file_names)} are not {list(names)} in some order (unknown {unknown})")
    return by_name(file_names, np.arange(len(file_names)), names, where).astype(np.intp)


def to_lerobot(stats: NormStats, columns: Columns | None = None) -> dict[str, Any]:
    """LeRobot's stats.json for `stats`: LeRobot's QUANTILES mode gives FAN's normalized values from it (see
    `lerobot_q99`); min, max, mean, std and q01 are FAN's own numbers. With `columns`, each vector is written in
    the dataset's column order (mapped by name); without, in the statistics' own order."""
    out: dict[str, Any] = {}
    for key in ("state", "action"):
        k = stats.key(key)
        fields = {f: getattr(k, f) for f in ("min", "max", "mean", "std", "q01")}
        fields.update(q99=lerobot_q99(k.q01, k.q99, stats.eps), **{LEROBOT_FAN_Q99: k.q99})
        if columns is not None:  # file position j holds the statistics' dim order[j]
            order = column_order(columns[key], k.names, f"{LEROBOT_KEYS[key]} columns")
            fields = {f: v[order] for f, v in fields.items()}
        out[LEROBOT_KEYS[key]] = {**{f: _floats(v) for f, v in fields.items()}, "count": [k.count]}
    return out


def _vector(data: Mapping[str, Any], field: str, where: str, dim: int) -> np.ndarray:
    if field not in data:
        raise StatsFileError(f"{where}: '{field}' is missing")
    values = data[field]
    if not isinstance(values, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                               for v in np.asarray(values, dtype=object).reshape(-1)):
        raise StatsFileError(f"{where}.{field}: must be a list of numbers")
    try:
        arr = np.asarray(values, dtype=np.float64).reshape(-1)
    except ValueError:  # ragged nesting
        raise StatsFileError(f"{where}.{field}: must be a list of numbers") from None
    if arr.shape != (dim,):
        raise DimensionError(f"{where}.{field}: {arr.size} values, but the embodiment has {dim} dimensions")
    return arr


def _entry(data: Mapping[str, Any], peer: str, where: str) -> Mapping[str, Any]:
    if peer not in data:
        raise StatsFileError(f"{where} is missing")
    if not isinstance(data[peer], Mapping):
        raise StatsFileError(f"{where} must be an object, not {type(data[peer]).__name__}")
    return data[peer]


def _key_stats(where: str, *args: Any) -> KeyStats:
    """KeyStats(*args), with what makes them meaningless (negative std, q01 > q99, NaN) naming the file and key."""
    try:
        return KeyStats(*args)
    except (DimensionError, NonFiniteError) as exc:
        raise StatsFileError(f"{where}: {exc}") from None


def _names_for(names: Sequence[str] | Mapping[str, Sequence[str]], key: str) -> tuple[str, ...]:
    return tuple(names[key]) if isinstance(names, Mapping) else tuple(names)


def from_openpi(data: Any, names: Sequence[str] | Mapping[str, Sequence[str]], source: str, protocol: str = "FAN") -> NormStats:
    """An openpi norm_stats.json as NormStats; `names` per key (or one list for both)."""
    if not isinstance(data, Mapping) or not isinstance(data.get("norm_stats"), Mapping):
        raise StatsFileError(f"{source}: not an openpi norm_stats.json (no 'norm_stats' object)")
    keys = {}
    for key, peer in OPENPI_KEYS.items():
        where = f"{source}: norm_stats.{peer}"
        entry = _entry(data["norm_stats"], peer, where)
        key_names = _names_for(names, key)
        dim = len(key_names)
        q01, q99 = _vector(entry, "q01", where, dim), _vector(entry, "q99", where, dim)
        keys[key] = _key_stats(where, key_names, q01, q99, _vector(entry, "mean", where, dim), _vector(entry, "std", where, dim),
                               q01, q99, 0)
    return NormStats(
        keys["action"], keys["state"], protocol,
        {"imported_from": "openpi", "source": source, "note": "openpi stores no min/max/count: set to q01/q99 and 0"},
        DEFAULT_EPS,
    )


def _lerobot_own_quantiles_note(peer: str, names: Sequence[str], q01: np.ndarray, q99: np.ndarray) -> str:
    """What importing LeRobot's own q01/q99 (no fan_ros_q99) changes: FAN adds eps to each width, LeRobot does not."""
    width = q99 - q01
    constant = [n for n, w in zip(names, width) if w == 0]
    varying = width > 0
    note = (f"{peer}: LeRobot's own q01/q99 (no {LEROBOT_FAN_Q99}: not a fan_ros export, or rewritten by LeRobot); "
            f"FAN normalizes with q99 - q01 + {DEFAULT_EPS:g}, LeRobot with q99 - q01")
    if varying.any():
        worst = int(np.argmax(np.where(varying, DEFAULT_EPS / (width + DEFAULT_EPS), -1.0)))
        note += (f", so values LeRobot maps into [-1, 1] differ by up to {2 * DEFAULT_EPS / (width[worst] + DEFAULT_EPS):.3g} "
                 f"here ({names[worst]})")
    if constant:
        note += f"; constant dims {constant}: LeRobot divides by its eps 1e-8 there, 100x FAN's scale"
    return note


def from_lerobot(data: Any, names: Sequence[str] | Mapping[str, Sequence[str]], source: str, protocol: str = "FAN",
                 columns: Columns | None = None) -> NormStats:
    """A LeRobot stats.json as NormStats in the order of `names` (other features in the file are ignored). With
    `columns` (the dataset's feature names per key) each vector is mapped by name; without, taken in `names`' order.
    A fan_ros export comes back exactly (FAN's q99 from fan_ros_q99, checked against the q99 LeRobot reads); any
    other file's q01/q99 are taken as written, and the provenance says how FAN's values then differ from LeRobot's."""
    if not isinstance(data, Mapping):
        raise StatsFileError(f"{source}: not a LeRobot stats.json (expected an object)")
    keys = {}
    restored, differs = [], {}
    for key, peer in LEROBOT_KEYS.items():
        where = f"{source}: {peer}"
        entry = _entry(data, peer, where)
        key_names = _names_for(names, key)
        file_names = tuple(columns[key]) if columns is not None else key_names
        dim = len(file_names)
        count = entry.get("count", 0)  # LeRobot writes [n]
        count = count[0] if isinstance(count, list) and len(count) == 1 else count
        if isinstance(count, bool) or not isinstance(count, int) or not 0 <= count < 2**63:
            raise StatsFileError(f"{where}.count: must be a sample count (an integer >= 0, or a list of one), not {count!r}")
        fields = {f: _vector(entry, f, where, dim) for f in ("q01", "q99", "mean", "std", "min", "max")}
        if LEROBOT_FAN_Q99 in entry:
            fan_q99 = _vector(entry, LEROBOT_FAN_Q99, where, dim)
            written = lerobot_q99(fields["q01"], fan_q99, DEFAULT_EPS)
            edited = [n for n, a, b in zip(file_names, fields["q99"], written) if a != b]
            if edited:
                raise StatsFileError(f"{where}.q99: differs from what fan_ros exports for its q01 and {LEROBOT_FAN_Q99} in "
                                     f"{edited} (edited after export?); export the frozen file again")
            fields["q99"] = fan_q99
            restored.append(peer)
        if columns is not None:
            order = column_order(key_names, file_names, f"{where} columns")
            fields = {f: v[order] for f, v in fields.items()}
        if LEROBOT_FAN_Q99 not in entry:
            differs[key] = _lerobot_own_quantiles_note(peer, key_names, fields["q01"], fields["q99"])
        keys[key] = _key_stats(where, key_names, fields["q01"], fields["q99"], fields["mean"], fields["std"],
                               fields["min"], fields["max"], count)
    provenance: dict[str, Any] = {"imported_from": "lerobot", "source": source}
    if columns is not None:
        provenance["dimensions"] = "mapped by the dataset's feature names"
    if restored:
        provenance["q99_restored_from"] = [f"{peer}.{LEROBOT_FAN_Q99}" for peer in restored]
    if differs:
        provenance["differs_from_lerobot"] = differs  # `stats import` prints these
    return NormStats(keys["action"], keys["state"], protocol, provenance, DEFAULT_EPS)


def compare_assets(stats: NormStats, data: Any, fmt: str, columns: Columns | None = None) -> list[str]:
    """Every difference between `stats` and a peer's statistics file `data` ('openpi' or 'lerobot'), one line
    each naming the key, field and dimension; [] when the file holds exactly these numbers (as exported). A
    LeRobot file's vectors are compared by name when `columns` gives the dataset's feature names."""
    expected = to_openpi(stats)["norm_stats"] if fmt == "openpi" else to_lerobot(stats, columns)
    if fmt == "openpi":
        if not isinstance(data, Mapping) or not isinstance(data.get("norm_stats"), Mapping):
            return ["not an openpi norm_stats.json (no 'norm_stats' object)"]
        data = data["norm_stats"]
    elif not isinstance(data, Mapping):
        return ["not a LeRobot stats.json (expected an object)"]
    out: list[str] = []
    for key, fields in expected.items():
        ours = "state" if key in ("state", "observation.state") else "action"
        names = tuple(columns[ours]) if columns is not None and fmt == "lerobot" else stats.key(ours).names
        if key not in data or not isinstance(data[key], Mapping):
            out.append(f"{key}: missing")
            continue
        for field, values in fields.items():
            if field == "count":
                continue  # bookkeeping, not a coordinate
            if field not in data[key]:
                why = (" (LeRobot's dataset writer drops it when it rewrites meta/stats.json on save_episode: export "
                       "again after recording)") if field == LEROBOT_FAN_Q99 else ""
                out.append(f"{key}.{field}: missing{why}")
                continue
            try:
                theirs = np.asarray(data[key][field], dtype=np.float64).reshape(-1)
            except (TypeError, ValueError):
                out.append(f"{key}.{field}: not numbers")
                continue
            if theirs.shape != (len(values),):
                out.append(f"{key}.{field}: {theirs.size} values, expected {len(values)}")
                continue
            for i in np.flatnonzero(theirs != np.asarray(values)):
                out.append(f"{key}.{field}[{names[i]}]: {theirs[i]!r} in the assets, {values[i]!r} expected")
    return out
