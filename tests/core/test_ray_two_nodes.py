"""`--executor ray` on a real cluster of two nodes on this machine (`ray start` twice: a head
and a worker node, each with its own temp folder, ports and resources; tests/core/ray_nodes.py),
with the worker node killed whole (its raylet, object store, agents and workers: SIGKILL to
every process of its session) while a pair or an object render runs on it. The driver (this
process, or the `texmorph` CLI) keeps going; the scores and the split are those of a local
run, every pair is recorded once, and pairs that no node is left to run fail as TaskLost and
complete when the same command runs again with the node back."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import pytest

from texmorph import Resources, TexmorphError
from texmorph.executor import RayOptions
from texmorph.registry import registry
from texmorph.runner import evaluate

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import ray_methods  # noqa: E402 - the methods the workers import as well
from ray_nodes import LocalCluster, cmdline  # noqa: E402

pytestmark = pytest.mark.slow
METRICS = ["mse_ssim", "delta_e", "ei", "ghosting", "coverage"]


@pytest.fixture(scope="module")
def head():
    """A head node with 1 CPU (each test adds its worker node); every process of both is gone afterwards."""
    ray = pytest.importorskip("ray", reason="Ray is an optional extra: pip install 'texmorph[ray]'")
    assert not ray.is_initialized(), "another test left this process connected to a Ray"
    cluster = LocalCluster(
        ["--num-cpus", "1"], {"PYTHONPATH": os.pathsep.join([str(HERE), *filter(None, [os.environ.get("PYTHONPATH")])])}
    )
    try:
        cluster.start_head()
        yield cluster
    finally:
        cluster.stop()
    assert not cluster.head.pids() and not any(w.pids() for w in cluster.workers)


@pytest.fixture()
def worker_node(head):
    """``start(cpus)`` joins a fresh worker node to the head; it is killed after the test."""
    started = []

    def start(cpus: int):
        started.append(head.start_worker(["--num-cpus", str(cpus)]))
        return started[-1]

    yield start
    for node in started:
        node.kill()


def _scores(results: dict) -> dict:
    per_pair = {pid: {m: v for m, v in p.items() if m in METRICS} for pid, p in results["per_pair"].items()}
    return {"per_pair": per_pair, "aggregate": {m: v for m, v in results["aggregate"].items() if m in METRICS}}


def _status(root: Path, pid: str) -> dict:
    return json.loads((root / "pairs" / f"{pid}.json").read_text())


class _Writes:
    """Counts the run-folder files the driver writes (texmorph.runfolder.write_json, still writing)."""

    def __init__(self, monkeypatch):
        import texmorph.runfolder as runfolder

        self.count: Counter = Counter()
        real = runfolder.write_json

        def spy(path, doc):
            self.count[Path(path).relative_to(Path(path).parents[1]).as_posix()] += 1
            real(path, doc)

        monkeypatch.setattr(runfolder, "write_json", spy)


@contextlib.contextmanager
def _deadline(seconds: float, what: str):
    """Fail (TimeoutError in this thread) instead of hanging when ``what`` runs past ``seconds``."""

    def alarm(signum, frame):
        raise TimeoutError(f"{what} did not end within {seconds:g} s")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


def _when(cond, what: str, timeout: float = 180.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise TimeoutError(f"{what} did not happen within {timeout:g} s")
        time.sleep(0.05)


class _Killer(threading.Thread):
    """Runs ``plan`` beside the driver; whatever happens, every pair is released at the end (so
    the run cannot hang on a gate), and an error of the plan is re-raised by ``check``."""

    def __init__(self, plan, markers: Path, pairs: list[str]):
        super().__init__(daemon=True)
        self.plan, self.markers, self.pairs, self.error = plan, markers, pairs, None

    def run(self) -> None:
        try:
            self.plan()
        except BaseException as e:  # noqa: BLE001 - re-raised in the test's thread
            self.error = e
        finally:
            for pid in self.pairs:
                (self.markers / f"release-{pid}").touch()

    def check(self) -> None:
        self.join(timeout=60)
        if self.error is not None:
            raise self.error


def _started(markers: Path) -> list[tuple[str, str, int]]:
    """(pair, node, pid) of every attempt that reached its gate."""
    return sorted(
        (p.name.split(".")[0], p.name.split(".")[1], int(p.name.split(".")[2])) for p in markers.glob("*.started")
    )


def test_eval_finishes_with_local_scores_when_the_worker_node_dies(
    head, worker_node, test_split, home_env, tmp_path, monkeypatch
):
    """One pair runs on each node; the worker node is killed two frames into its pair. Ray runs
    that pair again on the head; the scores and frames are the in-process cross-fade's, bit for
    bit, and each pair's status is written once."""
    node = worker_node(1)
    metrics = registry.metric_specs(METRICS)
    pairs = [p.id for p in test_split.pairs]
    # a task fits a node, not the cluster's sum: 2 CPUs on two nodes of 1 CPU is refused up front
    with (
        pytest.raises(
            TexmorphError,
            match=r"asks for CPU 2 per task, but no node of the Ray cluster has that "
            r"\(the most one node has: CPU 1; 2 nodes alive, CPU 2 in all\)",
        ),
        _deadline(120, "a run no node can place"),
    ):
        evaluate(
            ray_methods.GATED,
            test_split,
            tmp_path / "refused",
            metrics,
            show_progress=False,
            ray=RayOptions(address=head.address, resources=Resources(cpus=2)),
        )
    local = evaluate(registry.method("crossfade"), test_split, tmp_path / "local", metrics, show_progress=False)
    markers = tmp_path / "markers"
    markers.mkdir()
    killed: dict[str, object] = {}

    def plan() -> None:
        _when(lambda: {n for _, n, _ in _started(markers)} == {"head", "worker"}, "a pair on each node")
        killed["attempt"] = next(a for a in _started(markers) if a[1] == "worker")
        killed["processes"] = node.kill()

    writes = _Writes(monkeypatch)
    killer = _Killer(plan, markers, pairs)
    killer.start()
    with _deadline(240, "the run with the worker node killed"):
        out = evaluate(
            ray_methods.GATED,
            test_split,
            tmp_path / "ray",
            metrics,
            {"marker_dir": str(markers), "timeout_s": 180.0},
            show_progress=False,
            ray=RayOptions(address=head.address),
        )
    killer.check()
    lost_pair = killed["attempt"][0]
    assert any(c.startswith("ray::gated " + lost_pair) for c in killed["processes"])  # killed mid-pair
    assert any("raylet" in c for c in killed["processes"])  # the whole node, not a worker process
    assert not out.failed
    assert _scores(out.results) == _scores(local.results)
    root = tmp_path / "ray" / "gated" / test_split.id
    local_root = tmp_path / "local" / "crossfade" / test_split.id
    attempts = _started(markers)
    retried = [a for a in attempts if a[0] == lost_pair and a != killed["attempt"]]
    assert retried == [(lost_pair, "head", int(_status(root, lost_pair)["worker"].split(":")[1]))]
    assert len(attempts) == 3  # the other pair ran once
    for pid in pairs:
        assert writes.count[f"pairs/{pid}.json"] == 1  # recorded once, the lost attempt not at all
        assert _status(root, pid)["frames_sha256"] == _status(local_root, pid)["frames_sha256"]  # no frame lost
    assert not list((root / "predictions").glob(".*"))  # the lost attempt's partial frames are gone


