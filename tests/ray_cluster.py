"""A real multi-node Ray cluster on one machine, started with Ray's own CLI (tests and benchmarks).

``RayCluster(workers=2)`` starts a head node (``ray start --head --num-cpus 0``: it schedules no
task) and ``workers`` worker nodes (``ray start --address HEAD --num-cpus 1``), each its own
raylet with its own temp dir, ports and loopback address (127.0.0.1 for the head, 127.0.0.2, ...
for the workers, so a driver started here always attaches to the head and never to a node a test
kills). Every node runs ``ray start --block`` as a child of this process: ``stop()`` sends
SIGTERM to exactly those pids (each ends its own node) and waits, escalating to SIGKILL of their
process groups only if a node does not go. ``ray stop`` is never used: it ends every Ray process
on the machine, other users' included.
"""
from __future__ import annotations

import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

RAY = str(Path(sys.executable).with_name("ray"))
WORKER_PORTS = 40                   # worker processes a node may start (one port each)

# Node deaths noticed in about 2 s instead of Ray's default of about 30 s (the GCS reads these).
FAST_FAILURE_DETECTION = {"RAY_health_check_initial_delay_ms": "500", "RAY_health_check_period_ms": "500",
                          "RAY_health_check_timeout_ms": "1000", "RAY_health_check_failure_threshold": "3"}


def _free(host: str, port: int) -> bool:
    with socket.socket() as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def free_ports(n: int, host: str = "127.0.0.1") -> list[int]:
    """``n`` distinct ports free on ``host`` right now (the OS picks them)."""
    socks, out = [], []
    try:
        for _ in range(n):
            s = socket.socket()
            s.bind((host, 0))
            socks.append(s)
            out.append(s.getsockname()[1])
    finally:
        for s in socks:
            s.close()
    return out


def free_port_range(n: int, host: str, taken=()) -> int:
    """The first of ``n`` consecutive ports free on ``host`` (workers take ports from a range),
    below Linux's ephemeral ports (32768 and up), so no port the OS hands out falls inside it."""
    rng = random.Random()
    for _ in range(200):
        base = rng.randrange(10000, 32000 - n)
        if not set(range(base, base + n)) & set(taken) and all(_free(host, p) for p in range(base, base + n)):
            return base
    raise RuntimeError(f"no {n} consecutive free ports on {host}")


def _term_with_parent() -> None:
    """In the child: SIGTERM when the process that started the cluster dies, however it dies,
    so a killed test run still ends its nodes (``ray start --block`` ends its node on SIGTERM)."""
    try:
        import ctypes
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)   # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def _alive(spawned: set) -> list[int]:
    """The pids of ``spawned`` (pid, start time) still running as the same processes."""
    import psutil
    out = []
    for pid, created in spawned:
        try:
            p = psutil.Process(pid)
            if p.create_time() == created and p.status() != psutil.STATUS_ZOMBIE:
                out.append(pid)
        except psutil.NoSuchProcess:
            pass
    return out


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
        return True
    except (ProcessLookupError, PermissionError):
        return False


@dataclass
class Node:
    name: str
    ip: str
    temp_dir: str
    proc: subprocess.Popen
    log: Path
    spawned: set = field(default_factory=set)     # (pid, start time) of what it started, seen so far

    @property
    def pid(self) -> int:
        return self.proc.pid

    def raylet_pid(self) -> int:
        """The raylet of this node: a descendant of its own ``ray start`` process."""
        import psutil
        for child in psutil.Process(self.pid).children(recursive=True):
            try:
                if child.name() == "raylet":
                    return child.pid
            except psutil.NoSuchProcess:
                continue
        raise RuntimeError(f"{self.name}: no raylet under ray start pid {self.pid}")

    def running(self, task: str) -> list[int]:
        """Worker processes of this node (children of its raylet) running a task of that function
        now: a Ray worker's process title is ``ray::<function>`` while it runs one, else ``ray::IDLE``."""
        import psutil
        out = []
        for child in psutil.Process(self.raylet_pid()).children():
            try:
                if " ".join(child.cmdline()).strip() == f"ray::{task}":
                    out.append(child.pid)
            except psutil.NoSuchProcess:
                continue
        return out


