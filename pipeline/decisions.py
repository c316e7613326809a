"""Review decisions: the append-only logs the review CLI writes, and what the stages read.

One append-only JSON-lines file per kind, ``RUN/reviews/<kind>.jsonl`` (kind: ``endpoints``,
``qa``, ``episodes``). Each line is one entry::

    {"reviewer": "alice", "time": "2026-12-12T16:40:01.123Z", "item": "<item id>",
     "decision": "accept", "note": "", "batch": "alice-...", ...}

with ``answer`` (the corrected answer, QA ``correct``) and ``reason`` (QA ``reject``, episode
``defective``) where they apply. ``batch`` groups the entries one keypress (or one import) wrote,
so that one undo takes back all of them. Nothing is ever rewritten: an undo is a new entry
``{"decision": "undo", "item": ...}`` that cancels that reviewer's latest decision on that item
still in force (undo twice, and the decision before it is cancelled too).

Writes are one ``os.write`` of whole lines on an ``O_APPEND`` descriptor under an exclusive
``flock``, then ``fsync``: a crash loses at most the keypress being written, and several
processes (reviewers) appending at once never interleave. A line torn by a kill mid-write is
skipped with a warning when read (and the next append starts on a fresh line).

Aggregation (``aggregate``). Per item, each reviewer's decision in force counts as one vote; a
QA correction votes for its exact corrected answer, so two different corrections do not add up.
The option with the most votes is in force when it has strictly more votes than any other option
(a tie gives no decision, and the automated default stands) and at least the quorum:

- ``majority`` (default): more than half of the reviewers who decided that item, so a single
  reviewer's decision stands alone, and 2 against 1 wins;
- an integer ``N``: at least ``N`` reviewers agreeing (items with fewer votes keep the default).

The quorum comes from ``RUN/reviews/review.yaml``, e.g. ``quorum: 2``, ``quorum: majority``, or per
kind: ``quorum: {endpoints: 2, qa: majority, episodes: 1}``. ``reviewers`` in the result are the
sorted names of those who voted for the decision in force; ``reason`` joins their distinct reasons
sorted (``"; "``). The result holds no times, so its hash changes only when a decision does.

What a stage reads is the aggregate per item (``aggregate``; items with no decision in force are
absent and the automated default stands for them):

- endpoints: ``{candidate_id: {"decision": "accept"|"reject", "reviewers": [...]}}``
- qa:        ``{qa_id: {"decision": "accept"|"reject"|"correct", "answer": str, "reason": str, "reviewers": [...]}}``
- episodes:  ``{episode_id: {"decision": "accept"|"defective", "reason": str, "reviewers": [...]}}``

and, for its provenance key, ``digest`` of the decisions about one unit's items.
"""
from __future__ import annotations

import fcntl
import hashlib
import json
import os
import time
import warnings
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from .errors import UserError
from .run_folder import REVIEW_KINDS as KINDS
from .run_folder import RunFolder
DECISIONS = {
    "endpoints": ("accept", "reject"),
    "qa": ("accept", "reject", "correct"),
    "episodes": ("accept", "defective"),
}
QA_REASONS = ("awkward phrasing", "subjective", "occluded evidence", "wrong answer", "not fine-grained")
EPISODE_REASONS = ("collision seen", "target lost", "bad render")
UNDO = "undo"


class ReviewLogWarning(UserWarning):
    pass


def log_path(run_dir: Path, kind: str) -> Path:
    return RunFolder(run_dir).review_log(kind)


def now_iso() -> str:
    return datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%f")[:-3] + "Z"


# -- reading -----------------------------------------------------------------------------------

_CACHE: dict[str, tuple[tuple[int, int], list[dict]]] = {}


def read_entries(path: Path) -> list[dict]:
    """Every whole entry of a log, in order. A torn or unreadable line is skipped with a warning
    naming the file and line. Parsed logs are cached by (size, mtime) for the process."""
    path = Path(path)
    try:
        st = path.stat()
    except FileNotFoundError:
        return []
    stamp = (st.st_size, st.st_mtime_ns)
    hit = _CACHE.get(str(path))
    if hit and hit[0] == stamp:
        return hit[1]
    data = path.read_bytes()
    lines = data.split(b"\n")
    torn_tail = lines[-1] if lines and lines[-1] else b""
    lines = lines[:-1]   # the piece after the last newline: empty, or a torn last line
    out = []
    for n, raw in enumerate(lines, 1):
        if not raw.strip():
            continue
        try:
            e = json.loads(raw)
            if not isinstance(e, dict) or not {"reviewer", "item", "decision"} <= e.keys():
                raise ValueError("not a review entry")
        except (ValueError, UnicodeDecodeError):
            warnings.warn(f"{path}: line {n}: not a whole review entry (torn by a crash?), skipped",
                          ReviewLogWarning, stacklevel=2)
            continue
        out.append(e)
    if torn_tail.strip():
        warnings.warn(f"{path}: torn last line {len(lines) + 1} ({len(torn_tail)} bytes, the process was killed "
                      f"mid-write?): read up to the last whole entry", ReviewLogWarning, stacklevel=2)
    _CACHE[str(path)] = (stamp, out)
    return out


