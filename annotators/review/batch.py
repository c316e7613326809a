"""Batch paths for teams: decisions in from a CSV, aggregated decisions out to a CSV.

Import: a CSV with a header row ``item,decision[,note|answer|reason]`` (or no header, the same
columns by position). Per kind the decisions are those of ``pipeline.decisions.DECISIONS``; the
third column is the corrected answer for a QA ``correct`` (at most the run's
``qa.max_answer_chars``), the new terminal frame's index for an episode ``terminal`` (a real
flight's: ``fgeqa import flights`` then ends its episode there), the reason for a QA ``reject`` or
an episode ``defective``, and a free note otherwise. An import is all or nothing: a row naming an
item the run does not have, with an invalid decision, or a correction without a valid answer makes
the whole file refused (each such row reported with its line number, nothing logged, a non-zero
exit), and so does a file with no decision rows; fix the file and import it again. A valid file is
logged as one batch of the importing reviewer (one ``u`` in a review screen takes the import back).

Export: the decisions in force after quorum (``pipeline.decisions.aggregate``), one row per item:
``item,decision,answer,reason,reviewers`` (reviewers joined by ``;``), sorted by item, written to a
temporary name and renamed.
"""
from __future__ import annotations

import csv
import io
import sys
from pathlib import Path

from pipeline.files import write_atomic

from pipeline.decisions import DECISIONS, ReviewLog, aggregate
from pipeline.flights import SCENE_PREFIX as REAL_PREFIX


def _user_error(msg: str):
    from pipeline.errors import UserError
    return UserError(msg)


def import_csv(run_dir: Path, kind: str, reviewer: str, path: Path, known: set[str], max_answer_chars: int,
               err=None) -> int:
    """Log the CSV's decisions; returns how many. Raises UserError, logging nothing, when any row
    is invalid (the invalid rows listed on ``err`` first when there are several) or none is given."""
    err = err or sys.stderr
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise _user_error(f"{path}: no such file") from None
    except UnicodeDecodeError:
        raise _user_error(f"{path}: not UTF-8 text") from None
    rows = list(csv.reader(io.StringIO(text)))
    header = None
    if rows and rows[0] and rows[0][0].strip().lower() == "item":
        header = [h.strip().lower() for h in rows[0]]
        if len(header) < 2 or header[1] != "decision":
            raise _user_error(f"{path}: line 1: expected the columns item,decision[,note|answer|reason]")
    entries, invalid, given = [], [], 0
    for n, row in enumerate(rows, 1):
        if n == 1 and header is not None:
            continue
        if not row or not any(c.strip() for c in row):
            continue
        given += 1

        def skip(why):
            invalid.append(f"{path}: line {n}: {why}")
        item = row[0].strip()
        decision = row[1].strip().lower() if len(row) > 1 else ""
        extra = row[2].strip() if len(row) > 2 else ""
        if item not in known:
            skip(f"unknown {kind} item id {item!r}")
            continue
        if decision not in DECISIONS[kind]:
            skip(f"decision {decision!r} is not one of {', '.join(DECISIONS[kind])}")
            continue
        e = {"item": item, "decision": decision}
        if kind == "qa" and decision == "correct":
            if not extra or len(extra) > max_answer_chars:
                skip(f"a correction needs an answer of 1..{max_answer_chars} characters")
                continue
            e["answer"] = extra
        elif kind == "episodes" and decision == "terminal":
            if not item.startswith(REAL_PREFIX) or not extra.isdigit() or int(extra) < 1:
                skip("terminal moves a real flight's terminal frame: the third column is the new terminal "
                     "frame's index (1 or more), and only real episodes have one to move")
                continue
            e["frame"] = int(extra)
        elif (kind == "qa" and decision == "reject") or (kind == "episodes" and decision == "defective"):
            e["reason"] = extra
        elif extra:
            e["note"] = extra
        e["note"] = e.get("note", "") or f"imported from {path.name}:{n}"
        entries.append(e)
    if len(invalid) == 1:
        raise _user_error(f"{invalid[0]}; nothing logged (fix the file and import it again)")
    if invalid:
        for line in invalid:
            print(line, file=err)
        raise _user_error(f"{path}: {len(invalid)} of {given} rows invalid (listed above); nothing logged "
                          "(fix the file and import it again)")
    if not entries:
        raise _user_error(f"{path}: no decision rows (expected item,decision[,note|answer|reason])")
    from pipeline.decisions import current_items
    ReviewLog(run_dir, kind, current_items(run_dir, kind)).decide(reviewer, entries)
    return len(entries)


def export_csv(run_dir: Path, kind: str, path: Path) -> int:
    agg = aggregate(run_dir, kind)
    path = Path(path)
    if path.parent and not path.parent.is_dir():
        raise _user_error(f"{path}: folder {path.parent} does not exist")
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["item", "decision", "answer", "reason", "reviewers"])
    for item, d in sorted(agg.items()):
        w.writerow([item, d["decision"], d.get("answer", ""), d.get("reason", ""), ";".join(d["reviewers"])])
    write_atomic(path, buf.getvalue())
    return len(agg)
