"""Decoding many messages of one type at numpy speed, with rosbags as the reference decoder.

A topic's messages nearly always share one layout: the same joint names, frame id, array lengths. Only the
header stamp and the numbers change. `BatchDecoder` learns a layout from one message with rosbags: it
re-serializes the decoded message with sentinel numbers in every float array (and the stamp) to find where
they sit, and keeps the bytes everywhere else as a template. A message of the same length whose bytes equal
the template outside those regions has, by construction, the same names, lengths and other fields, so its
arrays are read straight from the bytes. Any other message is decoded by rosbags, one by one. A layout whose
re-serialization differs from the original bytes in anything but padding is never used: those messages all
take the rosbags path. Alignment padding and trailing bytes, which carry no value
(rmw_fastrtps leaves junk there), are ignored. Results are identical either way; only the speed differs.
Measured (bench/fastdecode_vs_rosbags.py): 20-22x faster than rosbags on a list of payloads, 23-45x on whole
MCAP chunks (decode_buffer); under 2x rosbags' time where no two messages share a layout.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from rosbags.typesys.store import Typestore

from .typestore import deserialize_cdr

__all__ = ["BatchDecoder", "DecodedGroup"]

_FLOAT_KINDS = {np.dtype(np.float64), np.dtype(np.float32)}
#: Layouts learned per message length at most; past that (e.g. names shuffled in every message) use rosbags.
MAX_LAYOUTS_PER_LENGTH = 4


@dataclass(frozen=True)
class DecodedGroup:
    """Messages `indices` of a batch that share one decoded message `msg` except for the numbers in `arrays`."""

    indices: np.ndarray
    msg: Any
    arrays: dict[str, np.ndarray]  # field -> (len(indices), n) float64


@dataclass(frozen=True)
class _Layout:
    template: np.ndarray  # uint8 (length,)
    fixed: tuple[tuple[int, int], ...]  # [start, stop) byte ranges that must equal the template
    fields: dict[str, tuple[int, int, np.dtype]]  # field -> (byte offset, count, dtype with byte order)
    msg: Any


class BatchDecoder:
    """Decodes batches of one message type, reading the float arrays `fields` at numpy speed."""

    def __init__(self, store: Typestore, typename: str, fields: Sequence[str]) -> None:
        self.store = store
        self.typename = typename
        self.fields = tuple(fields)
        self._layouts: dict[int, list[_Layout | None]] = {}
        self.fast = 0
        self.slow = 0

    def _learn(self, data: bytes) -> _Layout | None:
        store, typename = self.store, self.typename
        msg = deserialize_cdr(store, data, typename)
        little = data[1] == 1  # CDR encapsulation: 0x0001 little endian, 0x0000 big endian
        # re-encoded in the message's own byte order (rosbags writes little endian by default, against which a
        # big-endian message differs everywhere and would never get a layout)
        canonical = bytes(store.serialize_cdr(msg, typename, little_endian=little))
        if len(canonical) > len(data):
            return None
        # Bytes that do not survive a decode/encode round trip carry no field value: alignment padding (rosbags
        # writes zeros, rmw_fastrtps leaves whatever was in its buffer) and trailing bytes after the last field.
        # Their positions follow from the layout, so they are "don't care" for every message of this layout.
        # Anything else that differs means a writer we do not understand: only rosbags may read it.
        original = np.frombuffer(data, dtype=np.uint8)
        reencoded = np.frombuffer(canonical, dtype=np.uint8)
        variable = np.zeros(len(data), dtype=bool)
        differs = np.flatnonzero(original[: len(canonical)] != reencoded)
        if np.any(reencoded[differs] != 0):
            return None
        variable[differs] = True
        variable[len(canonical):] = True
        rng = np.random.default_rng(len(data))
        probe = msg
        sentinels: dict[str, bytes] = {}
        fields: dict[str, tuple[int, int, np.dtype]] = {}
        names = [f.name for f in dataclasses.fields(msg)]
        for name in names:
            value = getattr(msg, name)
            if isinstance(value, np.ndarray) and value.dtype in _FLOAT_KINDS and value.ndim == 1 and value.size:
                sentinel = rng.uniform(1.0, 2.0, value.size).astype(value.dtype)
                probe = dataclasses.replace(probe, **{name: sentinel})
                dtype = value.dtype.newbyteorder("<" if little else ">")
                sentinels[name] = sentinel.astype(dtype).tobytes()
                fields[name] = (-1, value.size, dtype)
        if "header" in names:
            stamp = dataclasses.replace(msg.header.stamp, sec=0x5A3B2C1D, nanosec=0x1F2E3D4C)
            probe = dataclasses.replace(probe, header=dataclasses.replace(msg.header, stamp=stamp))
            sentinels["header.stamp"] = (np.array([0x5A3B2C1D], "<i4" if little else ">i4").tobytes()
                                         + np.array([0x1F2E3D4C], "<u4" if little else ">u4").tobytes())
        probed = bytes(store.serialize_cdr(probe, typename, little_endian=little))
        if len(probed) != len(canonical):
            return None
        for name, pattern in sentinels.items():
            offset = probed.find(pattern)
            if offset < 0 or probed.find(pattern, offset + 1) >= 0:
                return None  # not found or ambiguous: do not guess
            variable[offset : offset + len(pattern)] = True
            if name in fields:
                fields[name] = (offset, fields[name][1], fields[name][2])
        if any(f not in fields for f in self.fields if getattr(msg, f).size):
            return None
        template = np.frombuffer(data, dtype=np.uint8).copy()
        edges = np.flatnonzero(np.diff(np.concatenate([[1], variable.astype(np.int8), [1]])))
        fixed = tuple((int(a), int(b)) for a, b in zip(edges[::2], edges[1::2]))  # runs of non-variable bytes
        return _Layout(template, fixed, fields, msg)

    def _slow(self, data: bytes, index: np.ndarray) -> DecodedGroup:
        """Message `index` (an array of one) decoded by rosbags."""
        msg = deserialize_cdr(self.store, data, self.typename)
        self.slow += 1
        arrays = {f: np.asarray(getattr(msg, f), dtype=np.float64)[None, :] for f in self.fields}
        return DecodedGroup(index, msg, arrays)

    def decode(self, datas: Sequence[bytes]) -> list[DecodedGroup]:
        """Groups covering every message of the batch (each index exactly once)."""
        groups: list[DecodedGroup] = []
        lengths = np.fromiter(map(len, datas), dtype=np.int64, count=len(datas))
        unique = np.unique(lengths)
        for length in unique:
            members = np.flatnonzero(lengths == length) if len(unique) > 1 else np.arange(len(datas))
            joined = b"".join(datas) if len(unique) == 1 else b"".join(datas[i] for i in members)
            matrix = np.frombuffer(joined, dtype=np.uint8).reshape(len(members), int(length))
            self._decode_rows(matrix, members, lambda i: datas[i], groups)
        return groups

    def decode_buffer(self, buffer: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> list[DecodedGroup]:
        """Like `decode`, for messages lying in one uint8 buffer (a decompressed MCAP chunk): message i is
        `buffer[starts[i] : starts[i] + lengths[i]]`. Messages of one length at a constant stride (a topic's
        records between the same other records) are compared in place, without a copy."""
        groups: list[DecodedGroup] = []
        unique = np.unique(lengths)
        for length in unique:
            length = int(length)
            members = np.flatnonzero(lengths == length) if len(unique) > 1 else np.arange(len(lengths))
            at = starts[members]
            steps = np.diff(at)
            if len(at) > 1 and steps[0] >= length and np.all(steps == steps[0]):
                matrix = np.lib.stride_tricks.as_strided(buffer[at[0]:], shape=(len(at), length),
                                                         strides=(int(steps[0]), 1), writeable=False)
            else:
                matrix = buffer[at[:, None] + np.arange(length)]
            self._decode_rows(matrix, members, lambda i: buffer[starts[i] : starts[i] + length].tobytes(), groups)
        return groups

    def _decode_rows(self, matrix: np.ndarray, members: np.ndarray, data_of, groups: list[DecodedGroup]) -> None:
        """Decode the messages `members` of one length, one per row of `matrix`; `data_of(i)` gives message
        i's bytes for learning a layout or the rosbags path."""
        length = matrix.shape[1]
        pending = members
        layouts = self._layouts.setdefault(int(length), [])
        rows = np.arange(len(members))
        while pending.size:
            for layout in layouts:
                if layout is None:
                    continue
                block = matrix[rows] if len(rows) != len(members) else matrix
                ok = np.ones(len(rows), dtype=bool)
                for start, stop in layout.fixed:  # each run compared as one raw-bytes value (memcmp speed)
                    width = f"V{stop - start}"
                    ok &= (block[:, start:stop].view(width) == layout.template[start:stop].view(width)).reshape(-1)
                if ok.any():
                    sel = rows[ok]
                    every = len(sel) == len(members)  # all rows (the usual case): slices, not fancy indexing
                    arrays = {}
                    for f in self.fields:
                        if f in layout.fields:
                            offset, count, dtype = layout.fields[f]
                            span = slice(offset, offset + count * dtype.itemsize)
                            raw = np.ascontiguousarray(matrix[:, span] if every else matrix[sel, span])
                            # `raw` is a fresh copy: a float64 view of it needs no second one
                            arrays[f] = raw.view(dtype).astype(np.float64, copy=False).reshape(len(sel), count)
                        else:
                            arrays[f] = np.zeros((len(sel), 0))
                    groups.append(DecodedGroup(members[sel], layout.msg, arrays))
                    self.fast += len(sel)
                    rows, pending = rows[~ok], pending[~ok]
                if not pending.size:
                    break
            if not pending.size:
                break
            # what is left matches none of the layouts
            if len(layouts) < MAX_LAYOUTS_PER_LENGTH:
                layouts.append(self._learn(data_of(pending[0])))
                if layouts[-1] is not None:
                    continue
                # rosbags for the message no layout can be learned from; the rest get another chance at one
                groups.append(self._slow(data_of(pending[0]), pending[:1]))
                rows, pending = rows[1:], pending[1:]
                continue
            # no more layouts for this length: rosbags for all the rest at once (comparing them again for each
            # message, as this once did, made a batch without a shared layout quadratic: 100x rosbags at 4000)
            groups.extend(self._slow(data_of(pending[k]), pending[k : k + 1]) for k in range(len(pending)))
            break
