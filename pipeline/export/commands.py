"""``fgeqa export lerobot``, ``fgeqa inspect`` and ``fgeqa stats``."""
from __future__ import annotations

import argparse


def _user_error(e: Exception):
    from pipeline.errors import UserError

    return UserError(str(e))


def _export_lerobot(args) -> int:
    from pipeline.errors import finish

    from . import ExportError
    from .lerobot import ExportConfig, export_lerobot

    cfg = ExportConfig(split=args.split, codec=args.codec, name=args.name, crf=args.crf,
                       overwrite=args.overwrite, progress=not args.quiet)
    try:
        res = export_lerobot(args.run, args.out, cfg)
    except ExportError as e:
        raise _user_error(e) from None
    done = (f"{res.path}: LeRobot v3.0 dataset, {res.episodes} episodes, {res.frames} frames, "
            f"{res.tasks} tasks ({res.encoder}); {res.seconds:.1f} s, {res.frames_per_s:.0f} frames/s")
    return finish(done, res.run_failures, allow_failed=args.allow_failed)


def _inspect(args) -> int:
    import json

    from . import ExportError
    from .inspect import format_inspection, inspect_shard

    try:
        info = inspect_shard(args.shard, episodes=not args.no_episodes)
    except ExportError as e:
        raise _user_error(e) from None
    print(json.dumps(info, indent=1) if args.json else format_inspection(info))
    return 0


def _stats(args) -> int:
    from . import ExportError
    from .stats import collect, markdown, write_stats

    try:
        if args.out:
            print(write_stats(args.run, args.out))
        elif not args.sheets:
            print(markdown(collect(args.run)))
        if args.sheets:
            from .sheets import draw_sheets
            for p in draw_sheets(args.run, args.sheets, per_category=args.per_category):
                print(f"wrote {p}")
    except ExportError as e:
        raise _user_error(e) from None
    return 0


def register(subparsers) -> None:
    from pipeline.errors import EXIT_BAD_INPUT, EXIT_INCOMPLETE, add_allow_failed
    from pipeline.paper import MAX_ENVIRONMENT_SHARE, TRAJECTORY_FIGURE, paper_mean_text

    export = subparsers.add_parser(
        "export", help="export a run to other tools' formats",
        description="Export a run to the formats other tools read.")
    export_sub = export.add_subparsers(dest="export_format", metavar="FORMAT")
    export.set_defaults(func=lambda args: (export.print_help(), 1)[1])
    lr = export_sub.add_parser(
        "lerobot", help="a LeRobot v3.0 dataset (parquet + mp4) loadable by LeRobotDataset",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Write RUN's episodes as a LeRobot v3.0 dataset folder OUT that lerobot's\n"
                    "LeRobotDataset('local/NAME', root=OUT) loads from disk without the network:\n"
                    "  observation.images.fpv      the UAV camera, as video at the run's fps\n"
                    "  observation.images.initial  the episode's first view, repeated each frame\n"
                    "  observation.state (6)       x, y, z, sin yaw, cos yaw, gimbal pitch\n"
                    "  action (7)                  dx, dy, dz, sin dyaw, cos dyaw, dgimbal_pitch, stop\n"
                    "The task of an episode is its first kept question; the QA pairs, split,\n"
                    "environment, scene and target are columns of meta/episodes. OUT is written\n"
                    "to OUT.tmp-XXXX and renamed when complete: a failed export leaves nothing.\n"
                    "OUT may not be RUN, a folder holding RUN or one inside it; an existing OUT\n"
                    "must be a LeRobot dataset (a previous export), replaced only with --overwrite.\n"
                    f"Exit status {EXIT_INCOMPLETE} (after writing OUT): RUN's manifest records failed\n"
                    "items (a run that lost work, e.g. to a VLM outage); rerun `fgeqa run` first, or\n"
                    f"pass --allow-failed. {EXIT_BAD_INPUT}: bad input, nothing written.")
    lr.add_argument("run", metavar="RUN", help="run folder (or its manifest.json)")
    lr.add_argument("out", metavar="OUT", help="dataset folder to create")
    lr.add_argument("--split", default="all", choices=["train", "val", "test", "all"],
                    help="which episodes to export (default: all, grouped train, val, test)")
    lr.add_argument("--codec", default="h264", choices=["h264", "av1"],
                    help="video codec: h264 (libx264, default) or av1 (libsvtav1 / libaom-av1)")
    lr.add_argument("--crf", type=int, default=None,
                    help="constant rate factor (default: 20 for h264, 30 for av1)")
    lr.add_argument("--name", default=None,
                    help="dataset name for the README card (default: the run's name [+ -SPLIT])")
    lr.add_argument("--overwrite", action="store_true", help="replace OUT if it is a previous export (a LeRobot dataset; "
                         "anything else is refused), once the new one is complete")
    lr.add_argument("--quiet", action="store_true", help="no progress bar")
    add_allow_failed(lr)
    lr.set_defaults(func=_export_lerobot)

    ins = subparsers.add_parser(
        "inspect", help="list a shard's topics, message counts and episodes",
        description="Summarise an MCAP shard: each topic with its schema, encoding and message "
                    "count (from the MCAP summary), and each episode with its environment, target, "
                    "frames, duration and QA count. Works on generic-VQA shards too. To look at a "
                    "shard in Foxglove, open it there and import pipeline/export/foxglove_layout.json.")
    ins.add_argument("shard", metavar="SHARD", help="an .mcap shard")
    ins.add_argument("--json", action="store_true", help="print the summary as JSON")
    ins.add_argument("--no-episodes", action="store_true",
                     help="topics only (read the summary, not the episode messages)")
    ins.set_defaults(func=_inspect)

    st = subparsers.add_parser(
        "stats", help="the paper's descriptive dataset statistics for a run (figure + table)",
        description="Draw the descriptive panels of a run (answer lengths of the run's QA (simulated or real) and "
                    "of the generic VQA, most frequent answer words, episodes per environment, "
                    "trajectory lengths in metres, target and question categories) into one PNG, "
                    "and write the same numbers as a Markdown table beside it (FIGURE.md), also "
                    "printed; with neither --out nor --sheets, print the tables and write nothing. "
                    "One table sets the run's trajectory lengths and environment balance beside the "
                    f"paper's (mean {paper_mean_text()}, {TRAJECTORY_FIGURE}; no environment above about "
                    f"{100 * MAX_ENVIRONMENT_SHARE:.0f}%, Fig. 5e).")
    st.add_argument("run", metavar="RUN", help="run folder (or its manifest.json)")
    st.add_argument("--out", metavar="FIGURE.png", help="where to write the figure (default: print the tables only)")
    st.add_argument("--sheets", metavar="DIR",
                    help="also write contact sheets, DIR/evidence_<category>.png: sample episodes' first and "
                         "last frames with their question, answer and the pixel rule's verdict on both views")
    st.add_argument("--per-category", type=int, default=6, metavar="N", help="episodes per contact sheet (default 6)")
    st.set_defaults(func=_stats)
