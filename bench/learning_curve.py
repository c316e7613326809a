"""How the closed loop grows with data: the reference recipe trained on growing shares of a run's
training targets, each flown on the same unseen test targets beside the baselines.

    python -m bench.learning_curve --run runs/learn --out runs/curve [--shares 0.25,0.5,1] [--seeds 3]
        [--config train/configs/reference.yaml] [--plot OUT/curve.png] [--workers 2] [--sampled]
        [--label NAME] [--compare LABEL=OTHER/curve.json ...] [--plot-only]

Each share's checkpoint is ``OUT/share-<s>/`` (reused when already trained, so a killed driver
resumes; shares train in the order given, so ``--shares 1,0.5,0.25`` has the largest first); a share's targets are always among a larger share's (``train.data.target_subset``).
All checkpoints and the baselines ``stay``, ``random``, ``blind`` and ``expert`` are flown in one
evaluation, on the same items and seeds, flown as the config's ``infer`` section says (by default the
noise's mean); ``--sampled``
also flies each from Gaussian noise (``@noise_scale=1``, rows ``share-<s>-sampled``). Writes ``OUT/curve.json``, ``OUT/curve.md``, the evaluation's reports in ``OUT/eval/`` and the plot
of evidence SSR, TDR and collisions against the number of training targets.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REFERENCE = ROOT / "train" / "configs" / "reference.yaml"
BASELINES = ("expert", "stay", "random", "blind")


def train_share(manifest: Path, out: Path, config: Path, share: float, progress: bool) -> tuple[Path, int]:
    from pipeline.manifest import load_manifest
    from train.config import Config, load_config_file
    from train.data import load_episodes, target_subset
    from train.trainer import train
    cfg = Config.from_dict(load_config_file(config), str(config))
    cfg = cfg.replace(train={"stage": 1}, data={"target_share": share})
    ckpt = out / f"share-{share:g}"
    if not (ckpt / "model.safetensors").is_file():
        t = time.perf_counter()
        train(manifest, ckpt, cfg, resume=(ckpt / "checkpoints").exists(), progress=progress)
        (ckpt / "bench_time.json").write_text(json.dumps({"seconds": time.perf_counter() - t}))
    eps = load_episodes(load_manifest(manifest), "train")
    return ckpt, len({e.meta["target"] for e in target_subset(eps, share, cfg.train.seed)})


def run(run_dir: Path, out: Path, config: Path, shares: list[float], seeds: int, progress: bool = True,
        workers: int = 1, sampled: bool = False) -> dict:
    from train.eval.baselines import checkpoint_value, load_policy
    from train.eval.evaluate import EvalConfig, evaluate
    from train.eval.report import write_report
    manifest = run_dir / "manifest.json"
    trained = {s: train_share(manifest, out, config, s, progress) for s in shares}
    policies = [load_policy(b) for b in BASELINES]
    policies += [load_policy(f"share-{s:g}={ckpt}") for s, (ckpt, _) in trained.items()]
    if sampled:
        from bench.closed_loop import SAMPLED
        policies += [load_policy(checkpoint_value(f"share-{s:g}-sampled", ckpt, SAMPLED))
                     for s, (ckpt, _) in trained.items()]
    res = evaluate(manifest, policies, EvalConfig(split="test", seeds=seeds, plot_episodes=4, gif_episodes=0,
                                                      workers=workers),
                   progress=progress)
    write_report(res, out / "eval")         # every flight, as `fgeqa eval` writes them
    pols = res.metrics["policies"]
    curve = {"run": str(run_dir), "config": str(config), "seeds": seeds, "items": res.metrics["items"],
             "test_targets": len({r["episode"].rsplit("/", 3)[0] for r in pols["stay"]["episodes"]}),
             "baselines": {b: pols[b]["summary"] for b in BASELINES},
             "points": [{"share": s, "train_targets": n, "summary": pols[f"share-{s:g}"]["summary"],
                         **({"sampled": pols[f"share-{s:g}-sampled"]["summary"]} if sampled else {})}
                        for s, (_, n) in sorted(trained.items())]}
    (out / "curve.json").write_text(json.dumps(curve, indent=1))
    (out / "curve.md").write_text(table(curve))
    return curve


def _v(s: dict, k: str) -> str:
    x = s.get(k)
    return "--" if not x else f"{x['mean']:.1f} ± {x['std']:.1f}"


def table(curve: dict) -> str:
    lines = [f"Unseen test targets ({curve['items']} items, {curve['seeds']} seeds).", "",
             "| policy | training targets | evidence SSR (%) | SSR (%) | TDR (%) | collisions (%) | DT (m) |",
             "| --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    rows = [(p, "summary", "") for p in curve["points"]]
    rows += [(p, "sampled", ", from noise") for p in curve["points"] if "sampled" in p]
    for p, key, how in rows:
        s = p[key]
        lines.append(f"| reference, {p['share']:.0%} of targets{how} | {p['train_targets']} | {_v(s, 'ssr_evidence')} | "
                     f"{_v(s, 'ssr')} | {_v(s, 'tdr')} | {_v(s, 'collision_rate')} | {_v(s, 'dt')} |")
    for b, s in curve["baselines"].items():
        lines.append(f"| {b} | -- | {_v(s, 'ssr_evidence')} | {_v(s, 'ssr')} | {_v(s, 'tdr')} | "
                     f"{_v(s, 'collision_rate')} | {_v(s, 'dt')} |")
    return "\n".join(lines) + "\n"


def plot(curve: dict, path: Path, label: str = "reference policy (the noise's mean)",
         others: dict[str, dict] | None = None) -> None:
    """The curve's three panels; ``others`` (label -> another curve record, e.g. the same recipe
    on other recorded flights) are drawn beside it, fainter, their sizes only."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    xs = [p["train_targets"] for p in curve["points"]]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    for ax, (key, title) in zip(axes, (("ssr_evidence", "evidence SSR (%)"), ("tdr", "TDR (%)"),
                                       ("collision_rate", "collisions (%)"))):
        m = [p["summary"][key]["mean"] for p in curve["points"]]
        sd = [p["summary"][key]["std"] for p in curve["points"]]
        ax.errorbar(xs, m, yerr=sd, marker="o", capsize=3, label=label)
        for (name, other), marker in zip((others or {}).items(), "^vD<>"):
            ax.plot([p["train_targets"] for p in other["points"]], [p["summary"][key]["mean"] for p in other["points"]],
                    marker=marker, ls="-", alpha=0.55, label=name)
        if all("sampled" in p for p in curve["points"]):
            ax.errorbar(xs, [p["sampled"][key]["mean"] for p in curve["points"]],
                        yerr=[p["sampled"][key]["std"] for p in curve["points"]], marker="s", ls="--",
                        capsize=3, alpha=0.7, label="the same, from noise")
        for b, style in zip(("stay", "random", "expert"), (":", "--", "-.")):
            s = curve["baselines"][b].get(key)
            if s:
                ax.axhline(s["mean"], ls=style, color="grey", lw=1, label=b)
        ax.set_xscale("log")
        ax.set_xlabel("training targets")
        ax.set_title(title)
        ax.set_ylim(-3, 103)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"closed loop on {curve['test_targets']} unseen test targets, {curve['seeds']} seeds")
    fig.tight_layout()
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.learning_curve", description=__doc__.splitlines()[0])
    ap.add_argument("--run", default=str(ROOT / "runs/learn"))
    ap.add_argument("--out", default=str(ROOT / "runs/curve"))
    ap.add_argument("--config", default=str(REFERENCE), help="the training config (default the reference recipe)")
    ap.add_argument("--shares", default="0.25,0.5,1", help="shares of the training targets (default 0.25,0.5,1)")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--plot", help="where the plot goes (default OUT/curve.png; the study's curve, "
                                    "docs/experiments/closed_loop.md, is docs/learning_curve.png)")
    ap.add_argument("--workers", type=int, default=1, help="evaluation processes (fgeqa eval --workers)")
    ap.add_argument("--sampled", action="store_true",
                    help="also fly each share from Gaussian noise (@noise_scale=1), beside the config's inference")
    ap.add_argument("--label", default="reference policy (the noise's mean)", help="the curve's name in the plot")
    ap.add_argument("--compare", action="append", default=[], metavar="LABEL=CURVE_JSON",
                    help="also draw another curve's sizes (its OUT/curve.json), named LABEL; repeatable")
    ap.add_argument("--plot-only", action="store_true",
                    help="train and fly nothing: redraw the plot (and table) from OUT/curve.json")
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    out = Path(a.out)
    others = {}
    for c in a.compare:
        name, sep, f = c.partition("=")
        if not sep or not Path(f).is_file():
            ap.error(f"--compare {c!r}: want LABEL=CURVE_JSON, an existing curve.json")
        others[name] = json.loads(Path(f).read_text())
    if a.plot_only:
        if not (out / "curve.json").is_file():
            ap.error(f"--plot-only: no {out / 'curve.json'} (run the curve first)")
        curve = json.loads((out / "curve.json").read_text())
    else:
        out.mkdir(parents=True, exist_ok=True)
        curve = run(Path(a.run), out, Path(a.config), [float(s) for s in a.shares.split(",")], a.seeds,
                    not a.quiet, a.workers, a.sampled)
    plot(curve, Path(a.plot) if a.plot else out / "curve.png", a.label, others)
    print(table(curve))
    return 0


if __name__ == "__main__":
    sys.path[0] = str(ROOT)
    sys.exit(main())
