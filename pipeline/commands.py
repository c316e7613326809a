"""``fgeqa run`` and ``fgeqa verify``."""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

from .errors import (EXIT_BAD_INPUT, EXIT_EMPTY, EXIT_FAILED, EXIT_INCOMPLETE, EXIT_OK, EXIT_SPEC_CHANGED,
                     add_allow_failed)


def register(sub) -> None:
    p = sub.add_parser(
        "run", help="run the five stages of a dataset spec (resumes; reruns only what changed)",
        description="Run the five stages of a dataset spec into a run folder: initial views, visibility "
                    "filter, endpoints with review, trajectories, QA with filters; then publish MCAP shards "
                    "and manifest.json. Rerunning resumes finished work; review decisions rerun only what they "
                    "change. A spec that differs from the one RUN was built from in what some stage builds "
                    "stops the run before anything is written, listing the changed fields, the stages they "
                    "rebuild, the published episodes replaced and the review decisions that would go stale; "
                    "--rebuild goes ahead (a changed field then reruns only the stages that read it). "
                    f"Exit status: {EXIT_OK} done; {EXIT_INCOMPLETE} finished, but some units failed (the last "
                    f"line names them; a plain rerun retries them); {EXIT_EMPTY} finished, but published no "
                    f"episode (the last line says why); {EXIT_SPEC_CHANGED} stopped: the spec would rebuild the "
                    f"run (nothing written); {EXIT_BAD_INPUT} bad input.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("spec", help="dataset spec YAML (see manifests/default.yaml)")
    p.add_argument("--out", help="run folder (default: runs/<spec name>)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="worker processes")
    p.add_argument("--executor", choices=["local", "ray"], default="local",
                   help="local process pool, or Ray tasks (workers need no shared disk: the driver writes the run folder)")
    p.add_argument("--ray-address", default=None, metavar="HOST:PORT",
                   help="the head of a running Ray cluster (default: start a local Ray)")
    p.add_argument("--shared-storage", action="store_true",
                   help="with --executor ray: every node mounts the run folder at the same path, and tasks "
                        "read and write it directly instead of through the object store")
    p.add_argument("--stage", type=int, choices=range(1, 6), default=None,
                   help="stop after this stage (no publish)")
    p.add_argument("--no-retry-failed", dest="retry_failed", action="store_false",
                   help="skip units whose record says some items failed (by default a rerun retries them, "
                        "e.g. after a VLM server outage)")
    p.add_argument("--rebuild", action="store_true",
                   help="go ahead when the spec differs from the one RUN was built from in what some stage "
                        f"builds (otherwise the run stops, exit {EXIT_SPEC_CHANGED}, saying what it would rebuild); "
                        "the published manifest and shards are kept under RUN/generations/ until `fgeqa gc RUN`")
    add_allow_failed(p)
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--plan", action="store_true", help="print what the run will build and cost, and run nothing "
                                                       "(as `fgeqa plan SPEC`)")
    _plan_options(p)
    p.set_defaults(func=cmd_run)

    pl = sub.add_parser(
        "plan", help="what a spec will build and cost (core-hours, disk, wall time), rendering nothing",
        description="Count a spec's scenes, targets, start views, candidate endpoints, expected trajectories "
                    "and frames with the stages' own functions on the scenes' collision geometry (no frame "
                    "rendered), and estimate core-hours, disk and wall time from the per-frame costs and rates "
                    "measured by `python -m bench pipeline` (pipeline/costs.json).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    pl.add_argument("spec", help="dataset spec YAML")
    _plan_options(pl)
    pl.add_argument("--json", action="store_true", help="print the plan as JSON")
    pl.set_defaults(func=cmd_plan)

    v = sub.add_parser(
        "verify", help="re-read every shard of a run and check it against the manifest",
        description="Re-read every shard listed in RUN/manifest.json: MCAP CRCs, sha256, episode and frame "
                    "counts, and that every episode is complete. Exits non-zero naming each defect.")
    v.add_argument("run", help="run folder (or its manifest.json); RUN/generations/NAME checks a kept generation")
    v.set_defaults(func=cmd_verify)

    g = sub.add_parser(
        "gc", help="remove the earlier generations of a run's dataset that `fgeqa run --rebuild` kept",
        description="Remove RUN/generations/*: the published manifests and shards that `fgeqa run --rebuild` "
                    "kept when it replaced them. Only the files a generation's generation.json lists are "
                    "removed; anything else in RUN/generations/ is left and named. The current dataset "
                    "(RUN/manifest.json, RUN/shards/) is never touched.")
    g.add_argument("run", help="run folder")
    g.add_argument("--dry-run", action="store_true", help="list what would be removed, remove nothing")
    g.set_defaults(func=cmd_gc)


def _plan_options(p) -> None:
    from .plan import DEFAULT_CORES, SAMPLE_SCENES
    p.add_argument("--cores", type=int, nargs="+", default=list(DEFAULT_CORES), metavar="N",
                   help="(plan) wall time for these core counts")
    p.add_argument("--sample", type=int, default=SAMPLE_SCENES, metavar="K",
                   help="(plan) scenes of each environment planned in full, the rest scaled (0: all)")
    p.add_argument("--costs", default=None, metavar="FILE", help="(plan) per-frame costs and rates "
                                                                 "(default: pipeline/costs.json)")


def cmd_plan(args) -> int:
    import json

    from .errors import UserError
    from .plan import COSTS_PATH, Costs, plan_spec, render_plan
    from .spec import SpecError, load_spec
    try:
        spec = load_spec(args.spec)
    except SpecError as e:
        raise UserError(str(e)) from None
    if any(n < 1 for n in args.cores):
        raise UserError("--cores: every count must be at least 1")
    costs = Costs.load(args.costs or COSTS_PATH)
    plan = plan_spec(spec, costs, sample=max(0, args.sample))
    if getattr(args, "json", False):
        print(json.dumps(plan.to_dict(args.cores), indent=1, sort_keys=True))
    else:
        print(render_plan(plan, args.cores, source=args.spec))
    return 0


def cmd_run(args) -> int:
    if args.plan:
        return cmd_plan(args)
    import annotators

    from .errors import UserError
    from .executors import make_executor
    from .runner import RunLocked, Runner, counterfactual_table, default_steps, outcome, summary_table
    from .spec import SpecError, load_spec
    from .spec_change import SpecChanged
    try:
        spec = load_spec(args.spec)
        from .visited import read_visited
        for f in spec.aggregate.states:     # a bad states file is bad input, refused before any stage runs
            read_visited(Path(spec.base_dir) / f)
        annotators.preflight(spec.annotators, ("visibility", "qa_generation", "qa_verification", "counterfactual"))
    except SpecError as e:
        raise UserError(str(e)) from None
    except ValueError as e:
        raise UserError(f"{args.spec}: {e}") from None
    out = Path(args.out or Path("runs") / spec.name)
    from .world.user_scene import SceneFileError
    if args.executor != "ray" and (args.ray_address or args.shared_storage):
        raise UserError(f"{'--ray-address' if args.ray_address else '--shared-storage'}: needs --executor ray")
    executor = make_executor(args.executor, args.workers, args.ray_address, shared_storage=args.shared_storage)
    executor.connect()      # an unreachable cluster fails here, before the run folder is made
    t0 = time.perf_counter()
    runner = Runner(spec, out, default_steps(spec), executor, progress=not args.quiet, retry_failed=args.retry_failed,
                    rebuild=args.rebuild)
    try:
        reports = runner.run(only_stage=args.stage)
    except (RunLocked, SceneFileError) as e:
        raise UserError(str(e)) from None
    except SpecChanged as e:
        print(f"fgeqa: {e.change.message(args.spec)}", file=sys.stderr)
        return EXIT_SPEC_CHANGED
    if runner.change is not None:
        if runner.change.rebuilds:
            kept = (f"; the previous dataset is kept in {runner.kept.path} (`fgeqa gc {out}` removes it)"
                    if runner.kept else "")
            n = len(runner.change.fields)
            print(f"rebuilt for the changed spec ({n} field{'s' * (n != 1)} changed): {runner.change.summary()}{kept}\n")
        else:
            print(f"the spec differs from {runner.change.reference} only in fields no stage builds from "
                  f"({', '.join(p for p, _, _ in runner.change.fields[:5])}"
                  f"{', ...' if len(runner.change.fields) > 5 else ''}): nothing rebuilt\n")
    print(summary_table(reports))
    cf = counterfactual_table(reports)
    if cf:
        print("\ncounterfactual filter (stage 5) by question category:\n" + cf)
    if runner.stale:
        from .decisions import describe_stale
        print(f"\nreview decisions that no longer apply ({len(runner.stale)}; the stages ignored them, "
              f"`fgeqa review stale {out}` lists them and the review screens offer their items again):")
        print("\n".join(describe_stale(runner.stale)))
    result = outcome(reports)
    print("\n" + result.line(out, time.perf_counter() - t0, args.retry_failed, args.allow_failed))
    return result.exit_status(args.allow_failed)


def cmd_verify(args) -> int:
    from .verify import verify_run
    problems, summary = verify_run(Path(args.run))
    for p in problems:
        print(f"DEFECT: {p}", file=sys.stderr)
    print(summary)
    from .generations import generations
    from .run_folder import RunFolder
    kept = generations(RunFolder(args.run)) if Path(args.run).is_dir() else []
    if kept:
        print(f"(the current generation; {len(kept)} earlier one{'s' * (len(kept) != 1)} kept in "
              f"{RunFolder(args.run).generations_dir}: `fgeqa verify` one by its folder, `fgeqa gc {args.run}` "
              f"removes them)")
    return EXIT_FAILED if problems else EXIT_OK


def cmd_gc(args) -> int:
    from .errors import UserError
    from .generations import gc
    from .run_folder import RunFolder
    from .runner import RunLocked, lock_folder
    folder = RunFolder(args.run)
    if not folder.root.is_dir():
        raise UserError(f"{folder.root}: no such run folder")
    try:
        lock = lock_folder(folder)
    except RunLocked as e:
        raise UserError(str(e)) from None
    try:
        report = gc(folder, dry_run=args.dry_run)
    finally:
        lock.close()
    verb = "would remove" if args.dry_run else "removed"
    for name, episodes, nbytes in report.removed:
        print(f"{verb} {folder.generations_dir / name} ({episodes} episodes, {nbytes / 1e6:.1f} MB)")
    for rel, why in report.left:
        print(f"left {folder.root / rel}: {why}")
    print(f"gc {folder.root}: {verb} {len(report.removed)} generation{'s' * (len(report.removed) != 1)}; "
          f"the current dataset ({folder.manifest_path}) untouched")
    return EXIT_OK
