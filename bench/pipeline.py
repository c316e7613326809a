"""Pipeline benchmark: throughput on 1 and 2 local workers and a three-node Ray cluster, what Ray
moves without a shared disk, the per-frame costs the planner uses, and the plan checked on a run.

- scaling: the bench spec (4 targets, 224x224) with 1 local worker, 2 local workers and a Ray
  cluster started with Ray's CLI (a head with no CPUs and two one-CPU worker nodes,
  ``tests/ray_cluster.py``), no shared disk (the driver writes everything); each ``REPEATS``
  times, interleaved; frames/s of stage 4 and of the whole run, as ratios to 1 local worker;
- bytes moved per unit and stage through Ray's object store, and the driver's write throughput;
- costs: a calibration run (all nine environments) gives seconds per frame of each stage, bytes
  per frame and the rates only rendering can tell (``pipeline.plan.measure``); written to
  ``pipeline/costs.json`` for ``fgeqa plan``;
- the check: ``manifests/plan_check.yaml`` planned, then run with 2 local workers: planned
  against actual trajectories, frames, core-seconds and wall time;
- the plan of ``manifests/paper_scale.yaml``;
- the full default run, read from ``runs/default/run_report.json`` when ``make dataset`` left it.
"""
from __future__ import annotations

import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path

from bench import cpu_model

ROOT = Path(__file__).resolve().parent.parent
COMMAND = "python -m bench pipeline"
REPEATS = 2

SPEC = {
    "name": "bench", "seed": 11,
    "environments": [{"name": "urban_block", "scenes": 2}, {"name": "industrial_zone", "scenes": 2}],
    "starts": {"per_target": 1},
    "hemisphere": {"azimuth_step_deg": 45, "elevations_deg": [25, 50]},
    "endpoints": {"max_per_target": 1},
}

# The costs' calibration run: every environment, three scenes each, the default dataset's shape.
ENVIRONMENTS = ("urban_block", "industrial_zone", "construction_site", "residential", "lakeside_pier",
                "campsite", "beach", "snow_field", "informal_settlement")
CALIBRATION = {
    "name": "calibration", "seed": 90210,
    "environments": [{"name": e, "scenes": 3} for e in ENVIRONMENTS],
    "starts": {"per_target": 1, "yaw_offsets_deg": [0, 20, -20]},
    "endpoints": {"max_per_target": 2},
}
CHECK_SPEC = ROOT / "manifests" / "plan_check.yaml"
PAPER_SPEC = ROOT / "manifests" / "paper_scale.yaml"


