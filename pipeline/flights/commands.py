"""``fgeqa import flights``: a day of real flights into a run folder."""
from __future__ import annotations

import argparse

HELP = """\
Import real flights listed in a flights file (see pipeline/flights/config.py and the README's
"Real flights"): each flight's onboard video (PyAV) and telemetry (DJI SRT of either family,
PX4 ULog, or CSV) become one FG-EQA episode with domain: real, written as the stages write a
simulated target (so review, verify, export and train take it), then published into RUN's
shards and manifest. A flight whose input is bad is reported with the file, the cue or time and
the field, and skipped; nothing of it is written. A rerun skips the flights that did not change.
RUN may be a simulated run folder: the real episodes are then published beside the simulated
ones (a mixed run), their frames resized to that run's camera.

Example:
  fgeqa import flights flights.yaml --out runs/field-day
"""


def register(sub) -> None:
    p = sub.add_parser("import", help="import real flights (video + telemetry) as episodes",
                       description="Import data recorded outside the toolkit.")
    s = p.add_subparsers(dest="import_command", metavar="WHAT")
    f = s.add_parser("flights", help="a flights file of onboard videos and telemetry logs -> episodes",
                     description=HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    f.add_argument("flights", help="flights YAML")
    f.add_argument("--out", required=True, help="run folder (new, a previous import, or a simulated run)")
    f.add_argument("--no-publish", dest="publish", action="store_false",
                   help="write the flights' units only (no shards or manifest)")
    f.add_argument("--quiet", action="store_true", help="no progress bar")
    f.set_defaults(func=cmd_import_flights)
    p.set_defaults(func=lambda a: (p.print_help(), 1)[1])


def cmd_import_flights(args) -> int:
    import time

    from ..errors import UserError
    from ..runner import RunLocked
    from .config import FlightsError, load_flights
    from .importer import import_flights
    try:
        ff = load_flights(args.flights)
    except FlightsError as e:
        raise UserError(str(e)) from None
    t0 = time.perf_counter()
    try:
        summary = import_flights(ff, args.out, progress=not args.quiet, publish_run=args.publish)
    except RunLocked as e:
        raise UserError(str(e)) from None
    print(summary.table())
    for r in summary.reports:
        if r.status == "failed":
            print(f"fgeqa: flight {r.flight} failed: {r.message}")
    pub = summary.published
    if pub:
        print(f"published {pub['episodes']} episodes, {pub['frames']} frames; manifest: {args.out}/manifest.json")
    print(f"{args.out}: done in {time.perf_counter() - t0:.1f} s")
    return 1 if summary.count("failed") else 0
