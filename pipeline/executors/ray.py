"""Runs units as Ray tasks, on a local Ray (started here) or a running cluster (``address``).

By default no node but the driver's needs the run folder: each task carries what its unit reads
and returns what it wrote through Ray's object store, and the driver alone writes the run folder
(``pipeline.executors.transfer``). With ``shared_storage`` (a run folder every node mounts at the
same path: NFS, a shared volume) tasks read and write it directly, as local workers do.

A task lost with its node (a raylet or a worker process dying) is retried by Ray, up to
``max_retries`` times, on the nodes left; a unit is recorded only when the driver writes the one
result it gets for it, so a retry never records a unit twice or half. The project's own code
(``pipeline``, ``annotators``) is shipped to the workers with the tasks (``py_modules``), so
every node runs exactly the driver's code; the third-party packages must be installed on each
node (``pip install 'fgeqa[ray]'`` in the same versions, see the README).
"""
from __future__ import annotations

import os
import re
import socket
import time
from dataclasses import dataclass
from pathlib import Path

from ..errors import UserError
from ..stage import RunContext

# -- on a worker: state kept by a Ray worker process for its next tasks ------------------------
_shared_ctx: RunContext | None = None
_scratch = None                 # transfer.Scratch, for the spec it was made for
_scratch_spec: str = ""
_scene: tuple[str, object] | None = None     # (scene id, built user scene) last fetched


def _execute_shared(spec, run_dir: str, job):
    """A unit against the shared run folder (``shared_storage``)."""
    global _shared_ctx
    if _shared_ctx is None or _shared_ctx.run_dir != Path(run_dir):
        _shared_ctx = RunContext(spec, Path(run_dir))
    stage, unit, key = job
    return stage.execute(_shared_ctx, unit, key)


def _execute_transfer(spec, job, cache: list, scene: list):
    """A unit against this worker's private run folder; returns a ``transfer.UnitResult``.
    ``cache`` and ``scene`` hold object refs (in lists, so Ray does not fetch them for every
    task): the driver's VLM replies and the unit's built user scene, fetched once here."""
    import ray

    from .transfer import Scratch
    global _scratch, _scratch_spec, _scene
    h = spec.hash()
    if _scratch is None or _scratch_spec != h:
        if _scratch is not None:
            _scratch.close()
        _scratch, _scratch_spec = Scratch(spec), h
    if cache:
        name, ref = cache
        if name not in _scratch.seeded:
            _scratch.seed_cache(name, ray.get(ref))
    built = None
    if scene:
        sid, ref = scene
        if _scene is None or _scene[0] != sid:
            _scene = (sid, ray.get(ref))
        built = _scene[1]
    return _scratch.run(job, built)


@dataclass(frozen=True)
class RayOptions:
    address: str | None = None      # HOST:PORT of a running cluster's head (GCS); None: a local Ray
    shared_storage: bool = False    # the run folder is on storage every node mounts at the same path
    max_retries: int = 5            # Ray retries of a task whose worker or node died
    ship_code: bool = True          # send pipeline/ and annotators/ with the tasks (py_modules)


def check_address(address: str) -> None:
    """A HOST:PORT that nothing answers on is refused at once, naming it."""
    m = re.fullmatch(r"(?:ray://)?\[?([\w.\-:]+?)\]?:(\d+)", address.strip())
    if address.strip() == "auto":
        return
    if not m:
        raise UserError(f"--ray-address {address!r}: expected HOST:PORT of the Ray head (e.g. 10.0.0.5:6379)")
    host, port = m.group(1), int(m.group(2))
    try:
        socket.create_connection((host, port), timeout=5).close()
    except OSError as e:
        raise UserError(f"--ray-address {address}: no Ray cluster answers there ({e.strerror or e})") from None


