"""``fgeqa plan``: counts from the stages' own functions, no frame rendered, nothing written; costs
from the committed ``pipeline/costs.json``."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from conftest import ROOT, fgeqa


@pytest.fixture(scope="module")
def depot_run(depot, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("run") / "run"
    fgeqa("run", depot, "--out", out, "--workers", "1", "--stage", "3", "--quiet")
    return out


def test_committed_costs_cover_every_environment():
    from pipeline.plan import Costs
    from pipeline.world.scene import ENVIRONMENTS
    c = Costs.load()
    assert set(ENVIRONMENTS) <= set(c.seconds) and "*" in c.seconds
    for stage in ("1_initial_views", "2_visibility", "3_endpoints", "4_trajectories", "5_qa", "publish"):
        assert c.seconds["*"][stage] >= 0
    assert c.seconds["*"]["4_trajectories"] > 0 and c.bytes["4_trajectories"] > 0 and c.bytes["shards"] > 0
    assert all(len(t) == 3 and all(0 <= x <= 1 for x in t) for t in c.targets["*"])
    assert c.about["cpu"] and c.about["command"] == "python -m bench pipeline"


def test_plan_counts_what_the_stages_build(depot, depot_run):
    """Start views and candidates are exact: the stages' own functions, seeded as the stages seed
    them, on the collision geometry alone."""
    from pipeline.plan import Costs, plan_spec
    from pipeline.spec import load_spec
    plan = plan_spec(load_spec(depot), Costs.load())
    recs = lambda stage: [json.loads(p.read_text()) for p in sorted((depot_run / "stages" / stage).glob("*.json"))]
    views = sum(len(r["views"]) for r in recs("1_initial_views"))
    cands = sum(len(r["candidates"]) for r in recs("3_endpoints"))
    assert plan.total("targets") == 2
    assert plan.total("views") == views and plan.total("candidates") == cands
    assert 0 < plan.total("trajectories") <= plan.total("kept_views") * 1   # max_per_target is 1
    assert plan.total("frames") > 50 * plan.total("trajectories")            # ~100 frames a flight
    assert plan.core_hours() > 0 and plan.wall_s(1) > plan.wall_s(16) > 0


def test_plan_follows_the_stages_candidate_generator(depot, monkeypatch):
    """The planner asks ``endpoints.hemisphere`` (what the stage renders): change it, the plan follows."""
    from pipeline.plan import Costs, plan_spec
    from pipeline.spec import load_spec
    from pipeline.stages import endpoints
    spec = load_spec(depot)
    before = plan_spec(spec, Costs.load()).total("candidates")
    original = endpoints.hemisphere
    monkeypatch.setattr(endpoints, "hemisphere", lambda target, spec: original(target, spec)[:3])
    assert plan_spec(spec, Costs.load()).total("candidates") == 3 * 2 < before


def test_plan_command_prints_the_plan_and_writes_nothing(depot, tmp_path):
    out = tmp_path / "never"
    r = fgeqa("run", depot, "--out", out, "--plan", "--cores", "4", "32")
    assert not out.exists() and not (ROOT / "runs" / "depot").exists()
    assert "| **total** |" in r.stdout and "core-hours" in r.stdout and "| 32 |" in r.stdout
    j = json.loads(fgeqa("plan", depot, "--json", "--cores", "8").stdout)
    assert j["totals"]["targets"] == 2 and set(j["wall_s"]) == {"8"} and j["core_hours"] > 0
    assert f"Trajectory length: mean **{j['mean_length_m']:.1f} m** over the published episodes" in r.stdout


def test_planned_trajectory_length_follows_the_start_distance(depot):
    """The planned mean length is that of the flights ``trajectories.fly`` gives from the starts
    ``start_positions`` draws: starts farther out plan longer flights, by about the extra distance."""
    from dataclasses import replace

    from pipeline.plan import Costs, plan_spec
    from pipeline.spec import load_spec
    spec = load_spec(depot)
    near = plan_spec(spec, Costs.load()).mean_length_m()
    far_spec = replace(spec, starts=replace(spec.starts, distance_m=(24.0, 28.0)))
    far = plan_spec(far_spec, Costs.load()).mean_length_m()
    assert spec.starts.distance_m == (12, 16) and near > 10.0
    assert far - near > 0.8 * (26.0 - 14.0), (near, far)


def test_plan_with_a_bad_costs_file_is_one_clear_line(depot, tmp_path):
    bad = tmp_path / "costs.json"
    bad.write_text("{}")
    r = fgeqa("plan", depot, "--costs", bad, check=False)
    assert r.returncode == 2 and r.stderr.strip().splitlines()[-1].startswith(f"fgeqa: error: {bad}: not a costs file")


def test_paper_scale_spec_plans_about_40k_trajectories():
    """The shipped paper-scale spec, planned on a sample of its scenes."""
    from pipeline.plan import Costs, plan_spec
    from pipeline.spec import load_spec
    from pipeline.paper import MAX_ENVIRONMENT_SHARE, within_paper_mean
    spec = load_spec(ROOT / "manifests" / "paper_scale.yaml")
    plan = plan_spec(spec, Costs.load(), sample=1)
    assert len(plan.environments) == 9
    assert 34_000 <= plan.total("trajectories") <= 46_000, plan.total("trajectories")
    # the paper's shape: five yaw offsets, 30% perturbed, flights averaging 35-45 m (Fig. 5f),
    # no environment above about 20% of the episodes (Fig. 5e)
    assert sorted(spec.starts.yaw_offsets_deg) == [-30, -15, 0, 15, 30] and spec.perturbation.share == 0.3
    assert within_paper_mean(plan.mean_length_m()), plan.mean_length_m()
    assert max(e.published for e in plan.environments) <= MAX_ENVIRONMENT_SHARE * plan.total("published")


def test_sight_lines_predict_the_starts_that_see_their_target():
    """A start behind a building has no sight line to the target and its views are planned as
    dropped; with ``starts.line_of_sight`` the stage picks only starts that see the target."""
    import numpy as np
    from pipeline.plan import _Geometry
    from pipeline.spec import load_spec, spec_from_dict
    from pipeline.stages.initial_views import sees, start_positions, start_rng
    from pipeline.world import build_scene
    spec = load_spec(ROOT / "manifests" / "paper_check.yaml")
    plan = next(p for p in spec.scene_plans() if p.environment == "urban_block")
    scene = build_scene(plan, spec)
    world, target = _Geometry(scene, spec), scene.targets[0]
    centre = np.array(target.centre)
    building = min((b for b in scene.bodies if b.kind == "building"),
                   key=lambda b: np.linalg.norm(np.array(b.position[:2]) - centre[:2]))
    lo, hi = building.world_mesh().bounds
    mid = (lo + hi) / 2
    away = (mid[:2] - centre[:2]) / np.linalg.norm(mid[:2] - centre[:2])
    behind = np.array([*(mid[:2] + away * (np.linalg.norm(hi[:2] - lo[:2]) / 2 + 2.0)), 0.5 * hi[2]])
    assert not sees(world, behind, target)
    assert sees(world, centre + [0.0, 0.0, 15.0], target)
    d = spec.to_dict()
    blind = spec_from_dict(dict(d, starts=dict(d["starts"], line_of_sight=False)))
    rng = lambda: start_rng(spec, f"{plan.id}/t0")
    assert not any(sees(world, p, target) for p in start_positions(world, target, blind, rng()))
    starts = start_positions(world, target, spec, rng())
    assert starts and all(sees(world, p, target) for p in starts)


@pytest.mark.parametrize("name", sorted(str(p.relative_to(ROOT / "manifests")) for p in (ROOT / "manifests").rglob("*.yaml")))
def test_every_shipped_spec_loads(name):
    """Each spec in manifests/ (experiments/ included) passes the same checks ``fgeqa run`` makes before writing anything,
    and is named after its file (the name is the run folder's default, runs/<name>)."""
    from pipeline.spec import load_spec
    assert load_spec(ROOT / "manifests" / name).name == Path(name).stem
