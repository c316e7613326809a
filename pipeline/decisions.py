"""Human review decisions as the pipeline sees them.

The review CLI (``fgeqa review ...``) appends decisions to logs under ``RUN/reviews/`` and
aggregates several reviewers by quorum; the stages read only the aggregate, per item:

- endpoints: ``{candidate_id: {"decision": "accept"|"reject", "reviewers": [...]}}``
- qa:        ``{qa_id: {"decision": "accept"|"reject"|"correct", "answer": str, "reason": str, "reviewers": [...]}}``
- episodes:  ``{episode_id: {"decision": "accept"|"defective", "reason": str, "reviewers": [...]}}``

Items with no decision are absent: the automated default stands for them.
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

KINDS = ("endpoints", "qa", "episodes")


def load(run_dir: Path, kind: str) -> dict[str, dict]:
    try:
        from annotators.review.log import aggregate
    except ModuleNotFoundError:
        return {}
    return aggregate(Path(run_dir), kind)


_grouped: tuple[dict, dict[str, str]] | None = None   # (decisions dict, digest per unit)


def unit_of(item_id: str) -> str:
    """Item ids start with their unit's id, "<scene_id>/t<k>/..."."""
    return "/".join(item_id.split("/")[:2])


def _hash(d: dict) -> str:
    return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest() if d else ""


def digest(decisions: dict[str, dict], prefix: str) -> str:
    """Hash of the decisions about one target's items (``prefix`` = "<unit id>/"), or of all of
    them with ``prefix=""``. Grouped once per decisions dict, so many targets stay linear."""
    global _grouped
    if not prefix:
        return _hash(decisions)
    if _grouped is None or _grouped[0] is not decisions:
        groups: dict[str, dict] = {}
        for k, v in decisions.items():
            groups.setdefault(unit_of(k), {})[k] = v
        _grouped = (decisions, {u: _hash(g) for u, g in groups.items()})
    return _grouped[1].get(prefix.rstrip("/"), "")
