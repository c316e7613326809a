"""Runs units as Ray tasks, on a local Ray (started here) or a running cluster (``address``).
The run folder must be on storage every node sees."""
from __future__ import annotations

from pathlib import Path

from ..stage import RunContext

_worker: RunContext | None = None    # a Ray worker process's context, reused by its next tasks


def _execute_task(spec, run_dir: str, job):
    global _worker
    if _worker is None or _worker.run_dir != Path(run_dir):
        _worker = RunContext(spec, Path(run_dir))
    stage, unit, key = job
    return stage.execute(_worker, unit, key)


class RayExecutor:
    def __init__(self, workers: int, address: str | None = None):
        self.workers = workers
        self.address = address

    def map(self, spec, run_dir: Path, jobs):
        import ray
        if not ray.is_initialized():
            if self.address:
                ray.init(address=self.address, log_to_driver=False)
            else:
                ray.init(num_cpus=max(1, self.workers), include_dashboard=False, log_to_driver=False)
        task = ray.remote(_execute_task)
        spec_ref = ray.put(spec)
        pending = [task.remote(spec_ref, str(run_dir), job) for job in jobs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])

    def close(self):
        pass
