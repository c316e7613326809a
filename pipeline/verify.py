"""``fgeqa verify``: every shard re-read and checked against the manifest."""
from __future__ import annotations

from pathlib import Path

from mcap.reader import make_reader

from .manifest import ManifestError, load_manifest, resolve
from .files import sha256_file
from .shards import ShardError, ShardReader


def _crc_check(path: Path) -> None:
    """Read every record with CRC validation (chunk and data CRCs)."""
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        for _ in reader.iter_messages():
            pass
        reader.get_summary()


def verify_run(run: Path) -> tuple[list[str], str]:
    problems: list[str] = []
    try:
        m = load_manifest(run)
    except ManifestError as e:
        return [str(e)], "verify: no manifest"
    by_shard: dict[str, list[dict]] = {}
    for e in m["episodes"]:
        by_shard.setdefault(e["shard"], []).append(e)
    listed = {s["path"] for s in m["shards"]}
    for path in sorted(set(by_shard) - listed):
        problems.append(f"episodes refer to shard {path}, which the manifest does not list")
    frames_total = 0
    for s in m["shards"]:
        p = resolve(m, s["path"])
        if not p.is_file():
            problems.append(f"{s['path']}: missing")
            continue
        if sha256_file(p) != s["sha256"]:
            problems.append(f"{s['path']}: sha256 differs from the manifest (altered or truncated)")
        try:
            _crc_check(p)
        except Exception as e:  # mcap raises several types for damaged data
            problems.append(f"{s['path']}: unreadable MCAP ({type(e).__name__}: {e})")
            continue
        try:
            with ShardReader(p) as r:
                ids = set(r.episode_ids())
                want = {e["id"] for e in by_shard.get(s["path"], [])}
                for missing in sorted(want - ids):
                    problems.append(f"{s['path']}: episode {missing} listed in the manifest is not in the shard")
                for extra in sorted(ids - want):
                    problems.append(f"{s['path']}: episode {extra} is in the shard but not in the manifest")
                if len(ids) != s["episodes"]:
                    problems.append(f"{s['path']}: {len(ids)} episodes, manifest says {s['episodes']}")
                nframes = 0
                for e in by_shard.get(s["path"], []):
                    if e["id"] not in ids:
                        continue
                    ep = r.episode(e["id"])
                    nframes += len(ep)
                    if len(ep) != e["frames"]:
                        problems.append(f"{s['path']}: episode {e['id']} has {len(ep)} frames, manifest says {e['frames']}")
                    if len(ep.qa) != len(e["qa"]):
                        problems.append(f"{s['path']}: episode {e['id']} has {len(ep.qa)} QA, manifest says {len(e['qa'])}")
                frames_total += nframes
                if nframes != s["frames"]:
                    problems.append(f"{s['path']}: {nframes} frames, manifest says {s['frames']}")
        except ShardError as e:
            problems.append(str(e))
    if m.get("generic_vqa"):
        g = m["generic_vqa"]
        p = resolve(m, g["path"])
        if not p.is_file():
            problems.append(f"{g['path']}: missing")
        elif sha256_file(p) != g["sha256"]:
            problems.append(f"{g['path']}: sha256 differs from the manifest")
    summary = (f"verify: {len(m['shards'])} shards, {len(m['episodes'])} episodes, {frames_total} frames; "
               f"{'OK' if not problems else f'{len(problems)} defect(s)'}")
    return problems, summary
