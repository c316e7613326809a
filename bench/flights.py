"""Real-flight import speed: frames per second of ``fgeqa import flights`` on simulated fixtures.

One simulated flight (``pipeline.flights.fixtures``: the smoke spec's first target, rendered at
``FPS`` and ``SIZE``; set ``FGEQA_BENCH_FLIGHT=640x360@30`` for a larger source) is written as an H.264 MP4 and as telemetry in each format; each is imported
into a fresh run folder (parse, checks, interpolation, decoding every source frame, crop and
resize to 224x224, the unit's files and records), and publish is timed apart. Figures: output
frames (10 Hz) and source frames decoded per second of import, per format.
"""
from __future__ import annotations

import tempfile
import time
from pathlib import Path

from pipeline.geometry import Camera

from . import cpu_model

SIZE, FPS = (192, 108), 15.0     # the tests' fixture; the renderer, not the import, limits a larger one here


def main() -> str:
    import yaml

    from pipeline.flights import fixtures
    from pipeline.flights.config import load_flights
    from pipeline.flights.importer import import_flights
    import os
    import re
    m = re.fullmatch(r"(\d+)x(\d+)@(\d+(?:\.\d+)?)", os.environ.get("FGEQA_BENCH_FLIGHT", ""))
    (w, h), fps = ((int(m.group(1)), int(m.group(2))), float(m.group(3))) if m else (SIZE, FPS)
    sim = fixtures.simulate(fps=fps, seconds=0, camera=Camera(width=w, height=h, fov_deg=40.0))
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
    import os
    load = os.getloadavg()[0]
    lines = [f"Machine: {cpu_model()}, {os.cpu_count()} cores, `python -m bench flights` (one process, nice 19; load "
             f"average {load:.1f} at the end: other jobs share the cores).",
             f"Fixture: a {len(sim.poses) / sim.fps:.1f} s simulated flight, {w}x{h} H.264 at {fps:g} fps, imported "
             f"to 224x224 at 10 Hz; each import also parses, checks and interpolates the log and writes the unit's "
             f"views, MCAP and records (publish not included).", "",
             "| telemetry | status | output frames | source frames | import s | output frames/s | source frames/s |",
             "| --- | --- | ---: | ---: | ---: | ---: | ---: |"]
    for fid, status, n, src, dt in rows:
        lines.append(f"| {fid} | {status} | {n} | {src} | {dt:.2f} | {n / dt:.0f} | {src / dt:.0f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    print(main())
