"""`texmorph eval --executor ray`: the pairs of a run as Ray tasks (:mod:`texmorph.executor`), after one task
per object their method prepares (its ``prepare_object``: a Gaussian fit). A task runs
:func:`texmorph.pairrun.run_pair` and returns the pair's status; the driver records it.
"""

from __future__ import annotations

import os
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

from .executor import RayCluster, RayOptions, TaskLost, set_task_threads, use_ray
from .hashing import capture_sha256
from .method import MethodSpec, stage_capture
from .pairrun import run_pair
from .splits import data_dir
from .types import Capture, Split

__all__ = ["run_on_ray"]


def _pair_task(
    spec: MethodSpec, config: Any, split_root: str, pid: str, root: str, threads: int, *after: Any
) -> dict[str, Any]:
    """A pair on a Ray worker (``after``: the object tasks it waits for). Its status is
    returned to the driver, which writes it."""
    set_task_threads(threads)
    st, _ = run_pair(spec, config, Split.load(Path(split_root)), pid, Path(root))
    st["worker"] = f"{os.uname().nodename}:{os.getpid()}"
    return st


def _object_task(
    spec: MethodSpec, config: Any, capture_root: str, background: tuple[float, float, float], threads: int
) -> dict[str, Any]:
    """One object's ``prepare_object`` on a Ray worker; a failure is returned, not raised (the
    pairs that use the object still run, and fail with the method's own error and traceback)."""
    set_task_threads(threads)
    t0 = time.perf_counter()
    try:
        with tempfile.TemporaryDirectory(prefix="texmorph-inputs-") as stage:
            capture = stage_capture(Capture.load(Path(capture_root)), Path(stage) / "capture")
            impl: Any = spec.build(config)  # a method that prepares per object (Method has no prepare_object)
            impl.prepare_object(capture, tuple(background), lambda *a: None)
    except (KeyboardInterrupt, SystemExit):
        raise
    except Exception as e:
        return {"capture": capture_root, "error": f"{type(e).__name__}: {e}", "seconds": time.perf_counter() - t0}
    return {"capture": capture_root, "seconds": time.perf_counter() - t0}


def _object_roles(spec: MethodSpec) -> tuple[str, ...]:
    return tuple(r for r, i in (("source", "source_views"), ("target", "target_views")) if i in spec.inputs)


def _lost(why: str) -> dict[str, Any]:
    """The status of a pair whose task never came back."""
    return {"status": "error", "error": why, "traceback": "", "seconds": 0.0}


@dataclass
class _Tasks:
    """The tasks of one run in flight: pairs and object preparations, and the frames of each pair the bar
    has counted."""

    running: dict[Any, str]  # pair task -> its pair
    objects: dict[str, Any]  # capture content key -> its prepare_object task, until it is back
    names: dict[str, str]  # capture content key -> "<pair>/<role>", for messages
    counted: dict[str, int] = field(default_factory=dict)

    def refs(self) -> list[Any]:
        return [*self.running, *self.objects.values()]


def _submit_objects(
    cluster: RayCluster, spec: MethodSpec, config: Any, split: Split, todo: list[str], opts: dict, threads: int
) -> tuple[dict[str, Any], dict[str, str], dict[str, list[Any]]]:
    """One ``prepare_object`` task per distinct object (content identity: an object used by several pairs
    sits in a folder per pair, and is prepared once); returns the tasks, their names and each pair's."""
    objects: dict[str, Any] = {}
    names: dict[str, str] = {}
    after: dict[str, list[Any]] = {pid: [] for pid in todo}
    for pid in todo:
        pair = split.pair(pid)
        for role in _object_roles(spec):
            cap = getattr(pair, role)
            key = capture_sha256(cap)
            if key not in objects:
                names[key] = f"{pid}/{role}"
                objects[key] = cluster.submit(
                    _object_task,
                    spec,
                    config,
                    str(Path(cap.root).resolve()),
                    tuple(split.background),
                    threads,
                    options=opts,
                    name=f"prepare {names[key]}",
                )
            after[pid].append(objects[key])
    return objects, names, after


