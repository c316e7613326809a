"""``fgeqa review endpoints|qa|episodes|status``."""
from __future__ import annotations

import re
import sys
from pathlib import Path

REVIEWER_RE = re.compile(r"^[A-Za-z0-9_.@-]{1,64}$")

KIND_HELP = {
    "endpoints": ("review candidate endpoint views target by target (contact sheet, keep/reject)",
                  "Target by target, a contact sheet of its candidate endpoint views with their pre-scores "
                  "(visible fraction, occlusion, legible evidence parts) and the automated suggestion. Digits "
                  "toggle a view, a accepts the suggestion, r rejects all, Enter confirms and moves on, u undoes, "
                  "? lists every key. Resumes at the first target you have not confirmed. The next `fgeqa run` "
                  "re-selects endpoints only for the targets whose decisions changed."),
    "qa": ("validate generated QA (accept, reject with a reason, correct the answer)",
           "Each QA that passed the self-consistency filter, with its initial and terminal views side by side, "
           "the question, answer, reasoning and every automatic filter's verdict. a accepts, r rejects (then a "
           "reason), c corrects the answer (at most 32 characters). The next `fgeqa run` redoes stage 5 only "
           "for the targets whose QA decisions changed."),
    "episodes": ("replay episodes: key frames and a top-down plot; accept or mark defective",
                 "Each episode that has QA left, as a strip of key frames from its stage-4 recording and a "
                 "top-down plot of its trajectory with the perturbation marked. a accepts, d marks it defective "
                 "(collision seen, target lost, bad render); defective episodes leave the manifest on the next "
                 "`fgeqa run` (nothing is deleted)."),
}

EPILOG = ("Decisions are appended to RUN/reviews/<kind>.jsonl as they are made (an undo is a new entry). "
          "Several reviewers are aggregated by quorum: majority of those who decided an item by default, or "
          "RUN/reviews/review.yaml with `quorum: N` / `quorum: majority` / `quorum: {endpoints: 2, ...}`; a tie "
          "leaves the automated default in force.")


def register(sub) -> None:
    p = sub.add_parser("review", help="expert review of endpoints, QA and episodes in the terminal",
                       description="Expert review in the terminal: the human steps of the FG-EQA pipeline. "
                                   + EPILOG)
    rs = p.add_subparsers(dest="review_command", metavar="KIND")
    for kind, (short, long) in KIND_HELP.items():
        k = rs.add_parser(kind, help=short, description=long, epilog=EPILOG)
        k.add_argument("run", help="run folder (built by `fgeqa run SPEC --out RUN`)")
        k.add_argument("--reviewer", help="your name as it goes into the log (letters, digits, _ . @ -)")
        k.add_argument("--import", dest="import_csv", metavar="CSV",
                       help="log the decisions of a CSV (item,decision[,note|answer|reason]) instead of the screen; "
                            "all or nothing: a file with an invalid row is refused and nothing is logged")
        k.add_argument("--export", metavar="CSV", help="write the aggregated decisions to a CSV and exit")
        k.add_argument("--images", choices=["auto", "halfblock", "kitty", "iterm", "sixel", "ascii"], default="auto",
                       help="how views are drawn (default auto: from TERM, TERM_PROGRAM, KITTY_WINDOW_ID, "
                            "FGEQA_IMAGES; half-blocks unless the terminal says it shows pixels)")
        k.add_argument("--plain", action="store_true",
                       help="print the first screen as plain text (images as ASCII) and exit (for docs and scripts)")
        k.add_argument("--size", default=None, metavar="COLSxROWS", help="screen size (default: the terminal's)")
        if kind == "qa":
            k.add_argument("--all", action="store_true",
                           help="also list QA the self-consistency filter already dropped")
        k.set_defaults(func=cmd_review, kind=kind)
    s = rs.add_parser("status", help="progress per kind and reviewer, and agreement (Fleiss' kappa)",
                      description="Progress per kind and reviewer (reviewed / total items), the decisions in "
                                  "force after quorum, and inter-reviewer agreement (Fleiss' kappa over the items "
                                  "rated by the same number >= 2 of reviewers; the output says how many).")
    s.add_argument("run", help="run folder")
    s.set_defaults(func=cmd_status)
    st = rs.add_parser("stale", help="decisions that no longer apply to the run as it is now",
                       description="List every review decision in force that no longer applies: its item is "
                                   "gone (a target's selected endpoint changed, so its QA and episodes are "
                                   "new ones) or changed since it was judged (a new render, a new trajectory, "
                                   "a regenerated QA). The stages ignore these; the review screens offer their "
                                   "items again.")
    st.add_argument("run", help="run folder")
    st.set_defaults(func=cmd_stale)
    p.set_defaults(func=lambda a: (p.print_help(), 1)[1])


def _size(text: str | None):
    from pipeline.errors import UserError
    if not text:
        return None
    m = re.fullmatch(r"(\d+)x(\d+)", text.strip())
    if not m or int(m.group(1)) < 40 or int(m.group(2)) < 12:
        raise UserError(f"--size: expected COLSxROWS of at least 40x12, got {text!r}")
    return int(m.group(1)), int(m.group(2))


