"""`--executor ray`: a real local Ray cluster on this machine (two worker slots); the same
results as in-process, killed workers retried, failures recorded like local ones, objects
prepared once before their pairs, a build through Ray identical to a local one."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from texmorph import TexmorphError
from texmorph.executor import RayOptions
from texmorph.registry import registry
from texmorph.runner import evaluate

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import ray_methods  # noqa: E402 - the methods the workers import as well

METRICS = ["mse_ssim", "delta_e", "ei", "ghosting", "coverage"]


@pytest.fixture(scope="module")
def ray_cluster():
    ray = pytest.importorskip("ray", reason="Ray is an optional extra: pip install 'texmorph[ray]'")
    mp = pytest.MonkeyPatch()
    # the workers import ray_methods; they inherit the environment of the local Ray started here
    mp.setenv("PYTHONPATH", os.pathsep.join([str(HERE), *filter(None, [os.environ.get("PYTHONPATH")])]))
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, object_store_memory=100 * 1024 * 1024)
    yield ray
    ray.shutdown()
    mp.undo()


def _scores(results: dict) -> dict:
    return {
        pid: {m: v for m, v in p.items() if m not in ("seconds", "peak_memory_mb")}
        for pid, p in results["per_pair"].items()
    }


def test_ray_eval_equals_local_and_retries_killed_workers(ray_cluster, test_split, home_env, tmp_path):
    """A `test`-split eval through Ray: every pair's first attempt SIGKILLs its worker; Ray
    runs it again, and the scores are those of the in-process cross-fade, each pair once."""
    metrics = registry.metric_specs(METRICS)
    local = evaluate(registry.method("crossfade"), test_split, tmp_path / "local", metrics, show_progress=False)
    markers = tmp_path / "markers"
    markers.mkdir()
    out = evaluate(
        ray_methods.KILL_ONCE,
        test_split,
        tmp_path / "ray",
        metrics,
        {"marker_dir": str(markers)},
        show_progress=False,
        ray=RayOptions(),
    )
    assert not out.failed
    assert sorted(p.stem for p in markers.glob("*.killed")) == sorted(p.id for p in test_split.pairs)
    assert _scores(out.results) == _scores(local.results)
    root = tmp_path / "ray" / "kill-once" / test_split.id
    workers = set()
    for pair in test_split.pairs:
        st = json.loads((root / "pairs" / f"{pair.id}.json").read_text())
        assert st["status"] == "ok", st
        killed_pid = (markers / f"{pair.id}.killed").read_text()
        assert st["worker"].split(":")[1] != killed_pid  # the retry ran in a new worker process
        workers.add(st["worker"])
    manifest = json.loads((root / "predictions" / "predictions.json").read_text())
    assert sorted(manifest["seconds_per_pair"]) == sorted(p.id for p in test_split.pairs)
    assert not list((root / "predictions").glob(".*.partial"))  # the killed attempts left nothing behind


def test_ray_failure_is_recorded_like_a_local_one_and_resumes_without_ray(ray_cluster, tiny_split, tmp_path):
    flag = tmp_path / "failing"
    flag.touch()
    cfg = {
        "cache_dir": str(tmp_path / "objects"),
        "log": str(tmp_path / "log.txt"),
        "fail_on": "disc-square",
        "fail_while": str(flag),
    }
    (tmp_path / "objects").mkdir()
    metrics = registry.metric_specs(["mse_ssim", "endpoint_psnr"])
    out = evaluate(
        ray_methods.PER_OBJECT, tiny_split, tmp_path / "ray", metrics, cfg, show_progress=False, ray=RayOptions()
    )
    assert out.failed == ["disc-square"]
    st = json.loads((tmp_path / "ray" / "per-object" / tiny_split.id / "pairs" / "disc-square.json").read_text())
    assert st["status"] == "error" and st["error"] == "RuntimeError: cannot morph disc-square"
    assert "Traceback" in st["traceback"] and "ray_methods.py" in st["traceback"]
    # the same command in-process retries the failed pair and reuses the one Ray finished
    flag.unlink()
    again = evaluate(ray_methods.PER_OBJECT, tiny_split, tmp_path / "ray", metrics, cfg, show_progress=False)
    assert not again.failed and again.resumed == ["square-disc"]
    local = evaluate(ray_methods.PER_OBJECT, tiny_split, tmp_path / "local", metrics, cfg, show_progress=False)
    assert _scores(again.results) == _scores(local.results)


def test_ray_prepares_each_object_once_before_its_pairs(ray_cluster, tiny_split, tmp_path):
    """prepare_object runs once per object as its own task, before the pairs (whose prepare
    refuses to run without it); the frames equal an in-process run's."""
    objects = tmp_path / "objects"
    objects.mkdir()
    log = tmp_path / "log.txt"
    cfg = {"cache_dir": str(objects), "log": str(log)}
    metrics = registry.metric_specs(["mse_ssim", "delta_e"])
    out = evaluate(
        ray_methods.PER_OBJECT, tiny_split, tmp_path / "ray", metrics, cfg, show_progress=False, ray=RayOptions()
    )
    assert not out.failed
    calls = [ln.split()[0] for ln in log.read_text().splitlines()]
    from texmorph.hashing import capture_sha256

    assert sorted(calls) == sorted(capture_sha256(c)[:16] for p in tiny_split.pairs for c in (p.source, p.target))
    # in-process, prepare_object is the method's business (not called): the same frames need the caches
    local = evaluate(ray_methods.PER_OBJECT, tiny_split, tmp_path / "local", metrics, cfg, show_progress=False)
    assert _scores(local.results) == _scores(out.results)


