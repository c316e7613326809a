"""The policy learns from its own flights: DAgger rounds with stage 4's planner as the teacher.

    python -m bench.dagger bench/configs/dagger_learn.yaml [--rounds K] [--plot-only]

A round r (1..K) of the config's policy π_{r-1} (round 0: ``init``):

1. fly the run's **train** split, from its recorded starts and from ``fresh_starts`` fresh ones
   per item, writing the visited states (``fgeqa eval --record-states``);
2. aggregate: the run's spec with ``aggregate.states`` listing rounds 1..r, run into a round
   folder that starts as hard links of the previous one's stages (nothing already built is built
   again; a round whose flights are unchanged keeps its corrections), so the dataset is the
   recorded flights plus every round's expert corrections;
3. fine-tune π_{r-1} on it (``fgeqa train --init``, the config's ``train_config`` and ``steps``);
4. fly π_r on the **test** split (unseen targets), ``test_seeds`` seeds.

Each step is one ``fgeqa`` command, logged in ``OUT/commands.sh``, and is skipped when its output
is there, so a killed driver resumes where it was. Writes ``OUT/dagger.json``, ``OUT/dagger.md``
(the round table: frames added, evidence SSR, TDR, collisions by what was hit, DT) and the plot.
"""
from __future__ import annotations

import argparse
import json
import os
import shlex
import shutil
import subprocess
import sys
from dataclasses import asdict, dataclass, field
from pathlib import Path

from pipeline.spec import AggregateSpec

ROOT = Path(__file__).resolve().parents[1]


class DaggerConfigError(ValueError):
    pass


@dataclass(frozen=True)
class DaggerConfig:
    """The loop's settings; paths are relative to the config file's folder."""
    spec: str = ""                  # the dataset spec whose run the rounds aggregate over
    run: str = ""                   # that spec's built run folder
    init: str = ""                  # round 0's policy: a checkpoint folder
    train_config: str = ""          # the fine-tuning recipe (fgeqa train --config)
    out: str = ""                   # the loop's folder
    plot: str = ""                  # the plot (default OUT/dagger.png)
    label: str = "dagger"           # policy labels: LABEL-r0, LABEL-r1, ...
    rounds: int = 3
    steps: int = 1000               # fine-tuning steps a round
    train_seeds: int = 1            # seeds flown on the train split each round
    fresh_starts: int = 1           # fresh starts flown per train item and seed
    test_seeds: int = 3
    workers: int = 2                # fgeqa eval / fgeqa run processes
    aggregate: AggregateSpec = field(default_factory=AggregateSpec)   # each round's, but its states
    base_dir: str = field(default="", metadata={"internal": True})

    def path(self, p: str) -> Path:
        return (Path(self.base_dir) / p).resolve()


def _check(c: DaggerConfig) -> None:
    from pipeline.spec import SpecError
    for name in ("spec", "run", "init", "train_config", "out"):
        if not getattr(c, name):
            raise SpecError(f"{name}: is required")
    for name in ("spec", "train_config"):
        if not c.path(getattr(c, name)).is_file():
            raise SpecError(f"{name}: no such file '{getattr(c, name)}'")
    if not (c.path(c.run) / "manifest.json").is_file():
        raise SpecError(f"run: '{c.run}' is not a built run folder (no manifest.json)")
    if not (c.path(c.init) / "model.safetensors").is_file():
        raise SpecError(f"init: '{c.init}' is not a checkpoint folder (no model.safetensors)")
    if c.rounds < 1 or c.steps < 1 or c.train_seeds < 1 or c.test_seeds < 1 or c.workers < 1 or c.fresh_starts < 0:
        raise SpecError("rounds, steps, train_seeds, test_seeds, workers: must be at least 1; fresh_starts at least 0")


def load_config(path: str | Path) -> DaggerConfig:
    from pipeline.spec import read_layered_yaml, typed_from_dict
    p = Path(path)
    return typed_from_dict(DaggerConfig, read_layered_yaml(p, DaggerConfigError, "DAgger config"),
                           str(p.parent.resolve()), str(p), _check, error=DaggerConfigError)


