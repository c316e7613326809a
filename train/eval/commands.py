"""``fgeqa eval``: closed-loop evaluation of policies on a run's split."""
from __future__ import annotations

import argparse

from pipeline.errors import EXIT_BAD_INPUT, EXIT_INCOMPLETE

EVAL_HELP = f"""\
Fly each episode of a split closed-loop in the run's simulator and score the terminal views with
the paper's metrics: TDR, DT, ATL, QAS, QAC, SSR (mean +- std over seeds), collisions, QAC per
category, and the terminal-view answerability table.

Policies (repeat --policy or give a comma list; LABEL=POLICY names one):
  random           random commands inside the UAV limits (seeded)
  stay             never moves; answered from the initial view
  expert           replays the episode's recorded trajectory (the upper bound)
  blind            answers the question without an image (navigation metrics: --)
  CKPT_DIR         a `fgeqa train` output folder; a stage-2 checkpoint answers with its own head
  module:Class     your own train.eval.EvalPolicy subclass
  ws://HOST:PORT   a policy server speaking openpi's websocket protocol (`fgeqa serve`, the LeRobot
                   server, your own); keys in train/serving/protocol.py; API key: $FGEQA_POLICY_API_KEY

Each flight starts at the episode's initial pose; the policy acts in chunks of 10 commands at
10 Hz, each clipped to the spec's UAV limits and swept-capsule checked (a collision ends the
flight), re-planning after each chunk, until a stop score > 0.85 or the step cap. Policies
without a language head are answered by the spec's shared answerer (offline: the oracle, right
only where the terminal view makes the evidence legible); the judge panel of the spec scores.

Example:
  fgeqa eval runs/default --policy expert,stay,blind,random --seeds 3 --out runs/eval-baselines
  fgeqa eval runs/default --policy runs/train-stage2 --policy random --out runs/eval-stage2

OUT gets metrics.json, table1.md, table3.md, report.md, trajectories.png and rollouts.gif.

Exit status {EXIT_INCOMPLETE} (after writing OUT): some answers failed (a VLM answerer that was down),
some judge failed on some answers (metrics.json "lost"), or the run's manifest records failed
items; the last line says which, and rerunning retries them. --allow-failed exits 0 even so. {EXIT_BAD_INPUT}: bad input, nothing written.
"""