def test_pairs_no_node_can_run_after_a_node_is_lost_fail_then_complete_on_a_rerun(
    head, worker_node, test_split, home_env, tmp_path, monkeypatch
):
    """Pairs asking for 2 CPUs fit only the worker node; it is killed during the second pair.
    That pair fails as TaskLost once no node could run it for --node-wait seconds (the run
    ends instead of waiting for ever); the same call with a new worker node resumes the
    finished pair and runs the lost one, with the in-process scores."""
    worker_node(2)
    metrics = registry.metric_specs(METRICS)
    pairs = [p.id for p in test_split.pairs]
    local = evaluate(registry.method("crossfade"), test_split, tmp_path / "local", metrics, show_progress=False)
    markers = tmp_path / "markers"
    markers.mkdir()
    order: list[str] = []

    def plan() -> None:
        _when(lambda: _started(markers), "the first pair on the worker node")
        order.append(_started(markers)[0][0])
        (markers / f"release-{order[0]}").touch()
        _when(lambda: len(_started(markers)) == 2, "the second pair on the worker node")
        order.append(next(a[0] for a in _started(markers) if a[0] != order[0]))
        head.worker.kill()

    options = RayOptions(address=head.address, resources=Resources(cpus=2), node_wait_s=3.0)
    cfg = {"marker_dir": str(markers), "timeout_s": 180.0}
    killer = _Killer(plan, markers, pairs)
    killer.start()
    with _deadline(240, "the run whose only fitting node was killed"):
        out = evaluate(ray_methods.GATED, test_split, tmp_path / "ray", metrics, cfg, show_progress=False, ray=options)
    killer.check()
    assert {n for _, n, _ in _started(markers)} == {"worker"}
    assert out.failed == [order[1]]
    root = tmp_path / "ray" / "gated" / test_split.id
    err = _status(root, order[1])["error"]
    assert (
        err.startswith("TaskLost: waited ")
        and "(--node-wait 3) for a node that can run it: it asks for CPU 2"
        " per task, but no node of the Ray cluster has that (the most one node has: CPU 1; 1 node alive"
        in err
    ), err
    assert out.results["per_pair"][order[1]]["error"] == err
    # the node is back: the same call keeps the finished pair and runs the lost one
    worker_node(2)
    writes = _Writes(monkeypatch)
    with _deadline(240, "the rerun"):
        again = evaluate(
            ray_methods.GATED, test_split, tmp_path / "ray", metrics, cfg, show_progress=False, ray=options
        )
    assert not again.failed and again.resumed == [order[0]]
    assert _scores(again.results) == _scores(local.results)
    assert writes.count[f"pairs/{order[1]}.json"] == 1 and writes.count[f"pairs/{order[0]}.json"] == 0
    for pid in pairs:
        assert (
            _status(root, pid)["frames_sha256"]
            == _status(tmp_path / "local" / "crossfade" / test_split.id, pid)["frames_sha256"]
        )