def prepare_round_run(src: Path, dst: Path) -> None:
    """A round's run folder: hard links of ``src``'s stage records and unit files (a stage
    replaces a file by renaming a new one onto it, so the links never change under ``src``), and
    copies of its review logs and reply cache. Built once; a folder already there is left alone."""
    if dst.exists():
        return
    tmp = dst.with_name(dst.name + ".tmp")
    if tmp.exists():
        shutil.rmtree(tmp)        # a half-made copy of our own from a killed driver
    tmp.mkdir(parents=True)
    shutil.copytree(src / "stages", tmp / "stages", copy_function=os.link)
    for sub in ("reviews", "cache"):
        if (src / sub).is_dir():
            shutil.copytree(src / sub, tmp / sub)
    tmp.rename(dst)


class Loop:
    def __init__(self, cfg: DaggerConfig, quiet: bool = False):
        self.cfg, self.quiet = cfg, quiet
        self.out = cfg.path(cfg.out)
        self.run_dir = cfg.path(cfg.run)

    def rdir(self, r: int) -> Path:
        return self.out / f"round-{r}"

    def ckpt(self, r: int) -> Path:
        return self.cfg.path(self.cfg.init) if r == 0 else self.rdir(r) / "model"

    def fgeqa(self, *args) -> None:
        cmd = [sys.executable, "-m", "pipeline.cli", *map(str, args)] + (["--quiet"] if self.quiet else [])
        line = "fgeqa " + " ".join(shlex.quote(str(a)) for a in args)
        self.out.mkdir(parents=True, exist_ok=True)
        with open(self.out / "commands.sh", "a") as f:
            f.write(line + "\n")
        print(f"$ {line}", flush=True)
        r = subprocess.run(cmd, cwd=ROOT)
        if r.returncode != 0:
            raise SystemExit(f"bench.dagger: `{line}` failed with exit status {r.returncode}")

    def test_eval(self, r: int) -> Path:
        out = self.rdir(r) / "eval-test"
        if not (out / "metrics.json").is_file():
            c = self.cfg
            self.fgeqa("eval", self.run_dir, "--split", "test", "--policy", f"{c.label}-r{r}={self.ckpt(r)}",
                       "--seeds", c.test_seeds, "--workers", c.workers, "--gif", 0, "--out", out)
        return out / "metrics.json"

    def round(self, r: int) -> None:
        c, d = self.cfg, self.rdir(r)
        states = d / "states.json"
        if not states.is_file():
            self.fgeqa("eval", self.run_dir, "--split", "train", "--policy", f"{c.label}-r{r - 1}={self.ckpt(r - 1)}",
                       "--seeds", c.train_seeds, "--fresh-starts", c.fresh_starts, "--record-states", states,
                       "--workers", c.workers, "--gif", 0, "--plots", 0, "--out", d / "eval-train")
        spec = d / "spec.yaml"
        if not spec.is_file():
            import yaml

            from pipeline.files import write_atomic
            body = {"extends": str(c.path(c.spec)),
                    "aggregate": {**asdict(c.aggregate),
                                  "states": [str(self.rdir(k) / "states.json") for k in range(1, r + 1)]}}
            write_atomic(spec, f"# DAgger round {r} (bench/dagger.py)\n" + yaml.safe_dump(body, sort_keys=False))
        prepare_round_run(self.run_dir if r == 1 else self.rdir(r - 1) / "run", d / "run")
        self.fgeqa("run", spec, "--out", d / "run", "--workers", c.workers)
        model = self.ckpt(r)
        if not (model / "model.safetensors").is_file():
            resume = ["--resume"] if (model / "checkpoints").is_dir() else []
            self.fgeqa("train", d / "run" / "manifest.json", "--stage", 1, "--config", c.path(c.train_config),
                       "--init", self.ckpt(r - 1), "--out", model, "--steps", c.steps, *resume)

    def run(self, rounds: int) -> dict:
        self.test_eval(0)
        for r in range(1, rounds + 1):
            self.round(r)
            self.test_eval(r)
        return self.table_data(rounds)

    def table_data(self, rounds: int) -> dict:
        rows = []
        base = json.loads((self.run_dir / "manifest.json").read_text())
        base_frames = sum(s["frames"] for s in base["shards"])
        for r in range(0, rounds + 1):
            mpath = self.rdir(r) / "eval-test" / "metrics.json"
            if not mpath.is_file():
                break
            m = json.loads(mpath.read_text())
            pol = next(iter(m["policies"].values()))
            row = {"round": r, "summary": pol["summary"], "collided_with": pol["collided_with"],
                   "items": m["items"], "seeds": len(m["seeds"]), "frames_added": 0, "episodes_added": 0}
            if r:
                man = json.loads((self.rdir(r) / "run" / "manifest.json").read_text())
                agg = man["stages"].get("6_aggregate", {})
                row["frames_added"] = agg.get("round_frames", {}).get(str(r), 0)
                row["episodes_added"] = sum(1 for e in man["episodes"] if e.get("round") == r)
                tr = json.loads((self.rdir(r) / "eval-train" / "metrics.json").read_text())
                row["train_flights"] = next(iter(tr["policies"].values()))["summary"]
            rows.append(row)
        return {"config": {k: v for k, v in asdict(self.cfg).items() if k != "base_dir"},
                "base_frames": base_frames, "test_items": rows[0]["items"] if rows else 0, "rounds": rows}


