"""``fgeqa inspect SHARD``: what a shard holds, read from its MCAP summary.

Topics, schemas, encodings and message counts come from the summary section alone; the episode
index (id, start time, frame count) from the ``fgeqa.episodes`` metadata record. A file that is
not MCAP, or is truncated (no closing magic), is named so before anything is read. Only the per-episode
details that the summary does not carry (environment, target, QA count) are read from the
``/fgeqa/episode`` and ``/fgeqa/qa`` messages, one small message each at an episode's start.
"""
from __future__ import annotations

import json
import os
from pathlib import Path

from . import ExportError


def inspect_shard(path: str | os.PathLike, episodes: bool = True) -> dict:
    """A JSON-able summary of a shard: ``{"path", "profile", "messages", "start_s", "end_s",
    "topics": [{"topic", "schema", "schema_encoding", "encoding", "messages"}], "metadata",
    "episodes": [{"id", "environment", "target", "frames", "duration_s", "qa"}],
    "vqa_samples"}``."""
    from mcap.reader import make_reader

    from pipeline.shards import TOPIC_EPISODE, TOPIC_QA, ShardError, check_mcap_file

    p = Path(path)
    if not p.is_file():
        raise ExportError(f"{p}: no such shard")
    try:
        check_mcap_file(p)
    except ShardError as e:
        raise ExportError(str(e)) from None
    with open(p, "rb") as f:
        try:
            reader = make_reader(f)
            header = reader.get_header()
            summary = reader.get_summary()
        except Exception as e:  # mcap raises several types for damaged files
            raise ExportError(f"{p}: not a readable MCAP file ({e})") from None
        if summary is None or summary.statistics is None:
            raise ExportError(f"{p}: MCAP file has no summary section (incomplete or unindexed shard)")
        stats = summary.statistics
        topics = []
        for cid, ch in sorted(summary.channels.items(), key=lambda kv: kv[1].topic):
            schema = summary.schemas.get(ch.schema_id)
            topics.append({"topic": ch.topic, "schema": schema.name if schema else "",
                           "schema_encoding": schema.encoding if schema else "",
                           "encoding": ch.message_encoding,
                           "messages": int(stats.channel_message_counts.get(cid, 0))})
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        info = {"path": str(p), "bytes": p.stat().st_size, "profile": header.profile,
                "messages": int(stats.message_count), "chunks": int(stats.chunk_count),
                "start_s": stats.message_start_time / 1e9, "end_s": stats.message_end_time / 1e9,
                "topics": topics, "metadata": sorted(metadata), "episodes": [], "vqa_samples": None}
        if "fgeqa.vqa" in metadata:
            info["vqa_samples"] = int(metadata["fgeqa.vqa"].get("samples", 0))
        if "fgeqa.episodes" in metadata:
            md = metadata["fgeqa.episodes"]
            fps = float(md.get("fps", 10.0))
            index = json.loads(md["index"])
            details: dict[str, dict] = {}
            if episodes and index:
                try:
                    for _s, ch, msg in reader.iter_messages(topics=[TOPIC_EPISODE, TOPIC_QA]):
                        d = json.loads(msg.data)
                        if ch.topic == TOPIC_EPISODE:
                            details.setdefault(d["id"], {}).update(d)
                        else:
                            details.setdefault(d["episode"], {})["qa"] = len(d.get("qa") or [])
                except Exception as e:
                    raise ExportError(f"{p}: episode messages cannot be read ({type(e).__name__}: {e})") from None
            for e in index:
                d = details.get(e["id"], {})
                info["episodes"].append({
                    "id": e["id"], "environment": d.get("environment"), "target": d.get("target"),
                    "frames": int(e["frames"]), "duration_s": round(int(e["frames"]) / fps, 3),
                    "qa": d.get("qa"), "t0_s": e["t0_ns"] / 1e9})
            info["fps"] = fps
    return info


def _table(header: list[str], rows: list[list]) -> list[str]:
    cells = [header] + [["" if v is None else str(v) for v in r] for r in rows]
    widths = [max(len(r[i]) for r in cells) for i in range(len(header))]
    right = [all(_numeric(r[i]) for r in cells[1:]) and len(cells) > 1 for i in range(len(header))]

    def fmt(r):
        return "  ".join(c.rjust(w) if ra else c.ljust(w) for c, w, ra in zip(r, widths, right)).rstrip()
    return [fmt(cells[0]), fmt(["-" * w for w in widths])] + [fmt(r) for r in cells[1:]]


def _numeric(s: str) -> bool:
    try:
        float(s)
        return True
    except ValueError:
        return s == ""


def format_inspection(info: dict) -> str:
    lines = [f"{info['path']}: {info['bytes'] / 1e6:.1f} MB, profile {info['profile']!r}, "
             f"{info['messages']} messages in {info['chunks']} chunks, "
             f"{info['start_s']:.3f}-{info['end_s']:.3f} s",
             f"metadata: {', '.join(info['metadata']) or '(none)'}", "", "topics:"]
    lines += ["  " + ln for ln in _table(["topic", "schema", "encoding", "messages"],
                                         [[t["topic"], t["schema"], f"{t['encoding']} ({t['schema_encoding']})",
                                           t["messages"]] for t in info["topics"]])]
    if info.get("vqa_samples") is not None:
        lines += ["", f"generic VQA samples: {info['vqa_samples']}"]
    if info["episodes"]:
        eps = info["episodes"]
        lines += ["", f"episodes: {len(eps)}, {sum(e['frames'] for e in eps)} frames at {info['fps']:g} fps"]
        lines += ["  " + ln for ln in _table(
            ["id", "environment", "target", "frames", "duration_s", "qa"],
            [[e["id"], e["environment"], e["target"], e["frames"], f"{e['duration_s']:.1f}", e["qa"]]
             for e in eps])]
    return "\n".join(lines)
