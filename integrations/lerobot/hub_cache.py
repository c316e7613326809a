"""Put FG-EQA's ``env.py`` into a Hugging Face hub cache, so ``lerobot-eval`` loads it offline.

lerobot 0.4.4 fetches an EnvHub ``env.py`` with ``huggingface_hub.hf_hub_download(repo_id, "env.py")``
(``lerobot.envs.utils._download_hub_file``); a local folder is not a repo id it accepts. With
``HF_HUB_OFFLINE=1`` that call reads the cache only: ``<cache>/models--<org>--<name>/refs/main``
holds a commit hash and ``snapshots/<hash>/env.py`` is the file. This script writes exactly that,
the snapshot's ``env.py`` a symbolic link to this repository's ``integrations/lerobot/env.py``
(which finds the repository by following the link), so later edits need no new run of it::

    python3 integrations/lerobot/hub_cache.py                 # the cache huggingface_hub uses
    python3 integrations/lerobot/hub_cache.py --cache DIR     # or HF_HUB_CACHE=DIR for both

The cache is the one ``huggingface_hub`` reads: ``--cache``, else ``$HF_HUB_CACHE``, else
``$HF_HOME/hub``, else ``~/.cache/huggingface/hub``. Standard library only: any Python runs it.
"""
from __future__ import annotations

import argparse
import hashlib
import os
import sys
from pathlib import Path

REPO_ID = "fgeqa/FGEQA-v0"          # integrations/lerobot/config's hub_path
ENV_PY = Path(__file__).resolve().parent / "env.py"


def default_cache() -> Path:
    if os.environ.get("HF_HUB_CACHE"):
        return Path(os.environ["HF_HUB_CACHE"]).expanduser()
    if os.environ.get("HF_HOME"):
        return Path(os.environ["HF_HOME"]).expanduser() / "hub"
    return Path.home() / ".cache" / "huggingface" / "hub"


def fill(cache: Path, repo_id: str = REPO_ID, env_py: Path = ENV_PY) -> Path:
    """Write ``repo_id``'s ``env.py`` (a link to ``env_py``) into ``cache``; the snapshot file's path."""
    org, sep, name = repo_id.partition("/")
    if not sep or not org or not name or "/" in name:
        raise ValueError(f"--repo-id: {repo_id!r} is not 'org/name'")
    repo = cache / f"models--{org}--{name}"
    # a commit hash of 40 hex digits (huggingface_hub checks the form): this checkout's file, by path
    revision = hashlib.sha1(str(env_py).encode()).hexdigest()
    snapshot = repo / "snapshots" / revision
    snapshot.mkdir(parents=True, exist_ok=True)
    link = snapshot / "env.py"
    if link.is_symlink() or link.exists():
        if link.is_symlink() and Path(os.readlink(link)) == env_py:
            pass
        elif link.is_symlink():
            link.unlink()
        else:
            raise ValueError(f"{link}: a file, not a link this script made; remove it first")
    if not link.is_symlink():
        link.symlink_to(env_py)
    (repo / "refs").mkdir(exist_ok=True)
    (repo / "refs" / "main").write_text(revision)
    return link


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python3 integrations/lerobot/hub_cache.py", description=__doc__.split("\n")[0])
    p.add_argument("--cache", type=Path,
                   help="the hub cache (default: $HF_HUB_CACHE, $HF_HOME/hub, ~/.cache/huggingface/hub)")
    p.add_argument("--repo-id", default=REPO_ID, help=f"the repo id --env.hub_path names (default {REPO_ID})")
    args = p.parse_args(argv)
    try:
        link = fill(args.cache or default_cache(), args.repo_id)
    except (ValueError, OSError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{link} -> {ENV_PY}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