def _v(s: dict, k: str) -> str:
    x = s.get(k)
    return "--" if not x else f"{x['mean']:.1f}"


def table(data: dict) -> str:
    lines = [f"DAgger rounds: the test split's {data['test_items']} items (unseen targets), "
             f"{data['rounds'][0]['seeds'] if data['rounds'] else 0} seeds; the base run holds {data['base_frames']:,} frames.",
             "", "| round | frames added | corrections | evidence SSR (%) | SSR (%) | TDR (%) | collisions (%) | "
             "what was hit | DT (m) |", "| ---: | ---: | ---: | ---: | ---: | ---: | ---: | --- | ---: |"]
    for row in data["rounds"]:
        s = row["summary"]
        hit = ", ".join(f"{k} {v}" for k, v in sorted(row["collided_with"].items(), key=lambda kv: -kv[1])) or "--"
        lines.append(f"| {row['round']} | {row['frames_added']:,} | {row['episodes_added']} | {_v(s, 'ssr_evidence')} | "
                     f"{_v(s, 'ssr')} | {_v(s, 'tdr')} | {_v(s, 'collision_rate')} | {hit} | {_v(s, 'dt')} |")
    return "\n".join(lines) + "\n"


def plot(data: dict, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = data["rounds"]
    xs = [r["round"] for r in rows]
    fig, axes = plt.subplots(1, 3, figsize=(12, 3.6))
    for ax, (key, title, goal) in zip(axes, (("ssr_evidence", "evidence SSR (%)", 55), ("tdr", "TDR (%)", None),
                                             ("collision_rate", "collisions (%)", 3))):
        ax.plot(xs, [r["summary"][key]["mean"] for r in rows], marker="o")
        if goal is not None:
            ax.axhline(goal, ls="--", color="grey", lw=1, label=f"goal {goal}%")
            ax.legend(fontsize=8)
        ax.set_xticks(xs)
        ax.set_xlabel("DAgger round")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    fig.suptitle(f"DAgger on {data['test_items']} unseen test items")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m bench.dagger", description=__doc__.splitlines()[0],
                                 epilog="The config's fields: see DaggerConfig in bench/dagger.py and docs/dagger.md.")
    ap.add_argument("config", help="the loop's YAML config (e.g. bench/configs/dagger_learn.yaml)")
    ap.add_argument("--rounds", type=int, help="rounds to run (default: the config's)")
    ap.add_argument("--plot-only", action="store_true", help="run nothing: the table and plot from what is there")
    ap.add_argument("--quiet", action="store_true", help="no progress bars in the commands")
    a = ap.parse_args(argv)
    try:
        cfg = load_config(a.config)
    except DaggerConfigError as e:
        print(f"bench.dagger: {e}", file=sys.stderr)
        return 2
    loop = Loop(cfg, a.quiet)
    rounds = a.rounds or cfg.rounds
    data = loop.table_data(rounds) if a.plot_only else loop.run(rounds)
    from pipeline.files import write_atomic, write_json_atomic
    write_json_atomic(loop.out / "dagger.json", data)
    write_atomic(loop.out / "dagger.md", table(data))
    if data["rounds"]:
        plot(data, cfg.path(cfg.plot) if cfg.plot else loop.out / "dagger.png")
    print(table(data))
    return 0


if __name__ == "__main__":
    sys.path[0] = str(ROOT)
    sys.exit(main())