def test_ray_refuses_a_task_no_node_can_run(ray_cluster, tiny_split, tmp_path):
    from texmorph import Resources

    with pytest.raises(
        TexmorphError,
        match=r"asks for CPU 1, GPU 1 per task, but no node of the Ray cluster has "
        r"that \(the most one node has: CPU 2, GPU 0; 1 node alive",
    ):
        evaluate(
            ray_methods.NEEDS_GPU,
            tiny_split,
            tmp_path,
            registry.metric_specs(["mse_ssim"]),
            show_progress=False,
            ray=RayOptions(),
        )
    with pytest.raises(
        TexmorphError,
        match=r"asks for CPU 3 per task, but no node of the Ray cluster has that "
        r"\(the most one node has: CPU 2; 1 node alive, CPU 2 in all\)",
    ):
        evaluate(
            ray_methods.PER_OBJECT,
            tiny_split,
            tmp_path,
            registry.metric_specs(["mse_ssim"]),
            show_progress=False,
            ray=RayOptions(resources=Resources(cpus=3)),
        )


def test_ray_build_equals_local_build(ray_cluster, test_split, tmp_path):
    """`build --executor ray` renders each object as a Ray task; the split is the same, file
    for file (its sha256), as the one built in-process."""
    from texmorph.executor import use_ray
    from texmorph.splits import build_split
    from texmorph.types import Split

    with use_ray(RayOptions(), tmp_path):
        root = build_split(registry.split("test"), tmp_path)
    assert Split.load(root).sha256 == test_split.sha256


def test_options_and_missing_ray_are_clear(monkeypatch):
    from texmorph.executor import RayCluster

    with pytest.raises(TexmorphError, match="--workers must be a positive integer"):
        RayOptions(workers=0)
    with pytest.raises(TexmorphError, match="with --address the cluster's own resources decide"):
        RayOptions(address="auto", workers=2)
    for bad in (-1.0, float("inf"), float("nan"), True):
        with pytest.raises(TexmorphError, match="--node-wait must be a finite number of seconds >= 0"):
            RayOptions(node_wait_s=bad)
    from texmorph import Resources
    from texmorph.executor import parse_resources

    assert parse_resources("cpus=2, gpus=1,memory_mb=8000") == Resources(cpus=2, gpus=1, memory_mb=8000)
    with pytest.raises(TexmorphError, match=r"KEY among \['cpus', 'gpus', 'memory_mb'\]; got 'gpu=1'"):
        parse_resources("gpu=1")
    with pytest.raises(TexmorphError, match="Resources.gpus must be a finite number >= 0"):
        parse_resources("gpus=-1")
    monkeypatch.setitem(sys.modules, "ray", None)  # as if not installed
    with pytest.raises(TexmorphError, match=r"pip install 'texmorph\[ray\]'"):
        RayCluster(RayOptions()).__enter__()