# -- replaying a log: each reviewer's decisions in force -------------------------------------------

class Replay:
    """Each (reviewer, item)'s stack of decisions; an undo pops the top. The top is in force."""

    def __init__(self, entries=()):
        self.stacks: dict[tuple[str, str], list[tuple[int, dict]]] = {}
        self.by_reviewer: dict[str, set[str]] = {}   # item -> reviewers with a decision in force
        self.seq = 0
        for e in entries:
            self.apply(e)

    def apply(self, e: dict) -> None:
        self.seq += 1
        k = (e["reviewer"], e["item"])
        if e["decision"] == UNDO:
            st = self.stacks.get(k)
            if st:
                st.pop()
                if not st:
                    del self.stacks[k]
                    self.by_reviewer[e["item"]].discard(e["reviewer"])
        else:
            self.stacks.setdefault(k, []).append((self.seq, e))
            self.by_reviewer.setdefault(e["item"], set()).add(e["reviewer"])

    def decision(self, reviewer: str, item: str) -> dict | None:
        st = self.stacks.get((reviewer, item))
        return st[-1][1] if st else None

    def votes(self, item: str) -> dict[str, dict]:
        """{reviewer: entry in force} for one item."""
        return {r: self.stacks[(r, item)][-1][1] for r in sorted(self.by_reviewer.get(item, ()))}

    def by_item(self) -> dict[str, dict[str, dict]]:
        """{item: {reviewer: entry in force}}."""
        out: dict[str, dict[str, dict]] = {}
        for (r, item), st in self.stacks.items():
            out.setdefault(item, {})[r] = st[-1][1]
        return out

    def reviewers(self) -> list[str]:
        return sorted({r for r, _ in self.stacks})

    def items_of(self, reviewer: str) -> dict[str, dict]:
        return {item: st[-1][1] for (r, item), st in self.stacks.items() if r == reviewer}

    def last_batch(self, reviewer: str) -> list[str]:
        """The items of this reviewer's latest keypress still in force (what one undo takes back)."""
        tops = [(st[-1][0], item, st[-1][1]) for (r, item), st in self.stacks.items() if r == reviewer]
        if not tops:
            return []
        _, item, last = max(tops, key=lambda t: t[0])
        batch = last.get("batch")
        if batch is None:
            return [item]
        return [i for _, i, e in sorted(tops, key=lambda t: t[0]) if e.get("batch") == batch]


# -- writing -----------------------------------------------------------------------------------

class ReviewLog:
    """One kind's log in a run folder, and this process's replay of it."""

    def __init__(self, run_dir: Path, kind: str):
        self.kind = kind
        self.path = log_path(run_dir, kind)
        self.replay = Replay(read_entries(self.path))

    def new_batch(self, reviewer: str) -> str:
        return f"{reviewer}-{time.time_ns()}-{os.getpid()}"

    def append(self, entries: list[dict]) -> list[dict]:
        """Write whole entries (one batch) durably, in one write; return them as written."""
        if not entries:
            return []
        stamp = now_iso()
        out = []
        for e in entries:
            e = dict(e)
            if e["decision"] != UNDO and e["decision"] not in DECISIONS[self.kind]:
                raise ValueError(f"{self.kind}: unknown decision {e['decision']!r}")
            e.setdefault("time", stamp)
            e.setdefault("note", "")
            out.append(e)
        blob = b"".join(json.dumps(e, sort_keys=True, ensure_ascii=False).encode() + b"\n" for e in out)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            size = os.fstat(fd).st_size
            if size:
                # a torn last line (killed mid-write) must not swallow this entry
                with open(self.path, "rb") as f:
                    f.seek(size - 1)
                    if f.read(1) != b"\n":
                        blob = b"\n" + blob
            view = memoryview(blob)
            while view:
                n = os.write(fd, view)
                view = view[n:]
            os.fsync(fd)
        finally:
            os.close(fd)   # releases the lock
        for e in out:
            self.replay.apply(e)
        return out

    def decide(self, reviewer: str, decisions: list[dict], batch: str | None = None) -> list[dict]:
        """``decisions``: [{"item", "decision", ...}], written as one batch."""
        batch = batch or self.new_batch(reviewer)
        return self.append([dict(d, reviewer=reviewer, batch=batch) for d in decisions])

    def undo(self, reviewer: str) -> list[str]:
        """Cancel this reviewer's latest keypress; returns the items it touched."""
        items = self.replay.last_batch(reviewer)
        if items:
            batch = self.new_batch(reviewer)
            self.append([{"reviewer": reviewer, "item": i, "decision": UNDO, "batch": batch} for i in items])
        return items