def run_on_ray(
    options: RayOptions,
    spec: MethodSpec,
    config: Any,
    impl_cls: type,
    split: Split,
    todo: list[str],
    root: Path,
    bar: Any,
    frames_per_pair: Mapping[str, int],
    record: Callable[[str, dict[str, Any]], None],
) -> None:
    """Run ``todo``'s pairs as Ray tasks (after one task per object their method prepares),
    recording each status as it comes back; the bar counts the frames of running pairs from
    their partial folders on the shared file system."""
    if not todo:
        return
    root = root.resolve()
    resources = options.resources or spec.resources
    opts = resources.ray_options()
    threads = resources.threads
    with use_ray(options, data_dir()) as cluster:
        cluster.check_fits(opts, f"method {spec.id!r} (resources {resources.to_json()})")
        objects: dict[str, Any] = {}
        names: dict[str, str] = {}
        after: dict[str, list[Any]] = {pid: [] for pid in todo}
        if callable(getattr(impl_cls, "prepare_object", None)):
            objects, names, after = _submit_objects(cluster, spec, config, split, todo, opts, threads)
        running: dict[Any, str] = {}
        for pid in todo:
            ref = cluster.submit(
                _pair_task,
                spec,
                config,
                str(Path(split.root).resolve()),
                pid,
                str(root),
                threads,
                *after[pid],
                options=opts,
                name=f"{spec.id} {pid}",
            )
            running[ref] = pid
        tasks = _Tasks(running, dict(objects), names, {pid: 0 for pid in todo})
        try:
            while tasks.running:
                _collect(cluster, tasks, opts, bar, frames_per_pair, record)
                _count_partial(tasks, root / "predictions", bar, frames_per_pair)
                left = f", {len(tasks.objects)} object(s) preparing" if tasks.objects else ""
                bar.set_postfix_str(f"ray: {len(tasks.running)} pair(s) left{left}")
        except BaseException:
            cluster.cancel(tasks.refs())
            raise


def _collect(
    cluster: RayCluster,
    tasks: _Tasks,
    opts: dict,
    bar: Any,
    frames_per_pair: Mapping[str, int],
    record: Callable[[str, dict[str, Any]], None],
) -> None:
    """One round of the driver's loop: object preparations that came back (a failure is told, its pairs
    say more), pairs that came back (recorded), and, when no alive node can run the tasks left, those
    given up as lost."""
    for ref in cluster.wait(list(tasks.objects.values()), timeout=0):
        key = next(k for k, r in tasks.objects.items() if r == ref)
        del tasks.objects[key]
        try:
            res = cluster.result(ref)
        except Exception as e:  # noqa: BLE001 - the pairs that need it report it
            res = {"error": f"{type(e).__name__}: {e}"}
        if res.get("error"):
            bar.write(f"preparing {tasks.names[key]} failed: {res['error']} (its pairs will say more)")

    def done(pid: str, st: dict[str, Any]) -> None:
        bar.update(frames_per_pair[pid] - tasks.counted[pid])
        tasks.counted[pid] = frames_per_pair[pid]
        record(pid, st)

    for ref in cluster.wait(list(tasks.running), timeout=0.5):
        pid = tasks.running.pop(ref)
        try:
            st = cluster.result(ref)
        except TaskLost as e:
            st = _lost(f"TaskLost: {e}")
        except Exception as e:  # noqa: BLE001 - e.g. an object task it waited for was lost
            st = _lost(f"{type(e).__name__}: {e}")
        done(pid, st)
    lost = cluster.placement_lost(opts) if tasks.running else ""
    if lost and not cluster.wait(list(tasks.running), timeout=0):  # none came back meanwhile
        cluster.cancel(tasks.refs())
        for pid in tasks.running.values():
            done(pid, _lost(f"TaskLost: {lost}"))
        tasks.running.clear()
        tasks.objects.clear()


def _count_partial(tasks: _Tasks, pred: Path, bar: Any, frames_per_pair: Mapping[str, int]) -> None:
    """Move the bar by the frames of running pairs, as their partial folders show them."""
    for pid in tasks.running.values():
        n = min(frames_per_pair[pid], sum(1 for _ in (pred / f".{pid}.partial").glob("*/*.png")))
        if n > tasks.counted[pid]:
            bar.update(n - tasks.counted[pid])
            tasks.counted[pid] = n