def test_cli_build_and_eval_across_two_nodes_with_the_worker_node_killed(
    head, worker_node, test_split, texmorph_home, tmp_path
):
    """`texmorph eval --executor ray --address` runs the cross-fade on the two-node cluster with
    the local scores; `texmorph build --executor ray --address` into an empty data folder survives
    the worker node's death mid-render and builds the split of a local build, every object
    rendered into the cache once."""
    from texmorph.types import Split
    from texmorph_testing import texmorph_cli

    node = worker_node(1)
    metrics = registry.metric_specs(METRICS)
    local = evaluate(registry.method("crossfade"), test_split, tmp_path / "local", metrics, show_progress=False)
    r = texmorph_cli(
        "eval",
        "--method",
        "crossfade",
        "--split",
        "test",
        "--data-dir",
        str(texmorph_home),
        "--metrics",
        ",".join(METRICS),
        "--out",
        str(tmp_path / "cli"),
        "--no-progress",
        "--executor",
        "ray",
        "--address",
        head.address,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    results = json.loads((tmp_path / "cli" / "crossfade" / test_split.id / "results.json").read_text())
    assert _scores(results) == _scores(local.results)

    data = tmp_path / "data"
    build = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "texmorph",
            "build",
            "--split",
            "test",
            "--data-dir",
            str(data),
            "--executor",
            "ray",
            "--address",
            head.address,
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    renders: list[str] = []

    def rendering_there_or_done() -> bool:
        renders.extend(c for c in map(cmdline, node.pids()) if c.startswith("ray::render"))
        return bool(renders) or build.poll() is not None

    try:
        _when(rendering_there_or_done, "an object render on the worker node")
        killed = node.kill()
        stdout, stderr = build.communicate(timeout=600)
    finally:
        build.kill()
    assert renders, f"the build ended before any render ran on the worker node: {stderr[-2000:]}"
    assert any("raylet" in c for c in killed) and any(c.startswith("ray::render") for c in killed)
    assert build.returncode == 0, stderr[-3000:]
    built = Split.load(data / "splits" / test_split.root.name)
    assert built.sha256 == test_split.sha256
    entries = sorted(e.name for e in (data / "cache" / "objects").iterdir())
    assert len(entries) == 4 and not [e for e in entries if e.startswith(".")], entries  # 4 objects, each once


def test_without_address_a_local_ray_starts_even_where_RAY_ADDRESS_names_a_cluster(
    head, tiny_split, tmp_path, monkeypatch
):
    """Without --address the work runs on a Ray of its own on this machine (as docs/cluster.md
    says), not on the cluster that $RAY_ADDRESS (or a `ray start` here) names."""
    markers = tmp_path / "markers"
    markers.mkdir()
    for pair in tiny_split.pairs:
        (markers / f"release-{pair.id}").touch()
    monkeypatch.setenv("RAY_ADDRESS", head.address)
    monkeypatch.setenv("PYTHONPATH", head.env["PYTHONPATH"])  # the local Ray's workers import ray_methods
    with _deadline(240, "the run on a local Ray"):
        out = evaluate(
            ray_methods.GATED,
            tiny_split,
            tmp_path / "ray",
            registry.metric_specs(["mse_ssim"]),
            {"marker_dir": str(markers), "hold_at": 0},
            show_progress=False,
            ray=RayOptions(workers=1),
        )
    assert not out.failed
    assert {node for _, node, _ in _started(markers)} == {"local"}  # no task ran on the head node
