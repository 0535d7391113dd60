#!/usr/bin/env python3
"""Does fan_ros/bagio/fastdecode.py earn its place beside rosbags' own CDR deserializer? (issue 12, item 6)

One bag, made once and cached under build/bench/ by bench/stats_throughput.py's make_bag: N HybridAction
messages on `teleop/action` and N 14-name JointState messages on `joint_states`. The same message bytes are
decoded, in memory, by:
  rosbags     deserialize_cdr with the project's typestore (fan_ros/bagio/typestore.py), one message at a time,
              keeping the field the statistics need (JointState.position, HybridAction.values) as a row
  batch       fastdecode.BatchDecoder.decode over the list of payloads (a fresh decoder each repeat, so learning
              the layout is timed too): what the per-message path of fan_ros/bagio/samples.py calls
  chunk       BatchDecoder.decode_buffer over each decompressed MCAP chunk (fan_ros/bagio/chunks.py): what
              `stats compute` on a bare .mcap calls
and each must give rosbags' rows exactly (checked, as are the decoded names). Then the whole read, file to
rows, both ways: the mcap library's iter_messages + rosbags, against extract_samples (chunks + fastdecode).
Last, the fallback: JointStates whose names are shuffled in every message (no shared layout), where fastdecode
hands every message to rosbags; its cost over rosbags alone is the price of trying. Medians of --repeats runs,
each repeat timing every variant in turn (the machine is shared).

    python bench/fastdecode_vs_rosbags.py [--messages 100000] [--repeats 3] [--workdir build/bench]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mcap.reader import make_reader  # noqa: E402

from fan_ros.bagio.chunks import chunk_plan, iter_chunks  # noqa: E402
from fan_ros.bagio.fastdecode import BatchDecoder  # noqa: E402
from fan_ros.bagio.samples import extract_samples  # noqa: E402
from fan_ros.bagio.typestore import deserialize_cdr, fan_typestore  # noqa: E402
from fan_ros.config import load_embodiment  # noqa: E402
from stats_throughput import make_bag  # noqa: E402  (the same bag as the throughput bench, at another size)

TOPICS = {"joint_states": ("sensor_msgs/msg/JointState", "position", "name"),
          "teleop/action": ("fan_ros_msgs/msg/HybridAction", "values", "names")}


def payloads(bag: Path) -> dict[str, list[bytes]]:
    out: dict[str, list[bytes]] = {t: [] for t in TOPICS}
    with open(bag, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=list(TOPICS), log_time_order=False):
            out[channel.topic].append(message.data)
    return out


def chunk_payloads(bag: Path) -> dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]]:
    """Per topic, (buffer, starts, lengths) of its messages in each decompressed chunk (file order)."""
    plan = chunk_plan(bag, list(TOPICS), ordered=False)
    assert plan is not None, f"{bag}: not readable a chunk at a time"
    ids = {channel.topic: cid for cid, channel in plan.channels.items()}
    out: dict[str, list] = {t: [] for t in TOPICS}
    for chunk in iter_chunks(plan):
        for topic in TOPICS:
            mine = chunk.channel == ids[topic]
            out[topic].append((chunk.buffer, chunk.data_start[mine], chunk.data_length[mine]))
    return out


def rosbags_rows(store, datas: list[bytes], typename: str, field: str, names_field: str) -> tuple[np.ndarray, list]:
    """Rows in message order, and each message's names (as a tuple: the messages themselves are not kept, as a
    reader keeps none; holding 400k of them made the garbage collector cost rosbags 2-3x)."""
    rows, names = [], []
    for data in datas:
        msg = deserialize_cdr(store, data, typename)
        rows.append(getattr(msg, field))
        names.append(tuple(getattr(msg, names_field)))
    return np.array(rows, dtype=np.float64), names


def grouped_rows(groups, n: int, field: str, names_field: str) -> tuple[np.ndarray, list]:
    """Rows in message order from BatchDecoder groups, and each message's names."""
    width = next(g.arrays[field].shape[1] for g in groups)
    rows, names = np.empty((n, width)), [()] * n
    for g in groups:
        rows[g.indices] = g.arrays[field]
        group_names = tuple(getattr(g.msg, names_field))
        for i in g.indices:
            names[i] = group_names
    return rows, names


def batch_rows(store, datas, typename, field, names_field):
    return grouped_rows(BatchDecoder(store, typename, (field,)).decode(datas), len(datas), field, names_field)


def chunk_rows(store, chunks, typename, field, names_field):
    decoder, parts = BatchDecoder(store, typename, (field,)), []
    for buffer, starts, lengths in chunks:
        parts.append(grouped_rows(decoder.decode_buffer(buffer, starts, lengths), len(starts), field, names_field)[0])
    return np.concatenate(parts), decoder