def cmd_review(args) -> int:
    from pipeline.errors import UserError
    from . import termimage
    from pipeline.decisions import ReviewLog

    from .items import RunData

    kind = args.kind
    data = RunData(Path(args.run), kind)
    if args.reviewer is not None and not REVIEWER_RE.match(args.reviewer):
        raise UserError(f"--reviewer: {args.reviewer!r}: use 1-64 letters, digits or _ . @ -")
    if args.reviewer in ("auto", "human"):
        raise UserError(f"--reviewer: {args.reviewer!r} is reserved for the pipeline's automated decisions")
    done = False
    if args.import_csv:
        if not args.reviewer:
            raise UserError("--import: needs --reviewer NAME (who the decisions are logged for)")
        from .batch import import_csv
        n = import_csv(data.run, kind, args.reviewer, Path(args.import_csv), set(data.item_ids(kind)),
                       data.max_answer_chars)
        print(f"{args.import_csv}: {n} decisions logged for {args.reviewer}")
        done = True
    if args.export:
        from .batch import export_csv
        n = export_csv(data.run, kind, Path(args.export))
        print(f"{args.export}: {n} aggregated {kind} decisions")
        done = True
    if done:
        return 0
    if not args.reviewer and not args.plain:
        raise UserError("--reviewer: needed to review (your name goes into the log)")
    if not args.plain and not (sys.stdin.isatty() and sys.stdout.isatty()):
        not_tty = [n for n, f in (("stdin", sys.stdin), ("stdout", sys.stdout)) if not f.isatty()]
        why = f"{not_tty[0]} is not a terminal" if len(not_tty) == 1 else "stdin and stdout are not terminals"
        raise UserError(f"review {kind}: the review screen needs a terminal ({why}); for batch use "
                        f"--import CSV or --export CSV, or --plain to print the first screen")
    mode = termimage.detect() if args.images == "auto" else args.images
    log = ReviewLog(data.run, kind, data.contents(kind))
    screen = _screen(kind, data, log, args.reviewer or "(nobody)", "ascii" if args.plain else mode, args)
    if screen.n_items() == 0:
        print(f"{data.run}: nothing to review for {kind}")
        return 0
    from .screen import Terminal
    if args.plain:
        w, h = _size(args.size) or (110, 36)
        screen.pos = screen.first_undone()
        sys.stdout.write(screen.frame(w, h).plain())
        return 0
    with Terminal(size=_size(args.size)) as term:
        rc = screen.run(term)
    print(f"{log.path}: decisions saved ({sum(screen.item_done(i) for i in range(screen.n_items()))}/"
          f"{screen.n_items()} done by {args.reviewer})")
    return rc


def _screen(kind, data, log, reviewer, mode, args):
    if kind == "endpoints":
        from .endpoints import EndpointScreen
        return EndpointScreen(data, log, reviewer, mode)
    if kind == "qa":
        from .qa import QAScreen
        return QAScreen(data, log, reviewer, mode, include_all=getattr(args, "all", False))
    from .episodes import EpisodeScreen
    return EpisodeScreen(data, log, reviewer, mode)


def cmd_status(args) -> int:
    from pipeline.decisions import DECISIONS, KINDS, Replay, aggregate, applies, load, load_quorum, log_path, read_entries

    from .agreement import agreement
    from .items import RunData

    data = RunData(Path(args.run), "status")
    print(f"{data.run}: review status")
    for kind in KINDS:
        contents = data.contents(kind)
        try:
            total = data.item_ids(kind) if kind != "qa" else [q["id"] for q in data.qa_items()]
        except Exception:   # a stage not run yet
            total = []
        replay = Replay(read_entries(log_path(data.run, kind)))
        # only decisions about the items as they are now count: stale ones are listed apart
        by_item = {item: cur for item, votes in replay.by_item().items()
                   if (cur := {r: e for r, e in votes.items() if applies(e, item, contents)})}
        stale = load(data.run, kind).stale(contents)
        quorum = load_quorum(data.run, kind)
        agg = aggregate(data.run, kind, contents)
        unit = {"endpoints": "candidates", "qa": "QA", "episodes": "episodes"}[kind]
        extra = f" in {len(data.targets())} targets" if kind == "endpoints" else ""
        print(f"\n{kind}: {len(total)} {unit}{extra}; quorum: {quorum}")
        if not replay.reviewers():
            print("  no reviews yet")
            continue
        w = max(8, *(len(r) for r in replay.reviewers()))
        head = f"  {'reviewer':<{w}}  {'reviewed':>14}"
        if kind == "endpoints":
            head += f"  {'targets confirmed':>17}"
        print(head)
        known = set(total)
        for r in replay.reviewers():
            mine = {i for i, votes in by_item.items() if r in votes}
            n = sum(1 for i in mine if i in known)
            line = f"  {r:<{w}}  {f'{n}/{len(total)}':>9} {100 * n / max(1, len(total)):3.0f}%"
            if kind == "endpoints":
                tg = data.targets()
                conf = sum(all(c in mine for c in t.ids) for t in tg)
                line += f"  {f'{conf}/{len(tg)}':>17}"
            print(line)
        counts = {}
        for d in agg.values():
            counts[d["decision"]] = counts.get(d["decision"], 0) + 1
        undecided = sum(1 for i in by_item if i not in agg)
        print(f"  in force after quorum: {len(agg)} (" + ", ".join(f"{k} {v}" for k, v in sorted(counts.items()))
              + f"); no quorum or tied: {undecided}")
        if stale:
            print(f"  stale: {len(stale)} decisions no longer apply (not counted above; "
                  f"`fgeqa review stale {data.run}` lists them)")
        print("  " + agreement(by_item, DECISIONS[kind]).describe())
    return 0


def cmd_stale(args) -> int:
    from pipeline.decisions import describe_stale, stale_decisions

    from .items import RunData
    data = RunData(Path(args.run), "status")
    stale = stale_decisions(data.run)
    if not stale:
        print(f"{data.run}: every review decision applies to the run as it is now")
        return 0
    print(f"{data.run}: {len(stale)} review decisions no longer apply (the stages ignore them; "
          f"the review screens offer their items again):")
    print("\n".join(describe_stale(stale)))
    return 0