def test_cli_refuses_cluster_flags_without_the_ray_executor(tiny_split_dir, tmp_path):
    from texmorph_testing import texmorph_cli

    r = texmorph_cli(
        "eval", "--method", "crossfade", "--split", str(tiny_split_dir), "--out", str(tmp_path), "--address", "auto"
    )
    assert r.returncode == 2 and "--address apply to --executor ray only" in r.stderr
    r = texmorph_cli("build", "--split", "test", "--data-dir", str(tmp_path), "--node-wait", "10")
    assert r.returncode == 2 and "--node-wait apply to --executor ray only" in r.stderr


def test_concurrent_fits_of_one_object_fit_it_once(tiny_split_dir, tmp_path):
    """Two processes fit the same capture into one cache at once: one fits, the other waits
    for its lock and reads the PLY (the cache entry is written once)."""
    code = (
        "import sys, dataclasses; from texmorph.types import Capture; "
        "from texmorph_gaussians.fitting.cache import fit_cached_with_hit; "
        "from texmorph_gaussians.fitting import PRESETS; "
        "t = PRESETS['test']; cfg = dataclasses.replace(t, resolution=32, iterations=30, checkpoint_every=10, "
        "init=dataclasses.replace(t.init, points=300, stereo_planes=8), densify=dataclasses.replace(t.densify, "
        "densify_from=10, densify_until=20, densify_every=10)); "
        "g, cached = fit_cached_with_hit(Capture.load(sys.argv[1]), cfg, sys.argv[2], False); "
        "print('cached' if cached else 'fitted', g.n)"
    )
    cap = str(tiny_split_dir / "disc-square" / "source")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", code, cap, str(tmp_path)],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=env,
        )
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=600) for p in procs]
    assert all(p.returncode == 0 for p in procs), [o[1][-2000:] for o in outs]
    words = sorted(o[0].split()[0] for o in outs)
    assert words == ["cached", "fitted"], outs
    assert len({o[0].split()[1] for o in outs}) == 1  # the same Gaussians
    assert len(list(tmp_path.glob("*.ply"))) == 1 and not list(tmp_path.glob("*.checkpoint"))


def test_build_gives_up_the_renders_no_node_is_left_to_run():
    """`build --executor ray` does not wait for ever once no node can run a render (the last
    node with a CPU lost): every object left is a TaskLost with the cluster's reason, and its
    task is cancelled. (tests/core/test_ray_two_nodes.py kills real nodes; here a cluster
    where nothing can be placed stands in, as placing nothing takes a real one minutes.)"""
    from types import SimpleNamespace

    from texmorph.executor import TaskLost
    from texmorph_datasets.render_exec import RayRenders

    class Stranded:
        def __init__(self):
            self.cancelled, self.asked = [], 0

        def check_fits(self, options, what):
            pass

        def submit(self, fn, *args, options, name):
            return name

        def wait(self, refs, timeout):
            return []

        def placement_lost(self, options):
            self.asked += 1
            return "waited 5 s (--node-wait 5) for a node that can run it" if self.asked > 2 else ""

        def cancel(self, refs):
            self.cancelled += refs

    cluster = Stranded()
    jobs = [SimpleNamespace(obj=SimpleNamespace(id=i)) for i in ("apple", "orange")]
    out = {oid: res for _, oid, res in RayRenders(cluster, None).run(jobs)}
    assert sorted(out) == ["apple", "orange"] and all(isinstance(e, TaskLost) for e in out.values())
    assert str(out["apple"]) == "waited 5 s (--node-wait 5) for a node that can run it"
    assert sorted(cluster.cancelled) == ["render apple", "render orange"]
