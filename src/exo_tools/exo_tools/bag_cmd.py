"""Inspect and recover the rig's bags (rosbag2 Jazzy MCAP bags; see docs/BAGS.md).

exo bag info BAG [--json]
topics, types, message counts, rates (each over its topic's own first-to-last
message span), QoS, start time and duration of a bag
directory (or a bare .mcap file)
exo bag recover BROKEN OUT [--overwrite] [--json]
rebuild a complete, readable bag OUT from what a killed recorder left at BROKEN
(a .mcap without summary/footer, no metadata.yaml): every complete chunk is kept
"""
from __future__ import annotations

import argparse
import datetime as _dt
from collections.abc import Callable
from typing import Any

from .cli import CliError, add_output_option

HELP = "inspect a bag (info) or rebuild one a killed recorder left (recover)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="bag_action", metavar="ACTION", required=True)
    info = sub.add_parser("info", help="topics, types, counts, duration and QoS of a bag",
                          description="Show the topics (type, message count, rate, offered QoS), start "
                          "time and duration of a bag directory or .mcap file.")
    info.add_argument("bag", help="bag directory (with metadata.yaml) or .mcap file")
    rec = sub.add_parser("recover", help="rebuild a readable bag from a killed recorder's output",
                         description="Read every complete chunk of a .mcap that has no summary (what a "
                         "SIGKILLed recorder leaves) and write a complete bag (metadata.yaml + .mcap).")
    rec.add_argument("broken", help="the broken bag directory or .mcap file")
    add_output_option(rec, "out", directory=True, help="the bag directory to create")
    for p in (info, rec):  # accept --json after the action too (`exo bag info BAG --json`)
        p.add_argument("--json", action="store_true", default=argparse.SUPPRESS,
                       help="print the summary as one JSON object on stdout")


def _iso(t_ns: int | None) -> str | None:
    if not t_ns:
        return None
    return _dt.datetime.fromtimestamp(t_ns / 1e9, tz=_dt.timezone.utc).isoformat(timespec="milliseconds")


def _info(args: argparse.Namespace, progress: Callable[[str], None]) -> dict[str, Any]:
    from .bag import BagReader

    with BagReader(args.bag) as reader:
        topics: dict[str, Any] = {}
        for name, t in sorted(reader.topics.items()):
            span = reader.topic_span_ns(name) if t.count > 1 else None
            span_s = (span[1] - span[0]) / 1e9 if span else 0.0
            entry: dict[str, Any] = {
                "type": t.type_name,
                "count": t.count,
                "span_s": span_s if span else None,
                "rate_hz": round((t.count - 1) / span_s, 3) if span_s > 0 else None,
                "qos": "; ".join(q.describe() for q in t.qos) or None,
            }
            if getattr(args, "json", False):
                entry["offered_qos_profiles"] = [q.to_rosbag2() for q in t.qos]
                entry["type_hash"] = t.type_hash
            topics[name] = entry
        out = reader.summary()   # path, files, storage, metadata version, ros distro, counts, times
        del out["topics"]        # (a list there) after the start time, as a mapping
        out.update(start=_iso(reader.start_ns), topics=topics)
        return out


def _recover(args: argparse.Namespace, progress: Callable[[str], None]) -> dict[str, Any]:
    from .bag import recover

    progress(f"recovering {args.broken} -> {args.out}")
    report = recover(args.broken, args.out, overwrite=args.overwrite)
    progress(f"recovered {report['message_count']} messages over {report['duration_s']:.3f} s into {args.out}")
    return dict(report, start=_iso(report["start_ns"]), end=_iso(report["end_ns"]))


def run(args: argparse.Namespace, progress: Callable[[str], None]) -> dict[str, Any]:
    from .bag import BagError

    try:   # (argparse checks the action)
        return {"info": _info, "recover": _recover}[args.bag_action](args, progress)
    except BagError as err:
        raise CliError(str(err)) from None
