"""Pipeline benchmark: where stage 4's time goes, scaling with workers, the default run's time.

- renderer share: the time stage 4 spends inside ``World.render`` over its wall time, one worker;
- frames/s of stage 4 with 1 and 2 workers on the same spec (4 targets, so both workers are busy);
- the full default run: read from ``runs/default/run_report.json``, which ``make dataset`` leaves.
"""
from __future__ import annotations

import json
import os
import platform
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

SPEC = {
    "name": "bench", "seed": 11,
    "environments": [{"name": "urban_block", "scenes": 2}, {"name": "industrial_zone", "scenes": 2}],
    "starts": {"per_target": 1},
    "hemisphere": {"azimuth_step_deg": 45, "elevations_deg": [25, 50]},
    "endpoints": {"max_per_target": 1},
}


def _run(workers: int, out: Path):
    from pipeline.executors.local import LocalExecutor
    from pipeline.runner import Runner, default_steps
    from pipeline.spec import spec_from_dict
    spec = spec_from_dict(SPEC, base_dir=str(ROOT))
    t0 = time.perf_counter()
    reports = Runner(spec, out, default_steps(), LocalExecutor(workers), progress=False).run()
    return {r.title: r for r in reports}, time.perf_counter() - t0


def main() -> str:
    with tempfile.TemporaryDirectory() as tmp:
        one, wall1 = _run(1, Path(tmp) / "w1")
        two, wall2 = _run(2, Path(tmp) / "w2")
    s1, s2 = one["trajectories"], two["trajectories"]
    share = s1.render_s / s1.wall_s
    fps1, fps2 = s1.new_frames / s1.wall_s, s2.new_frames / s2.wall_s
    lines = [
        "## Pipeline",
        "",
        f"`python -m bench pipeline` on {platform.machine()} with {os.cpu_count()} cores "
        f"(spec: 2 urban + 2 industrial scenes, 1 target each, 1 start x 5 yaw offsets, 1 endpoint; "
        f"{s1.new_frames} frames of 224x224 in stage 4).",
        "",
        "| measure | value | target |",
        "| --- | ---: | ---: |",
        f"| stage 4 wall time inside pybullet's renderer (1 worker) | {100 * share:.1f}% | >= 85% |",
        f"| stage 4 frames/s, 1 worker | {fps1:.1f} | |",
        f"| stage 4 frames/s, 2 workers | {fps2:.1f} ({fps2 / fps1:.2f}x) | >= 1.7x |",
        f"| whole bench spec, 1 / 2 workers | {wall1:.0f} s / {wall2:.0f} s | |",
    ]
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
        lines += ["", f"Full default run (`make dataset`, {r['workers']} workers"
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