def register(subparsers) -> None:
    from pipeline.errors import add_allow_failed

    p = subparsers.add_parser("eval", help="closed-loop evaluation: TDR, DT, ATL, QAS, QAC, SSR",
                              description=EVAL_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", help="run folder or its manifest.json")
    p.add_argument("--policy", action="append", required=True, metavar="POLICY",
                   help="random|stay|expert|blind|CKPT_DIR|module:Class|ws://HOST:PORT, optionally LABEL=...; repeatable")
    p.add_argument("--out", required=True, help="output folder for the reports")
    p.add_argument("--split", default="test", help="train, val, test or all (default test)")
    p.add_argument("--seeds", type=int, default=3, help="seeds 0..K-1 (default 3)")
    p.add_argument("--max-steps", type=int, default=0,
                   help="step cap of a flight at 10 Hz (default: 3x the expert's frame count)")
    p.add_argument("--episodes", type=int, default=0, help="only the first N episodes of the split (by id)")
    p.add_argument("--qa", choices=("first", "all"), default="first",
                   help="items: each episode's first kept QA (default) or every kept QA")
    p.add_argument("--device", default="cpu", help="device for checkpoint policies (cpu, cuda, cuda:N)")
    p.add_argument("--threads", type=int, default=1,
                   help="torch CPU threads for checkpoint policies (default 1: a batch of one is fastest so)")
    p.add_argument("--workers", type=int, default=1,
                   help="processes flying scenes in parallel, each loading the policies again (default 1); "
                        "the numbers are the same for any count")
    p.add_argument("--plots", type=int, default=4, help="items in the trajectory plot (default 4)")
    p.add_argument("--gif", type=int, default=2, help="items in the rollout GIF (default 2; 0 = none)")
    p.add_argument("--record-states", default="", metavar="FILE",
                   help="write every flight's visited states (poses, re-plan steps, what a collision hit) to FILE, "
                        "for the pipeline's expert corrections (spec field aggregate.states; docs/dagger.md)")
    p.add_argument("--fresh-starts", type=int, default=0, metavar="N",
                   help="with --record-states: fly each item and seed from N fresh start locations too, recorded in "
                        "FILE only (the metrics stay those of the recorded starts)")
    p.add_argument("--open-loop", action="store_true",
                   help="no simulator (real flights): compare one CKPT_DIR's chunks with the recorded commands, and "
                        "answer each kept QA on the terminal frame (train/eval/open_loop.py)")
    p.add_argument("--domain", choices=("", "real", "sim"), default="",
                   help="(open loop) only episodes of this domain (default: all)")
    p.add_argument("--frames", type=int, default=8, help="(open loop) frames per episode, spread evenly (default 8)")
    p.add_argument("--conditions", default="", metavar="NAME[:SEVERITY],...|FILE.yaml",
                   help="the robustness suite: fly the same items under each condition (clean, noise, blur, "
                        "exposure, flare, fog, dusk, wind; severity 1-5, default 3; pipeline/conditions.py) "
                        "and write OUT/robustness.md with the drop from clean")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_allow_failed(p)
    p.set_defaults(func=run_eval)


def run_eval(args) -> int:
    from pipeline.errors import UserError, finish
    from pipeline.manifest import ManifestError

    from .baselines import BASELINES, PolicyLoadError, load_policy, policy_values, split_policy
    from .errors import EvalError
    from .evaluate import EvalConfig, evaluate
    from .report import table1, write_report

    try:
        cfg = EvalConfig(split=args.split, seeds=args.seeds, max_steps=args.max_steps, episodes=args.episodes,
                         qa=args.qa, plot_episodes=max(0, args.plots), gif_episodes=max(0, args.gif),
                         workers=args.workers, record_states=bool(args.record_states),
                         fresh_starts=args.fresh_starts)
    except ValueError as e:
        raise UserError(f"--{str(e).split(':')[0].replace('_', '-')}: {str(e).split(': ', 1)[-1]}") from None
    if args.device.startswith("cuda"):
        import torch
        if not torch.cuda.is_available():
            raise UserError(f"--device: {args.device} requested but CUDA is not available")
    if args.threads < 1:
        raise UserError(f"--threads: must be at least 1, got {args.threads}")
    texts = policy_values(args.policy)
    if not texts:
        raise UserError("--policy: no policy given")
    if args.open_loop:
        return _run_open_loop(args, texts)
    conditions = None
    if args.conditions:
        from pipeline.conditions import ConditionError, parse
        try:
            conditions = parse(args.conditions)
        except ConditionError as e:
            raise UserError(str(e)) from None
    if any(split_policy(t)[1] not in BASELINES for t in texts):
        import torch
        torch.set_num_threads(args.threads)
    try:
        policies = [load_policy(t, args.device) for t in texts]
    except PolicyLoadError as e:
        raise UserError(str(e)) from None
    if conditions is not None:
        return _run_suite(args, policies, cfg, conditions)
    try:
        result = evaluate(args.run, policies, cfg, progress=not args.quiet)
    except (EvalError, ManifestError) as e:
        raise UserError(str(e)) from None
    out = write_report(result, args.out)
    if args.record_states:
        from pipeline.manifest import load_manifest
        from pipeline.visited import write_visited
        path = write_visited(args.record_states, load_manifest(args.run), cfg.split,
                             {p.name: (p.source[0] if getattr(p, "source", None) else type(p).__name__)
                              for p in policies}, result.states)
        print(f"fgeqa eval: {len(result.states)} flights' visited states in {path}")
    print(table1(result.metrics))
    lost = result.metrics["lost"]
    own = ", ".join(f"{n} {what}" for what, n in (
        ("answers failed (scored as wrong)", lost["answers_failed"]),
        ("answers no quorum of judges scored (scored as wrong)", lost["unscored_answers"]),
        ("answers some judge failed on", lost["panel_incomplete_answers"])) if n)
    return finish(f"fgeqa eval: reports in {out}", lost["run_failed_items"],
                  f"{own}: rerun the same command to retry them (replies that succeeded come from the cache)"
                  if own else "", allow_failed=args.allow_failed)


def _run_suite(args, policies, cfg, conditions) -> int:
    from pipeline.errors import UserError
    from pipeline.manifest import ManifestError

    from .evaluate import EvalError
    from .robustness import run_suite, suite_markdown
    try:
        table, _ = run_suite(args.run, policies, cfg, conditions, args.out, progress=not args.quiet)
    except (EvalError, ManifestError) as e:
        raise UserError(str(e)) from None
    print(suite_markdown(table))
    print(f"fgeqa eval --conditions: reports in {args.out}")
    return 0


def _run_open_loop(args, texts: list[str]) -> int:
    from pathlib import Path

    from pipeline.errors import UserError
    from pipeline.manifest import ManifestError

    from .open_loop import evaluate_run, report, write
    if len(texts) != 1 or not Path(texts[0]).is_dir():
        raise UserError("--policy: --open-loop takes one checkpoint folder (a `fgeqa train` output)")
    try:
        metrics = evaluate_run(args.run, texts[0], split=args.split, domain=args.domain,
                               frames_per_episode=max(1, args.frames), device=args.device)
    except (ManifestError, ValueError) as e:
        raise UserError(f"{args.run}: {e}") from None
    out = write(metrics, args.out)
    print(report(metrics))
    print(f"fgeqa eval --open-loop: reports in {out}")
    return 0
