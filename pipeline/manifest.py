"""The run manifest: ``RUN/manifest.json``, the one file the trainer and the exporter take.

Schema (format ``fgeqa-manifest/1``)::

    {
      "format": "fgeqa-manifest/1",
      "name": str, "spec": {...}, "spec_hash": str,
      "camera": {"width": int, "height": int, "fov_deg": float}, "fps": 10.0,
      "shards": [{"path": "shards/shard-00000.mcap", "sha256": str, "bytes": int,
                  "episodes": int, "frames": int}],
      "episodes": [{"id", "shard", "split" ("train"|"val"|"test"), "environment", "scene",
                    "target", "target_category", "start", "yaw_offset_deg", "perturbed": bool,
                    "frames", "fps", "path_length_m", "endpoint", "endpoint_reviewer",
                    "qa": [{"id", "category", "question", "answer", "reasoning", "evidence",
                            "reviewer"}],
                    "domain": "sim"|"real",
                    # real flights only (``pipeline.flights``): "flight", "camera" {width, height,
                    # fov_deg, K, source, source_hfov_deg, source_size}, "provenance" {sources
                    # [{role, path, sha256}], parser, offset_s, trim_in_s, trim_out_s, ...}
                    }],
      "domains": {domain: episodes},
      "generic_vqa": {"path", "sha256", "samples", "dropped": {reason: n}} | null,
      "splits": {target: split},
      "split_groups": {physical target: [targets]},   # copies of a user scene's target: one split
      "stages": {stage: {"kept": n, "dropped": {reason: n}, ...}},
      "stats": {"observation.state": {"mean", "std", "min", "max", "q01", "q99"}, "action": {...}}
    }

Paths inside are relative to the manifest's folder.
"""
from __future__ import annotations

from pathlib import Path

from .files import read_format_json

FORMAT = "fgeqa-manifest/1"


class ManifestError(Exception):
    pass


def load_manifest(path: str | Path) -> dict:
    """Read and check a manifest; ``path`` may be the file or the run folder holding it."""
    p = Path(path)
    if p.is_dir():
        p = p / "manifest.json"
    m = read_format_json(p, FORMAT, ManifestError, "manifest")
    for key in ("shards", "episodes", "stats"):
        if key not in m:
            raise ManifestError(f"{p}: missing field '{key}'")
    m["_root"] = str(p.parent.resolve())
    return m


def resolve(manifest: dict, relpath: str) -> Path:
    """A path from the manifest, made absolute against the manifest's folder."""
    return Path(manifest["_root"]) / relpath
