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


def digest(decisions: dict[str, dict], prefix: str) -> str:
    """Hash of the decisions about items whose id starts with ``prefix`` (one target's)."""
    mine = {k: v for k, v in sorted(decisions.items()) if k.startswith(prefix)}
    return hashlib.sha256(json.dumps(mine, sort_keys=True).encode()).hexdigest() if mine else ""
