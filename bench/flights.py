"""Real-flight import speed: frames per second of ``fgeqa import flights`` on simulated fixtures.

One simulated flight (``pipeline.flights.fixtures``: the smoke spec's first target, rendered at
30 fps, 640x360) is written as an H.264 MP4 and as telemetry in each format; each is imported
into a fresh run folder (parse, checks, interpolation, decoding every source frame, crop and
resize to 224x224, the unit's files and records), and publish is timed apart. Figures: output
frames (10 Hz) and source frames decoded per second of import, per format.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

from pipeline.geometry import Camera

from .legibility import cpu_model


def main() -> str:
    import yaml

    from pipeline.flights import fixtures
    from pipeline.flights.config import load_flights
    from pipeline.flights.importer import import_flights
    sim = fixtures.simulate(fps=30.0, seconds=0, camera=Camera(width=640, height=360, fov_deg=50.0))
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        written = {k.replace("-", "_"): fixtures.write_flight(sim, tmp / "in", k) for k in fixtures.FORMATS}
        ff_path = fixtures.flights_yaml(sim, written, tmp / "in")
        data = yaml.safe_load(ff_path.read_text())
        data["frames"] = {"width": 224, "height": 224}
        for flight in data["flights"]:
            one = dict(data, flights=[flight])
            p = tmp / "in" / f"{flight['id']}.yaml"
            p.write_text(yaml.safe_dump(one))
            t0 = time.perf_counter()
            s = import_flights(load_flights(p), tmp / f"run-{flight['id']}", progress=False, publish_run=False)
            dt = time.perf_counter() - t0
            r = s.reports[0]
            src = int(round((len(sim.poses) / sim.fps - flight["trim_in_s"]) * sim.fps))
            rows.append((flight["id"], r.status, r.frames, src, dt))
    lines = [f"Machine: {cpu_model()}, `python -m bench flights` (one process, nice 19, other jobs running).",
             f"Fixture: a {len(sim.poses) / sim.fps:.1f} s simulated flight, 640x360 H.264 at 30 fps, imported to "
             f"224x224 at 10 Hz.", "",
             "| telemetry | status | output frames | source frames | import s | output frames/s | source frames/s |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]
    for fid, status, n, src, dt in rows:
        lines.append(f"| {fid} | {status} | {n} | {src} | {dt:.2f} | {n / dt:.0f} | {src / dt:.0f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(main())