@dataclass
class RayCluster:
    workers: int = 2
    cpus_per_worker: int = 1
    object_store_bytes: int = 200 * 1024 ** 2
    env: dict = field(default_factory=dict)
    nodes: list[Node] = field(default_factory=list)
    address: str = ""
    root: str = ""
    _taken: set = field(default_factory=set)

    def __enter__(self) -> "RayCluster":
        try:
            self.start()
        except BaseException:
            self.stop()
            raise
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- start -------------------------------------------------------------------------------
    def _start_node(self, name: str, ip: str, args: list[str]) -> Node:
        temp_dir = os.path.join(self.root, name)
        os.makedirs(temp_dir)
        base = free_port_range(WORKER_PORTS, ip, self._taken)
        self._taken.update(range(base, base + WORKER_PORTS))
        nm, om, agent, agent_grpc, metrics, rt_env = free_ports(6, ip)
        cmd = [RAY, "start", "--block", "--node-ip-address", ip, "--temp-dir", temp_dir,
               "--node-manager-port", str(nm), "--object-manager-port", str(om),
               "--dashboard-agent-listen-port", str(agent), "--dashboard-agent-grpc-port", str(agent_grpc),
               "--metrics-export-port", str(metrics), "--runtime-env-agent-port", str(rt_env),
               "--min-worker-port", str(base), "--max-worker-port", str(base + WORKER_PORTS - 1),
               "--object-store-memory", str(self.object_store_bytes), "--disable-usage-stats", *args]
        log = Path(self.root) / f"{name}.log"
        env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", **FAST_FAILURE_DETECTION, **self.env)
        with open(log, "wb") as out:
            # its own process group (ended as one), but this session: Linux's autogroup scheduler
            # shares the CPU per session, so the cluster competes for it as a local pool does
            proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=env, process_group=0,
                                    preexec_fn=_term_with_parent)
        node = Node(name, ip, temp_dir, proc, log)
        self.nodes.append(node)
        return node

    def start(self) -> None:
        # short paths: Ray's unix sockets live under the temp dir (108 characters at most)
        self.root = tempfile.mkdtemp(prefix="fgray", dir="/tmp")
        (gcs,) = free_ports(1)
        self.address = f"127.0.0.1:{gcs}"
        head = self._start_node("head", "127.0.0.1", ["--head", "--port", str(gcs), "--num-cpus", "0",
                                                      "--include-dashboard", "false"])
        self._wait_for_port(head, gcs)
        for i in range(self.workers):
            self._start_node(f"worker{i + 1}", f"127.0.0.{i + 2}",
                             ["--address", self.address, "--num-cpus", str(self.cpus_per_worker)])
        self.wait_for_nodes(1 + self.workers)

    def _wait_for_port(self, node: Node, port: int, timeout: float = 60.0) -> None:
        t0 = time.time()
        while time.time() - t0 < timeout:
            if node.proc.poll() is not None:
                raise RuntimeError(f"ray start of {node.name} exited: {node.log.read_text()[-2000:]}")
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                return
            except OSError:
                time.sleep(0.2)
        raise RuntimeError(f"{node.name}: nothing listens on port {port} after {timeout:.0f} s")

    def alive_nodes(self) -> int:
        """Nodes the GCS reports alive (asked from a throw-away driver process). The count has a
        tag of its own: Ray may print its warnings (lagging heartbeats on a busy machine) on the
        same stdout."""
        code = ("import ray; ray.init(address=%r, log_to_driver=False, logging_level='ERROR');"
                "print('alive_nodes=%%d' %% sum(1 for n in ray.nodes() if n['Alive']), flush=True)") % self.address
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                           env=dict(os.environ, RAY_USAGE_STATS_ENABLED="0"))
        counts = [line.split("=", 1)[1] for line in r.stdout.splitlines() if line.startswith("alive_nodes=")]
        return int(counts[-1]) if r.returncode == 0 and counts else 0

    def wait_for_nodes(self, n: int, timeout: float = 120.0) -> None:
        """Until the GCS reports ``n`` nodes alive; raises if a node's ``ray start`` exits."""
        code = ("import ray, time, sys; ray.init(address=%r, log_to_driver=False, logging_level='ERROR')\n"
                "t = time.time()\n"
                "while sum(1 for x in ray.nodes() if x['Alive']) < %d:\n"
                "    if time.time() - t > 15: sys.exit(3)\n"
                "    time.sleep(0.3)\n") % (self.address, n)
        t0, err = time.time(), ""
        while time.time() - t0 < timeout:
            dead = [nd for nd in self.nodes if nd.proc.poll() is not None]
            if dead:
                raise RuntimeError(f"ray start of {dead[0].name} exited: {dead[0].log.read_text()[-2000:]}")
            try:
                r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30,
                                   env=dict(os.environ, RAY_USAGE_STATS_ENABLED="0"))
            except subprocess.TimeoutExpired:
                continue
            if r.returncode == 0:
                return
            err = r.stderr
            time.sleep(0.5)
        raise RuntimeError(f"the Ray cluster did not reach {n} nodes in {timeout:.0f} s: {err[-2000:]}")

    # -- stop --------------------------------------------------------------------------------
    def kill_raylet(self, node: Node) -> int:
        """SIGKILL the node's raylet (a node lost mid-run); returns its pid. Its workers, which
        then leave on their own, are remembered so ``stop`` can make sure they did."""
        import psutil
        pid = node.raylet_pid()
        node.spawned |= {(c.pid, c.create_time()) for c in psutil.Process(pid).children(recursive=True)}
        os.kill(pid, signal.SIGKILL)
        return pid

    @staticmethod
    def _descendants(node: Node) -> set:
        import psutil
        try:
            return {(c.pid, c.create_time()) for c in psutil.Process(node.pid).children(recursive=True)}
        except psutil.NoSuchProcess:
            return set()

    def stop(self, timeout: float = 30.0) -> None:
        """End exactly the nodes started here: SIGTERM to each ``ray start --block`` pid (workers
        first, the head last), wait, then SIGKILL their process groups if they have not gone."""
        for node in reversed(self.nodes):
            node.spawned |= self._descendants(node)   # Ray workers make process groups of their own
            if node.proc.poll() is None:
                try:
                    os.kill(node.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.time() + timeout
        for node in reversed(self.nodes):
            try:
                node.proc.wait(max(0.1, deadline - time.time()))
            except subprocess.TimeoutExpired:
                pass
        # each node is its own process group, what its ray start spawned: whatever of it is
        # still there (a node that did not go, workers orphaned by a killed raylet) gets SIGKILL
        grace = min(deadline, time.time() + 10.0)
        while time.time() < grace and any(_group_alive(n.pid) or _alive(n.spawned) for n in self.nodes):
            time.sleep(0.2)
        for node in self.nodes:
            if _group_alive(node.pid):
                os.killpg(node.pid, signal.SIGKILL)
            for pid in _alive(node.spawned):
                os.kill(pid, signal.SIGKILL)
            if node.proc.poll() is None:
                node.proc.wait(10)
        self.nodes.clear()
        if self.root:
            shutil.rmtree(self.root, ignore_errors=True)
            self.root = ""


if __name__ == "__main__":  # pragma: no cover - by hand: start a cluster, print its address, wait
    with RayCluster() as c:
        print(c.address, [(n.name, n.pid) for n in c.nodes], flush=True)
        try:
            signal.pause()
        except KeyboardInterrupt:
            pass
