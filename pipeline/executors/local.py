"""A process pool on this machine, one worker per core by default, kept for the whole run
(workers keep their scene cache across stages); one worker runs in-process."""
from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

from ..stage import RunContext

_worker: RunContext | None = None    # a pool worker process's context (set by its initializer)


def _die_with_parent() -> None:
    """A worker must not outlive a killed run and race the rerun on the same unit (Linux)."""
    try:
        import ctypes
        import signal
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _init_worker(spec, run_dir: str) -> None:
    global _worker
    _die_with_parent()
    _worker = RunContext(spec, Path(run_dir))


def _execute_in_worker(job):
    stage, unit, key = job
    return stage.execute(_worker, unit, key)


class LocalExecutor:
    def __init__(self, workers: int):
        self.workers = max(1, workers)
        self._pool = None
        self._ctx: RunContext | None = None     # the in-process context (one worker)

    def connect(self) -> None:
        """Nothing to reach: the pool starts with the first stage that has work."""

    def map(self, spec, run_dir: Path, jobs):
        if not jobs:
            return
        if self.workers == 1:
            if self._ctx is None or self._ctx.run_dir != Path(run_dir):
                self._ctx = RunContext(spec, run_dir)
            for stage, unit, key in jobs:
                yield stage.execute(self._ctx, unit, key)
            return
        if self._pool is None:
            import multiprocessing as mp
            self._pool = ProcessPoolExecutor(self.workers, mp_context=mp.get_context("spawn"),
                                             initializer=_init_worker, initargs=(spec, str(run_dir)))
        futures = [self._pool.submit(_execute_in_worker, job) for job in jobs]
        for f in as_completed(futures):
            yield f.result()

    def close(self):
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
        if self._ctx is not None:
            self._ctx.close()
            self._ctx = None
