"""A real three-node Ray cluster (Ray's CLI, one machine): the same bytes as one local worker with
no shared disk, with a shared disk, after losing a node mid-run and after killing the driver.

The cluster (``ray_cluster.RayCluster``): a head with no CPUs and two worker nodes of one CPU
each, every node its own ``ray start --block`` with its own raylet, temp dir and ports, started
once for the module and ended by SIGTERM to exactly those pids. The spec is the depot scene of
``depot_scene`` at 96 px (2 targets, one stage-4 task for each worker node), two starts a target.
"""
from __future__ import annotations

import hashlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from conftest import ROOT, fgeqa
from depot_scene import make_depot, tree_digest

pytest.importorskip("ray")

from ray_cluster import RayCluster  # noqa: E402

STAGES = ("1_initial_views", "2_visibility", "3_endpoints", "4_trajectories", "5_qa")
UNITS = 2


@pytest.fixture(scope="module")
def spec(tmp_path_factory) -> Path:
    path = make_depot(tmp_path_factory.mktemp("depot"))
    s = yaml.safe_load(path.read_text())
    s["starts"]["per_target"] = 2
    path.write_text(yaml.safe_dump(s, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def reference(spec, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("ref") / "run"
    fgeqa("run", spec, "--out", out, "--workers", "1", "--quiet")
    return out


@pytest.fixture(scope="module")
def cluster():
    with RayCluster(workers=2) as c:
        yield c


def units_of_run(run: Path) -> list[str]:
    return sorted(p.stem for p in (run / "stages" / STAGES[0]).glob("*.json"))


def assert_complete_once(run: Path, n_units: int) -> None:
    """Every stage recorded every unit exactly once in the last invocation, nothing half-written:
    no temporary file anywhere, each stage-4 record's MCAP present with its recorded sha256."""
    report = json.loads((run / "run_report.json").read_text())
    for s in report["stages"][:5]:
        assert s["done"] + s["skipped"] == n_units, s
        assert len(s["unit_s"]) == s["done"], s
    leftovers = [p for p in run.rglob(".*") if ".tmp" in p.name]
    assert not leftovers, leftovers
    for p in (run / "stages" / STAGES[3]).glob("*.json"):
        rec = json.loads(p.read_text())
        data = (run / "stages" / STAGES[3] / rec["mcap"]).read_bytes()
        assert hashlib.sha256(data).hexdigest() == rec["sha256"], p


# -- bad addresses (no cluster needed) --------------------------------------------------------------

def test_unreachable_ray_address_is_one_clear_line_and_writes_nothing(spec, tmp_path):
    from ray_cluster import free_ports
    (port,) = free_ports(1)
    out = tmp_path / "never"
    r = fgeqa("run", spec, "--out", out, "--executor", "ray", "--ray-address", f"127.0.0.1:{port}", check=False)
    assert r.returncode == 2, r.stderr
    lines = [l for l in r.stderr.splitlines() if l.strip() and "pybullet build time" not in l]
    assert lines == [f"fgeqa: error: --ray-address 127.0.0.1:{port}: no Ray cluster answers there "
                     f"(Connection refused)"], r.stderr
    assert not out.exists()
    r = fgeqa("run", spec, "--out", out, "--executor", "ray", "--ray-address", "not an address", check=False)
    assert r.returncode == 2 and "--ray-address 'not an address': expected HOST:PORT" in r.stderr
    assert not out.exists()


# -- the cluster ------------------------------------------------------------------------------------

def _private_mount_works(where: Path) -> str:
    """'' when a private mount namespace with a tmpfs can be made here, else why not."""
    where.mkdir(parents=True, exist_ok=True)
    try:
        r = subprocess.run(["unshare", "-m", "--propagation", "private", "sh", "-c",
                            f"mount -t tmpfs -o size=1m fgeqa-probe '{where}' && touch '{where}/x'"],
                           capture_output=True, text=True, timeout=30)
    except (OSError, subprocess.TimeoutExpired) as e:
        return f"unshare: {e}"
    if r.returncode != 0:
        return f"cannot make a private mount namespace here: {r.stderr.strip() or r.returncode}"
    if (where / "x").exists():
        return "a file made in the private mount namespace is visible outside it"
    return ""


PROBE = """
import os, sys, ray
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy
ray.init(address=sys.argv[1], log_to_driver=False, logging_level="ERROR")
@ray.remote(num_cpus=1)
def sees(path):
    return ray.get_runtime_context().get_node_id(), os.path.exists(path)
nodes = [n["NodeID"] for n in ray.nodes() if n["Alive"] and n["Resources"].get("CPU", 0) > 0]
print(sorted(ray.get([sees.options(scheduling_strategy=NodeAffinitySchedulingStrategy(n, soft=False)).remote(sys.argv[2])
                      for n in nodes])))
"""


def test_three_nodes_without_shared_disk_give_identical_bytes(spec, reference, cluster, tmp_path):
    """The driver's run folder is a tmpfs in a private mount namespace: no worker node can see
    it (probed from a task on each node), so every byte of the run went through the object store."""
    private, out = tmp_path / "private", tmp_path / "out"
    why = _private_mount_works(tmp_path / "probe")
    if why:
        pytest.skip(why)
    private.mkdir()
    (tmp_path / "probe.py").write_text(PROBE)
    script = f"""set -e
mount -t tmpfs -o size=512m fgeqa-private '{private}'
echo probe > '{private}/probe'
"{sys.executable}" '{tmp_path}/probe.py' {cluster.address} '{private}/probe' > '{tmp_path}/probe.txt'
"{sys.executable}" -m pipeline.cli run '{spec}' --out '{private}/run' --executor ray --ray-address {cluster.address} --quiet
"{sys.executable}" -m pipeline.cli verify '{private}/run'
mkdir -p '{out}'
cp -r '{private}/run/shards' '{private}/run/manifest.json' '{private}/run/run_report.json' '{private}/run/stages' '{out}/'
"""
    r = subprocess.run(["unshare", "-m", "--propagation", "private", "sh", "-c", script], cwd=ROOT,
                       capture_output=True, text=True, timeout=600, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    probe = (tmp_path / "probe.txt").read_text()
    assert probe.count("False") == 2 and "True" not in probe, probe     # both worker nodes: not there
    assert list(private.iterdir()) == [], "a worker wrote into the driver's run folder path"
    assert tree_digest(out) == tree_digest(reference)
    for stage in STAGES:    # the records and every unit file, as a local run leaves them
        ours = sorted(p.relative_to(out).as_posix() for p in (out / "stages" / stage).rglob("*") if p.is_file())
        theirs = sorted(p.relative_to(reference).as_posix() for p in (reference / "stages" / stage).rglob("*")
                        if p.is_file())
        assert ours == theirs, stage
    report = json.loads((out / "run_report.json").read_text())
    moved = report["transfer"]
    assert moved["4_trajectories"]["bytes_from_workers"] > moved["1_initial_views"]["bytes_from_workers"] > 0
    assert moved["5_qa"]["bytes_to_workers"] > 0          # the views it annotates went to the workers
    assert_complete_once(out, UNITS)


def test_three_nodes_with_shared_storage_give_identical_bytes(spec, reference, cluster, tmp_path):
    out = tmp_path / "shared"
    fgeqa("run", spec, "--out", out, "--executor", "ray", "--ray-address", cluster.address, "--shared-storage",
          "--quiet")
    assert tree_digest(out) == tree_digest(reference)
    assert json.loads((out / "run_report.json").read_text())["transfer"] == {}


def _driver(spec: Path, out: Path, address: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "pipeline.cli", "run", str(spec), "--out", str(out),
                             "--executor", "ray", "--ray-address", address, "--quiet"], cwd=ROOT,
                            env=dict(os.environ, PYTHONUNBUFFERED="1"), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)


def _wait_for(cond, proc: subprocess.Popen, timeout: float = 180.0) -> None:
    t0 = time.time()
    while not cond():
        if proc.poll() is not None:
            pytest.fail(f"the run ended before the moment to interrupt it: {proc.stdout.read()[-3000:]}")
        if time.time() - t0 > timeout:
            pytest.fail("the run never reached the moment to interrupt it")
        time.sleep(0.05)


def _records(run: Path, stage: str) -> int:
    d = run / "stages" / stage
    return len(list(d.glob("*.json"))) if d.is_dir() else 0


def test_driver_killed_mid_run_then_rerun_is_identical(spec, reference, cluster, tmp_path):
    """SIGKILL the driver with stage 4 in flight on both nodes; the rerun redoes only what was not
    recorded and gives the bytes of an uninterrupted run."""
    out = tmp_path / "killed"
    proc = _driver(spec, out, cluster.address)
    _wait_for(lambda: _records(out, STAGES[2]) == UNITS, proc)     # stage 4 starts now
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert not (out / "manifest.json").exists()
    assert _records(out, STAGES[3]) < UNITS, "the driver was killed too late to test anything"
    fgeqa("run", spec, "--out", out, "--executor", "ray", "--ray-address", cluster.address, "--quiet")
    assert tree_digest(out) == tree_digest(reference)
    report = json.loads((out / "run_report.json").read_text())
    assert [s["skipped"] for s in report["stages"][:3]] == [UNITS] * 3     # it resumed
    assert report["stages"][3]["done"] >= 1
    assert_complete_once(out, UNITS)


def _busy_node(cluster: RayCluster):
    """A worker node running a unit's task right now (from its own processes), or None."""
    for node in cluster.nodes:
        if node.name != "head" and node.running("_execute_transfer"):
            return node
    return None


def test_losing_a_node_mid_run_finishes_on_the_rest_with_identical_bytes(spec, reference, cluster, tmp_path):
    """SIGKILL the raylet of a worker node running a stage-4 task: Ray retries the lost task on the
    node left; the driver records each unit once, and the bytes are those of one local worker."""
    assert cluster.alive_nodes() == 3
    out = tmp_path / "lost"
    proc = _driver(spec, out, cluster.address)
    _wait_for(lambda: _records(out, STAGES[2]) == UNITS, proc)     # stage 4 starts now
    node = None
    t0 = time.time()
    while node is None and time.time() - t0 < 30 and _records(out, STAGES[3]) == 0:
        node = _busy_node(cluster)
        time.sleep(0.02)
    assert node is not None, "no worker node was seen running a stage-4 task"
    assert _records(out, STAGES[3]) < UNITS
    cluster.kill_raylet(node)
    try:
        rc = proc.wait(timeout=300)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        pytest.fail("the run did not finish after losing a node")
    log = proc.stdout.read()
    assert rc == 0, log[-3000:]
    assert node.proc.wait(timeout=60) is not None        # that node's ray start ended with it
    t0 = time.time()    # the GCS marks the node dead only after its health checks fail (seconds)
    while cluster.alive_nodes() != 2 and time.time() - t0 < 60:
        time.sleep(1)
    assert cluster.alive_nodes() == 2
    assert tree_digest(out) == tree_digest(reference)
    assert_complete_once(out, UNITS)
