"""A phased stage-1 schedule (``phases:`` in one config) is the chain of ``--init`` calls it
replaces, byte for byte; it resumes across phases; the shipped phased recipes are their chains."""
import dataclasses
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch
import yaml
from safetensors.torch import load_file

sys.path.insert(0, str(Path(__file__).parent))
from synthetic_run import make_run  # noqa: E402

from train.config import DATA_ENCODING, Config, load_config_file, tiny_config  # noqa: E402
from train.trainer import train  # noqa: E402

CONFIGS = Path(__file__).parents[1] / "train" / "configs"
PHASES = [{"name": "first", "steps": 6},
          {"name": "on", "steps": 5, "lr": 5.0e-4, "init_trains": "all", "detour_repeat": 2, "warmup_steps": 2}]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    root = tmp_path_factory.mktemp("phases")
    return make_run(root / "run"), root


def _yaml(path: Path, cfg: Config, **top) -> Path:
    path.write_text(yaml.safe_dump({**json.loads(json.dumps(cfg.to_dict())), **top}))
    return path


def _phased() -> Config:
    return Config.from_dict({**tiny_config(save_every=3).to_dict(), "phases": PHASES}, "test")


def _cli(manifest, out, *args):
    r = subprocess.run([sys.executable, "-m", "pipeline.cli", "train", str(manifest), "--stage", "1", "--out",
                        str(out), "--quiet", *map(str, args)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    return r


def _same_files(a: Path, b: Path, names=("model.safetensors", "live.safetensors", "optimizer.safetensors",
                                          "config.json", "trainer_state.json")):
    for name in names:
        if (a / name).exists() or (b / name).exists():
            assert (a / name).read_bytes() == (b / name).read_bytes(), f"{a / name} != {b / name}"


def test_one_phased_call_gives_the_chains_bytes(run):
    """``fgeqa train --config phased.yaml`` against the chain it replaces: the first phase's config
    alone, then a second call with ``--init`` and the second phase's fields (as `make train` was)."""
    manifest, root = run
    base = tiny_config(save_every=3)
    _cli(manifest, root / "phased", "--config", _yaml(root / "phased.yaml", base, phases=PHASES))
    _cli(manifest, root / "chain-1", "--config", _yaml(root / "one.yaml", base.replace(train={"steps": 6})))
    on = base.replace(train={"lr": 5.0e-4, "init_trains": "all", "warmup_steps": 2}, data={"detour_repeat": 2})
    _cli(manifest, root / "chain-2", "--config", _yaml(root / "two.yaml", on), "--init", root / "chain-1", "--steps", 5)

    out = root / "phased"
    for k, (phase, chain) in enumerate([("1-first", "chain-1"), ("2-on", "chain-2")]):
        steps = PHASES[k]["steps"]
        for ck in sorted((root / chain / "checkpoints").glob("step-*")):
            _same_files(out / "phases" / phase / "checkpoints" / ck.name, ck)
        _same_files(out / "phases" / phase / "checkpoints" / f"step-{steps:06d}", root / chain / "checkpoints" / f"step-{steps:06d}")
        _same_files(out / "phases" / phase, root / chain, ("model.safetensors", "tokenizer.json", "config.json"))
    # OUT/ is the last phase's checkpoint, its losses every phase's
    _same_files(out, root / "chain-2", ("model.safetensors", "tokenizer.json", "config.json"))
    assert json.loads((out / "config.json").read_text())["config"]["data"]["detour_repeat"] == 2
    rows = (out / "loss.csv").read_text().splitlines()
    assert rows[0].endswith(",phase") and len(rows) == 1 + 6 + 5
    assert [r.split(",")[0] for r in rows[1:]] == [str(s) for s in range(11)]
    assert [r.split(",")[2] for r in rows[7:]] == [r.split(",")[2] for r in (root / "chain-2/loss.csv").read_text().splitlines()[1:]]
    # the next stage starts from OUT/ as it did from the chain's last folder
    s2 = tiny_config(stage=2, steps=4, save_every=4)
    train(manifest, root / "s2-phased", s2, init=out, progress=False)
    train(manifest, root / "s2-chain", s2, init=root / "chain-2", progress=False)
    _same_files(root / "s2-phased", root / "s2-chain", ("model.safetensors",))


@pytest.mark.parametrize("stop", [4, 6, 7, 10])
def test_a_phased_run_resumes_where_it_stopped(run, stop):
    """Stopped (as by a kill) inside the first phase, at its end, before the second's first
    checkpoint and inside the second, ``--resume`` reaches the bytes of an uninterrupted run."""
    manifest, root = run
    whole = root / "whole"
    if not (whole / "model.safetensors").exists():
        train(manifest, whole, _phased(), progress=False)
    out = root / f"stopped-{stop}"
    train(manifest, out, _phased(), progress=False, stop_after=stop)
    assert not (out / "model.safetensors").exists()
    train(manifest, out, Config(), resume=True, progress=False)   # the schedule comes from OUT/phases.json
    _same_files(out, whole, ("model.safetensors", "config.json"))
    last = "phases/2-on/checkpoints/step-000005"
    for name in ("live.safetensors", "optimizer.safetensors"):
        a, b = load_file(str(whole / last / name)), load_file(str(out / last / name))
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    loss = lambda d: [r.split(",")[:3] for r in (d / "loss.csv").read_text().splitlines()]
    assert loss(out) == loss(whole)


def _chain_config(path: str, steps: int, init_cfg: Config | None = None) -> Config:
    """The config a call of the old chain trained with: ``--config path --steps steps`` (and, from
    ``--init``, the checkpoint's data encoding)."""
    cfg = Config.from_dict(load_config_file(CONFIGS / path), path).replace(train={"stage": 1, "steps": steps})
    if init_cfg is not None:
        cfg = cfg.replace(data={k: getattr(init_cfg.data, k) for k in DATA_ENCODING})
    return cfg


def _what_trains(cfg: Config) -> Config:
    """stage1_steps only chooses the length when ``steps`` is 0: not once it is set."""
    return dataclasses.replace(cfg.replace(train={"stage1_steps": 0}), phases=())


@pytest.mark.parametrize("recipe, chain", [
    # `make train` before: reference.yaml; then target_more.yaml --init, 4,000, 2,000 and 2,000 steps
    ("reference.yaml", [("reference.yaml", 4000), ("target_more.yaml", 4000), ("target_more.yaml", 2000),
                        ("target_more.yaml", 2000)]),
    # the learning curve's 6,000 steps: learning_curve.yaml (bench.learning_curve's share 1);
    # target_more.yaml --init --steps 2000; detour_more.yaml --init --steps 2000
    ("learning_curve_6000.yaml", [("learning_curve.yaml", 2000), ("target_more.yaml", 2000),
                                  ("detour_more.yaml", 2000)]),
])
def test_the_shipped_phased_recipes_are_their_chains(recipe, chain):
    """Each phase of the shipped recipe trains with exactly the config the chain's call did."""
    cfg = Config.from_dict(load_config_file(CONFIGS / recipe), recipe).replace(train={"stage": 1})
    assert len(cfg.phases) == len(chain)
    before = None
    for i, (path, steps) in enumerate(chain):
        old = _chain_config(path, steps, before)
        assert _what_trains(cfg.phase_config(i)) == _what_trains(old), f"{recipe}: phase {i + 1} is not {path}"
        before = old


def test_bad_phases_are_refused_naming_the_file_and_field(tmp_path):
    cases = [([{"name": "a"}], "phases[1] (a): field 'steps' is missing"),
             ([{"name": "a", "steps": 2, "state_frame": "world"}], "phases[1] (a): field 'state_frame' is not one a phase sets"),
             ([{"name": "a", "steps": 2}, {"name": "a", "steps": 2}], "phases[2]: field 'name'"),
             ([{"name": "a", "steps": 0}], "field 'steps' must be at least 1"),
             ([{"name": "a", "steps": 2, "lr": "fast"}], "phases[1] (a): field 'lr' must be a number"),
             ([{"steps": 2}], "phases[1]: field 'name'"),
             ("4000", "phases: must be a list")]
    for phases, message in cases:
        with pytest.raises(ValueError) as e:
            Config.from_dict({"phases": phases}, "recipe.yaml")
        assert str(e.value).startswith("recipe.yaml: ") and message in str(e.value), str(e.value)


def test_the_command_line_refuses_steps_and_stage_2_with_phases(run, tmp_path):
    manifest, _ = run
    cfg = _yaml(tmp_path / "p.yaml", tiny_config(), phases=PHASES)
    for extra in (["--steps", "3"], ["--stage", "2", "--init", str(tmp_path)]):
        args = ["train", manifest, "--out", tmp_path / "o", "--config", cfg, "--quiet", *extra]
        if "--stage" not in extra:
            args += ["--stage", "1"]
        r = subprocess.run([sys.executable, "-m", "pipeline.cli", *map(str, args)], capture_output=True, text=True)
        assert r.returncode == 2 and str(cfg) in r.stderr and extra[0] in r.stderr, r.stderr
        assert not (tmp_path / "o").exists()