def mcap_and_rosbags(store, bag: Path) -> dict[str, np.ndarray]:
    rows: dict[str, list] = {t: [] for t in TOPICS}
    with open(bag, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(topics=list(TOPICS), log_time_order=True):
            typename, field, _ = TOPICS[channel.topic]
            rows[channel.topic].append(getattr(deserialize_cdr(store, message.data, typename), field))
    return {t: np.array(r) for t, r in rows.items()}


def shuffled_joint_states(n: int, names: list[str]) -> list[bytes]:
    store = fan_typestore()
    types = store.types
    header = types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="")
    rng = np.random.default_rng(5)
    out = []
    for _ in range(n):
        order = rng.permutation(len(names))
        msg = types["sensor_msgs/msg/JointState"](header=header, name=[names[k] for k in order], position=rng.normal(size=14),
                                                  velocity=np.zeros(0), effort=np.zeros(0))
        out.append(bytes(store.serialize_cdr(msg, "sensor_msgs/msg/JointState")))
    return out


def timed(fn):
    t = time.perf_counter()
    result = fn()
    return time.perf_counter() - t, result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--messages", type=int, default=100_000, help="messages per topic (default 100000: 200k in all)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--shuffled", type=int, default=20_000, help="JointStates with shuffled names (default 20000)")
    parser.add_argument("--workdir", default=str(ROOT / "build" / "bench"))
    args = parser.parse_args()
    embodiment = load_embodiment()
    store = fan_typestore()
    bag = Path(args.workdir) / f"fastdecode_{args.messages}.mcap"
    make_bag(bag, args.messages)
    datas, chunks = payloads(bag), chunk_payloads(bag)
    count = sum(map(len, datas.values()))

    times: dict[str, list[float]] = {k: [] for k in ("rosbags", "batch", "chunk", "read rosbags", "read fan_ros")}
    for _ in range(args.repeats):
        results = {}
        for variant, decode in (("rosbags", rosbags_rows), ("batch", batch_rows)):
            elapsed = 0.0
            for topic, spec in TOPICS.items():
                t, results[variant, topic] = timed(lambda: decode(store, datas[topic], *spec))
                elapsed += t
            times[variant].append(elapsed)
        elapsed = 0.0
        for topic, spec in TOPICS.items():
            t, (rows, decoder) = timed(lambda: chunk_rows(store, chunks[topic], *spec))
            elapsed += t
            results["chunk", topic] = rows
            assert decoder.slow == 0, f"{topic}: {decoder.slow} messages took the rosbags path"
        times["chunk"].append(elapsed)
        t, whole_rosbags = timed(lambda: mcap_and_rosbags(store, bag))
        times["read rosbags"].append(t)
        t, whole = timed(lambda: extract_samples(bag, embodiment))
        times["read fan_ros"].append(t)
        # equal values, and the same names, every way
        for topic in TOPICS:
            reference, reference_names = results["rosbags", topic]
            batch, batch_names = results["batch", topic]
            assert np.array_equal(batch, reference) and np.array_equal(results["chunk", topic], reference), topic
            assert batch_names == reference_names, f"{topic}: names differ"
        assert np.array_equal(whole.states, whole_rosbags["joint_states"]), "extract_samples states differ"
        assert np.array_equal(whole.actions, whole_rosbags["teleop/action"]), "extract_samples actions differ"

    shuffled = shuffled_joint_states(args.shuffled, list(embodiment.names))
    fallback = {"rosbags": [], "batch": []}
    for _ in range(args.repeats):
        t, (reference, reference_names) = timed(lambda: rosbags_rows(store, shuffled, *TOPICS["joint_states"]))
        fallback["rosbags"].append(t)
        t, (rows, names) = timed(lambda: batch_rows(store, shuffled, *TOPICS["joint_states"]))
        fallback["batch"].append(t)
        assert np.array_equal(rows, reference) and names == reference_names, "fallback rows differ"

    med = {k: statistics.median(v) for k, v in times.items()}
    print(f"bag: {bag} ({bag.stat().st_size / 1e6:.0f} MB, {count} messages: {args.messages} JointState + "
          f"{args.messages} HybridAction); medians of {args.repeats} repeats; values equal to rosbags' every way: True")
    print("decoding the same payloads, in memory:")
    for key, label in (("rosbags", "rosbags deserialize_cdr, per message"), ("batch", "fastdecode BatchDecoder.decode"),
                       ("chunk", "fastdecode decode_buffer, per MCAP chunk")):
        ratio = "" if key == "rosbags" else f"   {med['rosbags'] / med[key]:7.1f}x faster than rosbags"
        print(f"  {label:<44}{med[key]:8.3f} s  {med[key] / count * 1e6:7.3f} us/msg{ratio}")
    print("the whole read, file to rows:")
    print(f"  {'mcap iter_messages + rosbags':<44}{med['read rosbags']:8.3f} s  {med['read rosbags'] / count * 1e6:7.3f} us/msg")
    print(f"  {'extract_samples (chunks + fastdecode)':<44}{med['read fan_ros']:8.3f} s  {med['read fan_ros'] / count * 1e6:7.3f} us/msg"
          f"   {med['read rosbags'] / med['read fan_ros']:7.1f}x faster")
    f_rosbags, f_batch = statistics.median(fallback["rosbags"]), statistics.median(fallback["batch"])
    print(f"fallback, {args.shuffled} JointStates with shuffled names (no shared layout: every message to rosbags):")
    print(f"  {'rosbags deserialize_cdr, per message':<44}{f_rosbags:8.3f} s")
    print(f"  {'fastdecode BatchDecoder.decode':<44}{f_batch:8.3f} s   {f_batch / f_rosbags:7.2f}x rosbags' time")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
