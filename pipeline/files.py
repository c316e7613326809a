"""Writing files so that a file that exists is complete: a temporary name, then a rename.

Every output of the toolkit (records, views, plots, sheets, CSVs, manifests) goes through these,
so a kill at any moment leaves either the old file or the new one, never half of one.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import os
from pathlib import Path


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = ""):
    """Yield a temporary path beside ``path``; rename it onto ``path`` when the block succeeds,
    remove it when the block fails. ``suffix`` keeps an extension a writer looks at (".png")."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}{suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_atomic(path: str | os.PathLike, data: bytes | str, fsync: bool = False) -> None:
    """``data`` to ``path`` through a temporary name; ``fsync`` for what a resume relies on."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(data.encode() if isinstance(data, str) else data)
            if fsync:
                f.flush()
                os.fsync(f.fileno())


def write_json_atomic(path: str | os.PathLike, obj) -> None:
    """A JSON document (sorted keys, so equal content gives equal bytes), fsynced."""
    write_atomic(path, json.dumps(obj, sort_keys=True, indent=1), fsync=True)


def sha256_file(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def read_format_json(path: str | os.PathLike, fmt: str, error: type[Exception], what: str) -> dict:
    """A JSON file stamped ``"format": fmt`` (a manifest, a checkpoint's config); anything else
    raises ``error`` with one message naming the file (and the field)."""
    p = Path(path)
    try:
        obj = json.loads(p.read_text())
    except FileNotFoundError:
        raise error(f"{p}: no such {what}") from None
    except json.JSONDecodeError as e:
        raise error(f"{p}: not valid JSON ({e})") from None
    if not isinstance(obj, dict) or obj.get("format") != fmt:
        got = obj.get("format") if isinstance(obj, dict) else None
        raise error(f"{p}: field 'format' is {got!r}, expected {fmt!r}")
    return obj
