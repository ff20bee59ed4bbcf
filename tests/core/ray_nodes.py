"""A real Ray cluster of two nodes on this machine, for the tests of a lost node.

Each node is a ``ray start`` in a session of its own, with its own temp folder, ports and
resources: the whole node (raylet, object store, agents and every worker the raylet
started, which stay in that session) can be killed at once while the other node and the
driver run on, and both are stopped afterwards without touching any other Ray on the
machine (``ray stop`` would stop every Ray process of the machine, other users' included).
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RAY = Path(sys.executable).with_name("ray")
NODE_ENV = "TEXMORPH_TEST_NODE"  # each node's processes (its workers too) carry the node's name in it


def free_ports(n: int) -> list[int]:
    """``n`` distinct TCP ports free on 127.0.0.1 now (bound together, then released)."""
    socks = []
    try:
        for _ in range(n):
            s = socket.socket()
            s.bind(("127.0.0.1", 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def session_pids(sid: int) -> list[int]:
    """The live (not zombie) processes of session ``sid``."""
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[3]) == sid and fields[0] != "Z":
            pids.append(int(d.name))
    return pids


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
    except OSError:
        return ""


class RayNode:
    """One ``ray start`` node; ``sid`` is the session every process of the node is in."""

    def __init__(self, name: str, temp_dir: Path):
        self.name, self.temp_dir, self.sid = name, Path(temp_dir), 0
        self.output = ""

    def start(self, args: list[str], env: dict[str, str], timeout: float = 120.0) -> None:
        ports = free_ports(24)
        args = [
            *args,
            "--temp-dir",
            str(self.temp_dir),
            "--node-ip-address",
            "127.0.0.1",
            "--node-manager-port",
            str(ports[0]),
            "--object-manager-port",
            str(ports[1]),
            "--runtime-env-agent-port",
            str(ports[2]),
            "--dashboard-agent-grpc-port",
            str(ports[3]),
            "--dashboard-agent-listen-port",
            str(ports[4]),
            "--metrics-export-port",
            str(ports[5]),
            "--worker-port-list",
            ",".join(map(str, ports[8:])),
            "--object-store-memory",
            str(80 * 2**20),
            "--disable-usage-stats",
        ]
        if "--head" in args:
            args += ["--include-dashboard", "false", "--dashboard-port", str(ports[6])]
        proc = subprocess.Popen(
            [str(RAY), "start", *args],
            start_new_session=True,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env={**os.environ, **env, NODE_ENV: self.name, "RAY_USAGE_STATS_ENABLED": "0"},
        )
        self.sid = proc.pid
        try:
            self.output, _ = proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise RuntimeError(f"`ray start` of the {self.name} node took more than {timeout:g} s") from None
        if proc.returncode != 0:
            self.kill()
            raise RuntimeError(
                f"`ray start` of the {self.name} node failed ({proc.returncode}):\n{self.output[-3000:]}"
            )

    def pids(self) -> list[int]:
        return session_pids(self.sid) if self.sid else []

    def kill(self, timeout: float = 30.0) -> list[str]:
        """SIGKILL every process of the node at once (a lost machine); returns what was killed."""
        killed = []
        deadline = time.monotonic() + timeout
        while self.sid and (pids := self.pids()):
            for pid in pids:
                killed.append(cmdline(pid))
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
            if time.monotonic() > deadline:
                raise RuntimeError(f"the {self.name} node's processes {pids} outlived SIGKILL for {timeout:g} s")
            time.sleep(0.05)
        return killed


class LocalCluster:
    """A head node and the worker nodes joined to it, each in its own session and temp folder
    under one ``/tmp/ray-twonode-*`` folder; ``env`` is given to every node (their workers
    inherit it). ``stop`` kills them all and removes the folder."""

    def __init__(self, head_args: list[str], env: dict[str, str] | None = None):
        self.root = Path(tempfile.mkdtemp(prefix="ray-twonode-", dir="/tmp"))  # short: Ray's socket paths
        self.head_args, self.env = list(head_args), dict(env or {})
        self.port = free_ports(1)[0]
        self.head = RayNode("head", self.root / "h")
        self.workers: list[RayNode] = []

    @property
    def address(self) -> str:
        return f"127.0.0.1:{self.port}"

    @property
    def worker(self) -> RayNode:
        return self.workers[-1]

    def start_head(self) -> RayNode:
        self.head.start(["--head", "--port", str(self.port), *self.head_args], self.env)
        return self.head

    def start_worker(self, args: list[str]) -> RayNode:
        """A (new) worker node joining the head, in a temp folder of its own."""
        node = RayNode("worker", self.root / f"w{len(self.workers)}")
        self.workers.append(node)
        node.start(["--address", self.address, *args], self.env)
        return node

    def stop(self) -> None:
        try:
            for node in [*self.workers, self.head]:
                node.kill()
        finally:
            shutil.rmtree(self.root, ignore_errors=True)
