"""`fan_ros bag`: info and recover."""

from __future__ import annotations

import argparse
import datetime as _dt

from ..bagio.reader import bag_info, recover


def register(sub: argparse._SubParsersAction) -> None:
    bag = sub.add_parser("bag", help="inspect and recover MCAP bags")
    bsub = bag.add_subparsers(dest="bag_command", metavar="ACTION", required=True)
    p = bsub.add_parser("info", help="topics, types, counts, duration and what the recording says it is")
    p.add_argument("bag", metavar="BAG")
    p.set_defaults(func=cmd_info)
    p = bsub.add_parser(
        "recover", help="rewrite every complete chunk of a crashed (truncated) MCAP file into a valid file",
        description="A recorder killed mid-write leaves a file without its footer. This keeps every complete, "
        "CRC-valid chunk (fan_ros recorders close a chunk at least every second) and writes a valid file.",
    )
    p.add_argument("source", metavar="IN.mcap")
    p.add_argument("-o", "--output", required=True, metavar="OUT.mcap")
    p.set_defaults(func=cmd_recover)


def _time(ns: int | None) -> str:
    if ns is None:
        return "-"
    return _dt.datetime.fromtimestamp(ns / 1e9, _dt.timezone.utc).isoformat(timespec="milliseconds")


def cmd_info(args: argparse.Namespace) -> int:
    info = bag_info(args.bag)
    print(f"bag       {info.path}")
    print(f"kind      {info.kind}")
    print(f"messages  {info.message_count}")
    print(f"duration  {info.duration_s:.3f} s  ({_time(info.start_ns)} .. {_time(info.end_ns)})")
    for name, values in info.metadata.items():
        print(f"metadata  {name}: {values}")
    width = max((len(t) for t in info.topics), default=5)
    print(f"\n{'topic':<{width}}  {'count':>8}  type")
    for topic in sorted(info.topics):
        t = info.topics[topic]
        rate = f"  ({t.count / info.duration_s:.1f} Hz)" if info.duration_s > 0 else ""
        print(f"{topic:<{width}}  {t.count:>8}  {t.typename}{rate}")
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    report = recover(args.source, args.output)
    print(f"recovered {report.messages} messages into {report.output} (stopped at: {report.stopped_by})")
    print(f"last message logged at {_time(report.last_log_time_ns)}")
    for topic, count in sorted(report.topics.items()):
        print(f"  {topic}: {count}")
    return 0 if report.messages else 1