class RayExecutor:
    def __init__(self, workers: int, address: str | None = None, shared_storage: bool = False,
                 options: RayOptions | None = None):
        self.workers = workers
        self.options = options or RayOptions(address=address, shared_storage=shared_storage)
        self.address = self.options.address
        self._owns_ray = False
        self._runtime_env = None
        self.transfer: dict[str, dict] = {}   # per stage: units, bytes in and out, driver write time

    # -- connection ----------------------------------------------------------------------------
    def connect(self) -> None:
        """Start or join Ray; an address that does not answer is a ``UserError``, before any file
        of the run is written."""
        import ray
        if ray.is_initialized():
            return
        if self.address:
            check_address(self.address)
            try:
                ray.init(address=self.address, log_to_driver=False, logging_level="ERROR",
                         runtime_env=self.runtime_env())
            except Exception as e:   # ConnectionError, TimeoutError, RuntimeError: say which address
                msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
                raise UserError(f"--ray-address {self.address}: could not join a Ray cluster ({msg})") from None
        else:
            ray.init(num_cpus=max(1, self.workers), include_dashboard=False, log_to_driver=False,
                     logging_level="ERROR", runtime_env=self.runtime_env())
        self._owns_ray = True

    def runtime_env(self) -> dict | None:
        """The project's code for every worker of this driver (Ray takes local folders only at
        ``ray.init``). Inside ``ray job submit`` the job's own runtime_env ships it instead."""
        if self._runtime_env is None:
            from ray._private.runtime_env.constants import RAY_JOB_CONFIG_JSON_ENV_VAR
            env = {}
            if self.options.ship_code and RAY_JOB_CONFIG_JSON_ENV_VAR not in os.environ:
                import annotators
                import pipeline
                env = {"py_modules": [str(Path(pipeline.__file__).parent), str(Path(annotators.__file__).parent)],
                       "excludes": ["__pycache__", "*.pyc"]}
            self._runtime_env = env
        return self._runtime_env or None

    # -- running -------------------------------------------------------------------------------
    def map(self, spec, run_dir: Path, jobs):
        if not jobs:
            return
        self.connect()
        if self.options.shared_storage:
            yield from self._map_shared(spec, run_dir, jobs)
        else:
            yield from self._map_transfer(spec, run_dir, jobs)

    def _map_shared(self, spec, run_dir, jobs):
        import ray
        task = ray.remote(_execute_shared).options(max_retries=self.options.max_retries)
        spec_ref = ray.put(spec)
        pending = [task.remote(spec_ref, str(run_dir), job) for job in jobs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])

    def _map_transfer(self, spec, run_dir, jobs):
        import ray

        from .transfer import Packer, apply, cache_rows
        ctx = RunContext(spec, run_dir)
        packer = Packer(ctx)
        task = ray.remote(_execute_transfer).options(max_retries=self.options.max_retries)
        spec_ref = ray.put(spec)
        rows = cache_rows(ctx.folder)
        cache = [f"{time.time_ns()}", ray.put(rows)] if rows else []
        scene_ref: list = []        # [scene id, ref] of the user scene of the units being sent
        # a bounded window of tasks in flight: the driver holds the inputs of these only
        window = max(2, 2 * int(ray.cluster_resources().get("CPU", 1)))
        stats = self.transfer.setdefault(jobs[0][0].name, {"units": 0, "bytes_to_workers": 0,
                                                           "bytes_from_workers": 0, "driver_write_s": 0.0})
        todo = iter(jobs)
        pending: dict = {}

        def submit() -> bool:
            nxt = next(todo, None)
            if nxt is None:
                return False
            stage, unit, key = nxt
            job = packer.pack(stage, unit, key)
            scene = []
            if unit.plan.scene_file:
                # units come scene by scene: one built scene in the object store at a time (tasks
                # still holding the previous one keep it alive until they end)
                if not scene_ref or scene_ref[0] != unit.plan.id:
                    scene_ref[:] = [unit.plan.id, ray.put(ctx.scene(unit.plan))]
                scene = list(scene_ref)
            stats["bytes_to_workers"] += job.nbytes
            pending[task.remote(spec_ref, job, cache, scene)] = unit.id
            return True

        try:
            while len(pending) < window and submit():
                pass
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                pending.pop(done[0])
                result = ray.get(done[0])
                t0 = time.perf_counter()
                apply(ctx.folder, result)
                stats["driver_write_s"] += time.perf_counter() - t0
                stats["bytes_from_workers"] += result.nbytes
                stats["units"] += 1
                submit()
                yield result.summary
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
            ctx.close()

    def close(self):
        if self._owns_ray:
            import ray
            ray.shutdown()
            self._owns_ray = False