def fgeqa(*args, timeout: float = 3600) -> subprocess.CompletedProcess:
    r = subprocess.run([sys.executable, "-m", "pipeline.cli", *map(str, args)], cwd=ROOT, capture_output=True,
                       text=True, timeout=timeout, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    if r.returncode != 0:
        raise RuntimeError(f"fgeqa {' '.join(map(str, args))} failed:\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}")
    return r


def write_spec(d: dict, path: Path) -> Path:
    import yaml
    path.write_text(yaml.safe_dump(d, sort_keys=False))
    return path


def run_once(spec: Path, out: Path, *args) -> dict:
    """One ``fgeqa run`` in a subprocess; its report, with the load average it started under."""
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    fgeqa("run", spec, "--out", out, "--quiet", *args)
    wall = time.perf_counter() - t0
    rep = json.loads((out / "run_report.json").read_text())
    stages = {s["title"]: s for s in rep["stages"]}
    s4 = stages["trajectories"]
    return {"load": load, "process_s": wall, "run_s": sum(s["wall_s"] for s in rep["stages"]),
            "fps4": s4["new_frames"] / s4["wall_s"], "frames": sum(s["new_frames"] for s in rep["stages"]),
            "transfer": rep.get("transfer"), "report": rep}


# -- scaling ---------------------------------------------------------------------------------------

def scaling(tmp: Path) -> tuple[list[str], dict]:
    sys.path.insert(0, str(ROOT / "tests"))
    from ray_cluster import RayCluster
    spec = write_spec(SPEC, tmp / "bench.yaml")
    runs = {"1 local worker": [], "2 local workers": [], "Ray, 3 nodes (2 worker CPUs), no shared disk": []}
    with RayCluster(workers=2) as cluster:
        for r in range(REPEATS):
            for name, args in (("1 local worker", ["--workers", "1"]), ("2 local workers", ["--workers", "2"]),
                               ("Ray, 3 nodes (2 worker CPUs), no shared disk",
                                ["--executor", "ray", "--ray-address", cluster.address])):
                runs[name].append(run_once(spec, tmp / f"scale-{r}-{len(runs[name])}-{name[:5].strip()}", *args))
    base4 = statistics.median(x["fps4"] for x in runs["1 local worker"])
    base = statistics.median(x["frames"] / x["run_s"] for x in runs["1 local worker"])
    lines = ["| executor | stage 4 frames/s (each run) | ratio to 1 worker | whole run frames/s | ratio | "
             "process wall s (with start-up) | load average at start |",
             "| --- | --- | ---: | ---: | ---: | --- | --- |"]
    for name, xs in runs.items():
        f4 = statistics.median(x["fps4"] for x in xs)
        fa = statistics.median(x["frames"] / x["run_s"] for x in xs)
        each = ", ".join(f"{x['fps4']:.1f}" for x in xs)
        walls = ", ".join(f"{x['process_s']:.0f}" for x in xs)
        loads = ", ".join(f"{x['load']:.1f}" for x in xs)
        lines.append(f"| {name} | {each} | {f4 / base4:.2f}x | {fa:.1f} | {fa / base:.2f}x | {walls} | {loads} |")
    one = runs["1 local worker"][0]["report"]["stages"]
    s4 = next(s for s in one if s["title"] == "trajectories")
    lines += ["", f"Stage 4 wall time inside pybullet's renderer, 1 local worker: {100 * s4['render_s'] / s4['wall_s']:.1f}% "
                  f"(target >= 85%)."]
    ray_runs = runs["Ray, 3 nodes (2 worker CPUs), no shared disk"]
    two = statistics.median(x["fps4"] for x in runs["2 local workers"])
    ray4 = statistics.median(x["fps4"] for x in ray_runs)
    summary = {"ray_vs_local2": ray4 / two, "frames": runs["1 local worker"][0]["frames"],
               "transfer": ray_runs[-1]["transfer"], "ray_report": ray_runs[-1]["report"]}
    return lines, summary


def transfer_table(transfer: dict) -> tuple[list[str], float]:
    lines = ["| stage | units | to the worker, per unit | back to the driver, per unit | driver write |",
             "| --- | ---: | ---: | ---: | ---: |"]
    total_b, total_s = 0, 0.0
    for stage, t in sorted(transfer.items()):
        n = max(1, t["units"])
        rate = t["bytes_from_workers"] / t["driver_write_s"] / 1e6 if t["driver_write_s"] else float("nan")
        lines.append(f"| {stage} | {t['units']} | {t['bytes_to_workers'] / n / 1e3:.1f} KB | "
                     f"{t['bytes_from_workers'] / n / 1e3:.1f} KB | {rate:.0f} MB/s |")
        total_b += t["bytes_from_workers"]
        total_s += t["driver_write_s"]
    return lines, (total_b / total_s if total_s else 0.0)


def driver_write_throughput(tmp: Path, mb: int = 64, files: int = 8) -> float:
    """The driver's write path alone (``transfer.apply``: temporary name, rename, fsynced record)
    on results like stage 4's, ``files`` results of ``mb / files`` MB; bytes/s."""
    from pipeline.executors.transfer import UnitResult, apply
    from pipeline.run_folder import RunFolder
    folder = RunFolder(tmp / "write-test")
    data = os.urandom(mb * 1024 * 1024 // files)
    t0 = time.perf_counter()
    for i in range(files):
        apply(folder, UnitResult("4_trajectories", f"s-{i:03d}/t0", b"{}", {f"s-{i:03d}__t0.mcap": data}))
    return mb * 1024 * 1024 / (time.perf_counter() - t0)


# -- costs and the check ------------------------------------------------------------------------

def overheads(spec_dict: dict, repeats: int = 3) -> dict:
    """Per environment: CPU seconds to build a scene, and to build it and open its World (with its
    collision manager and its target's isolated renderers), the median over the first
    ``repeats`` scenes of the spec."""
    import numpy as np

    from pipeline.geometry import Pose
    from pipeline.spec import spec_from_dict
    from pipeline.world import build_scene, open_world
    spec = spec_from_dict(spec_dict, base_dir=str(ROOT))
    camera = spec.camera.camera()
    out = {}
    for env in ENVIRONMENTS:
        scene_s, world_s = [], []
        for plan in [p for p in spec.scene_plans() if p.environment == env][:repeats]:
            t0 = time.process_time()
            scene = build_scene(plan, spec)
            t1 = time.process_time()
            world = open_world(scene, spec)
            world.collision
            # a unit's first evidence query loads its isolated bodies into their own renderers:
            # once a unit, so counted here; the second query is what each further view costs
            target = scene.targets[0]
            pose = Pose.looking_at(np.asarray(target.centre) + [6.0, 0.0, 4.0], target.centre)
            t2 = time.process_time()
            world.evidence(pose, camera, target.id)
            t3 = time.process_time()
            world.evidence(pose, camera, target.id)
            t4 = time.process_time()
            world.close()
            scene_s.append(t1 - t0)
            world_s.append((t2 - t0) + max(0.0, (t3 - t2) - (t4 - t3)))
        out[env] = {"scene": statistics.median(scene_s), "world": statistics.median(world_s)}
    return out


def frames_ratio(run: Path, spec) -> float:
    """Frames per trajectory flown over frames per planned pair, target by target (the endpoints
    chosen after rendering are not a uniform draw of the candidates)."""
    from pipeline.plan import survey
    from pipeline.run_folder import TRAJECTORIES, RunFolder
    surveyed = {t.unit: t for _, _, ts in survey(spec, sample=0).values() for t in ts}
    share = spec.perturbation.share
    actual = planned = 0.0
    for uid, t in surveyed.items():
        rec = RunFolder(run).record(TRAJECTORIES, uid)
        if rec["episodes"] and t.frames:
            actual += rec["summary"]["frames"]
            planned += len(rec["episodes"]) * (statistics.mean(t.frames) + share * statistics.mean(t.perturbed_extra))
    return actual / planned if planned else 1.0


def calibrate(tmp: Path, cpu: str, write_bps: float) -> tuple[dict, dict]:
    from pipeline.plan import COSTS_PATH, measure
    from pipeline.spec import spec_from_dict
    spec_path = write_spec(CALIBRATION, tmp / "calibration.yaml")
    out = tmp / "calibration"
    run = run_once(spec_path, out, "--workers", "2")
    spec = spec_from_dict(CALIBRATION, base_dir=str(tmp))
    m = measure(out, overheads=overheads(CALIBRATION), frames_ratio=frames_ratio(out, spec))
    m["driver_write_bytes_per_s"] = round(write_bps)
    m["about"] = {"command": COMMAND, "cpu": cpu, "date": datetime.now(timezone.utc).strftime("%Y-%m-%d"),
                  "run": f"calibration spec of bench/pipeline.py: 9 environments x 3 scenes, 1 start x 3 yaw "
                         f"offsets, up to 2 endpoints; 2 local workers; {run['frames']} frames",
                  "note": "CPU seconds of the process running each unit (publish: the driver's)"}
    COSTS_PATH.write_text(json.dumps(m, indent=1, sort_keys=True) + "\n")
    return m, run


def check(tmp: Path) -> list[str]:
    from pipeline.plan import Costs, plan_spec
    from pipeline.spec import load_spec
    spec = load_spec(CHECK_SPEC)
    t0 = time.perf_counter()
    plan = plan_spec(spec, Costs.load(), sample=0)
    plan_s = time.perf_counter() - t0
    out = tmp / "check"
    run = run_once(CHECK_SPEC, out, "--workers", "2")
    rep = run["report"]
    stages = {s["title"]: s for s in rep["stages"]}
    traj = sum(len(json.loads(p.read_text())["episodes"]) for p in (out / "stages" / "4_trajectories").glob("*.json"))
    manifest = json.loads((out / "manifest.json").read_text())
    pub = stages["publish shards + manifest"]
    cpu = sum(sum(s.get("unit_cpu_s", {}).values()) for s in rep["stages"][:5]) + pub["cpu_s"]
    busy = sum(sum(s.get("unit_s", {}).values()) for s in rep["stages"][:5]) + pub["wall_s"]
    rows = [("trajectories", plan.total("trajectories"), traj),
            ("frames, stage 4", plan.total("frames"), stages["trajectories"]["new_frames"]),
            ("frames, all stages", plan.total("views") + plan.total("candidates") + plan.total("frames"), run["frames"]),
            ("published episodes", plan.total("published"), len(manifest["episodes"])),
            ("core-seconds (CPU time of the units + publish)", sum(plan.core_s().values()), cpu),
            ("wall time on 2 cores (s)", plan.wall_s(2), run["run_s"])]
    lines = [f"`fgeqa plan manifests/plan_check.yaml` ({plan_s:.0f} s, every scene surveyed) against "
             f"`fgeqa run manifests/plan_check.yaml --workers 2` (load average {run['load']:.1f} at its start):", "",
             "| quantity | planned | actual | planned / actual |", "| --- | ---: | ---: | ---: |"]
    for name, p, a in rows:
        lines.append(f"| {name} | {p:,.0f} | {a:,.0f} | {p / a:.2f} |" if a else f"| {name} | {p:,.0f} | {a} | - |")
    lines += ["", f"The units' wall time was {busy / cpu:.2f}x their CPU time in that run (1.00 on an idle "
                  f"machine): the wall-time row holds where the cores are the run's own."]
    return lines


def paper_plan() -> list[str]:
    from pipeline.plan import Costs, plan_spec, render_plan
    from pipeline.spec import load_spec
    t0 = time.perf_counter()
    plan = plan_spec(load_spec(PAPER_SPEC), Costs.load())
    took = time.perf_counter() - t0
    return [f"`fgeqa plan manifests/paper_scale.yaml` (took {took:.0f} s):", "",
            *render_plan(plan, source="manifests/paper_scale.yaml").splitlines()]


def main() -> str:
    cpu = cpu_model()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        scale_lines, summary = scaling(tmp)
        moved, run_bps = transfer_table(summary["transfer"])
        write_bps = driver_write_throughput(tmp)
        costs, calib = calibrate(tmp, cpu, write_bps)
        check_lines = check(tmp)
    lines = [
        "## Pipeline",
        "",
        f"`{COMMAND}` on {cpu} ({os.cpu_count()} cores; the load average at the start of each run is "
        f"given: above the worker count, the machine was shared and the timings are noisy), "
        f"Python {platform.python_version()}.",
        "",
        "### Scaling: local workers and a three-node Ray cluster",
        "",
        f"Spec: 2 urban + 2 industrial scenes, 1 target each, 1 start x 5 yaw offsets, 1 endpoint; "
        f"{summary['frames']} frames at 224x224 (stage 4 the most). Each configuration {REPEATS} times, "
        f"interleaved; ratios of the medians. The Ray cluster: `ray start --head --num-cpus 0` and two "
        f"`ray start --address ... --num-cpus 1` worker nodes on this machine, driver on the head, no "
        f"shared disk (the driver writes every file).",
        "",
        *scale_lines,
        "",
        f"Ray without a shared disk against 2 local workers, stage 4: **{summary['ray_vs_local2']:.2f}x** "
        f"(target: within 15%, i.e. >= 0.85x).",
        "",
        "### What a unit moves through the object store (the Ray run above)",
        "",
        *moved,
        "",
        f"Driver write throughput: {run_bps / 1e6:.0f} MB/s over that run's results; "
        f"{write_bps / 1e6:.0f} MB/s for 64 MB of stage-4-like results alone (`transfer.apply`: temporary "
        f"name, rename, fsynced record). At 224x224 a frame of stage 4 is about "
        f"{costs['bytes']['4_trajectories'] / 1e3:.1f} KB, so the driver keeps up with about "
        f"{write_bps / costs['bytes']['4_trajectories'] / 25:.0f} cores rendering 25 frames/s each.",
        "",
        "### Per-frame costs (`pipeline/costs.json`, what `fgeqa plan` reads)",
        "",
        f"From the calibration run ({costs['about']['run']}; {calib['run_s']:.0f} s); core-seconds per item, "
        f"all environments pooled (a unit's scene build / World open taken out: "
        f"{costs['seconds']['*']['scene']:.2f} s / {costs['seconds']['*']['world']:.2f} s a unit):",
        "",
        "| stage | per | core-seconds | bytes in the stage folder |", "| --- | --- | ---: | ---: |",
    ]
    from pipeline.plan import COST_UNITS
    b = costs["bytes"]
    for st in ("1_initial_views", "2_visibility", "3_endpoints", "4_trajectories", "5_qa", "publish"):
        size = {"1_initial_views": b["1_initial_views"], "3_endpoints": b["3_endpoints"],
                "4_trajectories": b["4_trajectories"], "publish": b["shards"]}.get(st)
        shown = f"{size:,.0f}" if size else "-"
        lines.append(f"| {st} | {COST_UNITS[st].rstrip('s')} | {costs['seconds']['*'][st]:.4f} | {shown} |")
    lines += ["", f"Records: {b['records'] / 1e3:.0f} KB a target, all stages. Frames per trajectory flown / per "
                  f"planned pair: {costs['frames_ratio']:.3f}.", "",
              "### The plan against a real run", "", *check_lines, "",
              "### The paper's scale", "", *paper_plan()]
    return "\n".join(lines + default_run_section())


def default_run_section() -> list[str]:
    """The full default run, from the report ``make dataset`` leaves in runs/default."""
    lines = []
    rep = ROOT / "runs" / "default" / "run_report.json"
    man = ROOT / "runs" / "default" / "manifest.json"
    if rep.is_file() and man.is_file():
        r = json.loads(rep.read_text())
        m = json.loads(man.read_text())
        total = sum(s["wall_s"] for s in r["stages"])
        frames = sum(s["frames"] for s in m["shards"])
        done = all(s["skipped"] == 0 for s in r["stages"][:5])
        from bench import cpu_model
        lines += ["", f"Full default run (`make dataset`, {r['workers']} workers, {cpu_model()}"
                      f"{'' if done else ', resumed: the last invocation skipped finished units'}): "
                      f"**{total / 60:.1f} min**, {len(m['episodes'])} episodes, {frames} frames.", "",
                  "| stage | wall s | frames/s |", "| --- | ---: | ---: |"]
        for s in r["stages"]:
            fps = f"{s['new_frames'] / s['wall_s']:.1f}" if s.get("new_frames") and s["wall_s"] else "-"
            lines.append(f"| {s['title']} | {s['wall_s']:.1f} | {fps} |")
    else:
        lines += ["", "Full default run: not measured (run `make dataset` first)."]
    return lines


if __name__ == "__main__":
    print(main())
