"""Executors: where a stage's units run. Each is handed (stage, unit, key) jobs and yields each
unit's summary as it finishes, in any order; the record a unit writes does not depend on where
or in which order it ran (a unit's seed derives from the spec seed and its id).

- ``LocalExecutor`` (``local.py``): a process pool on this machine, the default;
- ``RayExecutor`` (``ray.py``): Ray tasks on a local or remote Ray cluster; by default its
  workers need no shared disk (``transfer.py``: jobs carry a unit's inputs, results its files).

``connect()`` reaches wherever the units will run (a bad address is a ``UserError``) before the
runner writes anything.
"""
from __future__ import annotations


def make_executor(kind: str, workers: int, address: str | None = None, shared_storage: bool = False):
    if kind == "ray":
        from .ray import RayExecutor
        return RayExecutor(workers, address, shared_storage=shared_storage)
    if kind == "local":
        from .local import LocalExecutor
        return LocalExecutor(workers)
    raise ValueError(f"executor: must be 'local' or 'ray', got {kind!r}")