# -- quorum --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Quorum:
    """``None`` = majority of the reviewers who decided the item; N = at least N agreeing."""
    need: int | None = None

    def threshold(self, n_votes: int) -> int:
        return n_votes // 2 + 1 if self.need is None else self.need

    def __str__(self) -> str:
        return "majority" if self.need is None else f"{self.need} agreeing"


def _parse_quorum(v, where: str) -> Quorum:
    if v is None or (isinstance(v, str) and v.strip().lower() == "majority"):
        return Quorum(None)
    if isinstance(v, bool) or not isinstance(v, int) or v < 1:
        raise UserError(f"{where}: expected 'majority' or an integer >= 1, got {v!r}")
    return Quorum(int(v))


def load_quorum(run_dir: Path, kind: str) -> Quorum:
    """The quorum for ``kind`` from ``RUN/reviews/review.yaml`` (majority when absent)."""
    path = RunFolder(run_dir).review_config
    if not path.is_file():
        return Quorum(None)
    import yaml
    try:
        cfg = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise UserError(f"{path}: not valid YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(cfg, dict):
        raise UserError(f"{path}: expected a mapping with 'quorum'")
    unknown = sorted(set(cfg) - {"quorum"})
    if unknown:
        raise UserError(f"{path}: {unknown[0]}: unknown field (only 'quorum')")
    q = cfg.get("quorum")
    if isinstance(q, dict):
        bad = sorted(set(q) - set(KINDS))
        if bad:
            raise UserError(f"{path}: quorum.{bad[0]}: unknown kind (one of {', '.join(KINDS)})")
        return _parse_quorum(q.get(kind), f"{path}: quorum.{kind}")
    return _parse_quorum(q, f"{path}: quorum")


def _vote(kind: str, e: dict) -> tuple:
    if kind == "qa" and e["decision"] == "correct":
        return ("correct", e.get("answer", ""))
    return (e["decision"],)


def decide_item(kind: str, votes: dict[str, dict], quorum: Quorum) -> dict | None:
    """The decision in force for one item given each reviewer's entry, or None."""
    groups: dict[tuple, list[str]] = {}
    for reviewer, e in votes.items():
        groups.setdefault(_vote(kind, e), []).append(reviewer)
    ranked = sorted(groups.items(), key=lambda kv: (-len(kv[1]), kv[0]))
    top, names = ranked[0]
    if len(ranked) > 1 and len(ranked[1][1]) == len(names):
        return None   # a tie: no decision in force
    if len(names) < quorum.threshold(len(votes)):
        return None
    names = sorted(names)
    out = {"decision": top[0], "reviewers": names}
    if kind in ("qa", "episodes"):
        reasons = sorted({votes[r].get("reason", "") for r in names} - {""})
        out["reason"] = "; ".join(reasons)
    if kind == "qa":
        out["answer"] = top[1] if top[0] == "correct" else ""
    return out


def _stamp(p: Path):
    try:
        st = p.stat()
        return st.st_size, st.st_mtime_ns
    except FileNotFoundError:
        return None


_AGG: dict[tuple, tuple[tuple, dict]] = {}


def aggregate(run_dir: Path, kind: str) -> dict[str, dict]:
    """Items with a decision in force after quorum (see the module docstring), by item id.
    Cached per process until the log or ``review.yaml`` changes (the stages ask once per unit);
    the per-item dicts are shared between calls and must not be mutated."""
    run_dir = Path(run_dir)
    path = log_path(run_dir, kind)
    stamp = (_stamp(path), _stamp(RunFolder(run_dir).review_config))
    hit = _AGG.get((str(run_dir), kind))
    if hit is None or hit[0] != stamp:
        quorum = load_quorum(run_dir, kind)
        by_item = Replay(read_entries(path)).by_item()
        out = {}
        for item in sorted(by_item):
            d = decide_item(kind, by_item[item], quorum)
            if d is not None:
                out[item] = d
        hit = _AGG[(str(run_dir), kind)] = (stamp, out)
    return dict(hit[1])   # a fresh outer dict; the per-item dicts are shared: read them, do not mutate


# -- what a stage's key takes from the decisions --------------------------------------------------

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
