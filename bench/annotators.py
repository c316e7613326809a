"""Annotator throughput: 1,000 VLM annotations against a loopback server answering in 200 ms, at
concurrency 16 (target <= 20 s), the same again from the response cache (zero requests), and the
cache's raw lookups per second."""
from __future__ import annotations

import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
N_ANNOTATIONS = 1000
CONCURRENCY = 16
LATENCY_S = 0.2
TARGET_S = 20.0
N_LOOKUPS = 20000
COMMAND = "python -m bench annotators"


def main() -> str:
    sys.path.insert(0, str(ROOT / "tests"))
    import annotators
    from annotators import AnnotatorConfig
    from annotators.cache import ResponseCache
    from annotators.client import encode_image
    from vlm_server import VLMServer, synthetic_view

    views = [synthetic_view(i, view_id=f"bench/v{i}") for i in range(N_ANNOTATIONS)]
    with tempfile.TemporaryDirectory() as tmp, VLMServer(latency_s=LATENCY_S) as srv:
        srv.keep_bodies = False
        for i, v in enumerate(views):
            srv.register(encode_image(v.rgb), visibility=("fully", "partially", "invisible")[i % 3])
        cfg = AnnotatorConfig(backend="vlm", model="bench-vl", endpoint=srv.endpoint,
                              concurrency=CONCURRENCY, timeout_s=30.0)
        cache = Path(tmp) / "vlm.sqlite"
        t0 = time.perf_counter()
        out = annotators.build("visibility", cfg, cache).classify(views)
        cold = time.perf_counter() - t0
        cold_requests = srv.requests
        failed = sum(v.failed for v in out)
        srv.reset_counts()
        t0 = time.perf_counter()
        again = annotators.build("visibility", cfg, cache).classify(views)
        warm = time.perf_counter() - t0
        warm_requests = srv.requests
        assert [v.label for v in again] == [v.label for v in out]

        rc = ResponseCache(Path(tmp) / "lookups.sqlite")
        keys = [f"{i:064x}" for i in range(N_LOOKUPS)]
        con = rc._con()
        con.execute("BEGIN")
        for k in keys:
            rc.put(k, "m", '{"visibility": "fully", "reason": "x"}')
        con.execute("COMMIT")
        t0 = time.perf_counter()
        for k in keys:
            rc.get(k)
        lookups = N_LOOKUPS / (time.perf_counter() - t0)

    ideal = N_ANNOTATIONS / CONCURRENCY * LATENCY_S
    ok = "meets" if cold <= TARGET_S else "MISSES"
    return "\n".join([
        "## Annotators (VLM backend, loopback OpenAI-compatible server)",
        "",
        f"`{COMMAND}` on {platform.machine()} with {os.cpu_count()} cores, Python {platform.python_version()}; "
        "server and client in one process (`tests/vlm_server.py`).",
        "",
        f"Visibility annotations of {N_ANNOTATIONS} distinct 224x224 views; the server answers each "
        f"request after {LATENCY_S * 1000:.0f} ms; concurrency {CONCURRENCY}; JPEG + base64 + JSON "
        "schema per request; SQLite response cache.",
        "",
        "| what | figure |",
        "| --- | --- |",
        f"| {N_ANNOTATIONS} annotations, cold cache | {cold:.2f} s ({N_ANNOTATIONS / cold:.0f}/s; "
        f"ideal {ideal:.1f} s; target <= {TARGET_S:.0f} s: {ok}) |",
        f"| requests made / failed units | {cold_requests} / {failed} |",
        f"| the same {N_ANNOTATIONS} again, from the cache | {warm:.2f} s, {warm_requests} requests |",
        f"| cache lookups (one thread, {N_LOOKUPS} keys) | {lookups:,.0f}/s |",
        "",
    ])
