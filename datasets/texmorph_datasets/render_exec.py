"""Where the objects of a build are rendered: one interface, three backends, chosen in one place.

Every backend takes :class:`~texmorph_datasets.objects.ObjectJob` s and yields events
``("progress", id, views done, views)``, ``("done", id, metadata)`` and ``("error", id,
exception)``; each runs :func:`~texmorph_datasets.objects.render_object` per job:

* :class:`InProcess`: one job after the other in this process (one object left, or
  ``$TEXMORPH_BUILD_WORKERS=1``);
* :class:`ProcessPool`: ``$TEXMORPH_BUILD_WORKERS`` render worker processes (default: the
  number of CPU cores, at most 2; ``python -m texmorph_datasets.render_worker``, a fresh
  interpreter each, so Mitsuba is never forked), each given ``cores / workers`` Dr.Jit
  threads so they do not oversubscribe;
* :class:`RayRenders`: one Ray task per object on the cluster of ``build --executor ray``
  (:func:`texmorph.executor.current_ray`).

:func:`choose_executor` picks one; :func:`render_objects` serves what the object cache
already holds and renders the rest on it.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, ClassVar, Iterator, Protocol, Sequence

from texmorph.errors import TexmorphError, WorkerError

from .objects import ObjectJob, cached_meta, init_worker, render_object

__all__ = [
    "RenderExecutor",
    "InProcess",
    "ProcessPool",
    "RayRenders",
    "choose_executor",
    "render_objects",
    "ENV_WORKERS",
    "WORKER_ARGV",
    "WORKER_EXIT_TIMEOUT_S",
]

ENV_WORKERS = "TEXMORPH_BUILD_WORKERS"
#: seconds a render worker has to exit once its input is closed, before it is killed
WORKER_EXIT_TIMEOUT_S = 60.0
#: the render worker's command line (None: ``python -m texmorph_datasets.render_worker``); tests swap it
WORKER_ARGV: Sequence[str] | None = None

Progress = Callable[[float, float, str], None]
#: ("progress", id, k, n) | ("done", id, metadata) | ("error", id, exception)
Event = tuple


class RenderExecutor(Protocol):
    """Renders jobs into their cache entries, yielding events as they come."""

    #: appended to the "rendered" / "FAILED" progress line of each object
    label: ClassVar[str]

    def run(self, jobs: list[ObjectJob]) -> Iterator[Event]: ...


@dataclass(frozen=True)
class InProcess:
    """One job after the other in this process: no worker to start for a single object."""

    label: ClassVar[str] = ""

    def run(self, jobs: list[ObjectJob]) -> Iterator[Event]:
        for job in jobs:
            try:
                yield ("done", job.obj.id, render_object(job))
            except Exception as e:  # noqa: BLE001 - reported per object
                yield ("error", job.obj.id, e)


@dataclass(frozen=True)
class RayRenders:
    """One Ray task per object (one CPU: one Dr.Jit thread); a :class:`~texmorph.executor.TaskLost`
    for the objects no node is left to run."""

    cluster: Any  # texmorph.executor.RayCluster
    choice: Any  # the parent's variant choice

    label: ClassVar[str] = " (ray)"

    def run(self, jobs: list[ObjectJob]) -> Iterator[Event]:
        from texmorph.executor import TaskLost

        cluster, options = self.cluster, {"num_cpus": 1.0}
        cluster.check_fits(options, "`build --executor ray`")
        refs = {
            cluster.submit(_ray_render_task, job, self.choice, options=options, name=f"render {job.obj.id}"): job.obj.id
            for job in jobs
        }
        try:
            while refs:
                for ref in cluster.wait(list(refs), timeout=1.0):
                    oid = refs.pop(ref)
                    try:
                        yield ("done", oid, cluster.result(ref))
                    except Exception as e:  # noqa: BLE001 - reported per object, like a local failure
                        yield ("error", oid, e)
                lost = cluster.placement_lost(options) if refs else ""
                if lost and not cluster.wait(list(refs), timeout=0):  # none came back meanwhile
                    cluster.cancel(list(refs))
                    for oid in list(refs.values()):
                        yield ("error", oid, TaskLost(lost))
                    refs.clear()
        except BaseException:
            cluster.cancel(list(refs))
            raise


def _ray_render_task(job: ObjectJob, choice: Any) -> dict[str, Any]:
    """One object's renders on a Ray worker (one CPU: one Dr.Jit thread)."""
    init_worker(choice, 1, None)
    return render_object(job)


@dataclass(frozen=True)
class ProcessPool:
    """``workers`` render worker subprocesses taking jobs from one shared queue (the protocol is
    :mod:`texmorph_datasets.render_worker`'s); when every worker died, the jobs left fail."""

    workers: int
    choice: Any  # the parent's variant choice, reused by the workers (no probe)
    threads: int  # Dr.Jit threads per worker

    label: ClassVar[str] = ""

    def run(self, jobs: list[ObjectJob]) -> Iterator[Event]:
        import queue as queue_mod
        import threading

        todo: queue_mod.Queue = queue_mod.Queue()
        for job in jobs:
            todo.put(job)
        events: queue_mod.Queue = queue_mod.Queue()
        for _ in range(self.workers):
            threading.Thread(target=_serve, args=(todo, events, self.choice, self.threads), daemon=True).start()
        alive = self.workers
        while alive:
            ev = events.get()
            if ev[0] == "exit":  # one per worker, whatever happened to it
                alive -= 1
                continue
            yield ev
        while not todo.empty():  # every worker died: the rest failed
            job = todo.get_nowait()
            yield ("error", job.obj.id, WorkerError("no render worker left"))


def _send(proc: Any, obj: Any) -> None:
    """One protocol line to a worker: a base64 pickle."""
    import base64
    import pickle

    proc.stdin.write(base64.b64encode(pickle.dumps(obj)).decode() + "\n")
    proc.stdin.flush()


def _render_on(proc: Any, job: ObjectJob, events: Any) -> None:
    """Have a worker render one job: forward its progress, then put its outcome; a worker that
    dies meanwhile raises :class:`WorkerError`."""
    _send(proc, job)
    while True:
        line = proc.stdout.readline()
        if not line:
            raise WorkerError(f"render worker died while rendering {job.obj.id} (status {proc.wait()})")
        msg = json.loads(line)
        if "progress" in msg:
            events.put(("progress", *msg["progress"]))
        elif "done" in msg:
            events.put(("done", msg["done"], msg["meta"]))
            return
        elif "error" in msg:
            # as in one process: the object's bad input a TexmorphError, anything else a plain error
            kind = TexmorphError if msg.get("bad_input") else RuntimeError
            events.put(("error", msg["error"], kind(msg["message"])))
            return


def _stop(proc: Any) -> None:
    """Close a worker's input and wait for it; one that does not end when its input does is
    killed after :data:`WORKER_EXIT_TIMEOUT_S`, not waited for forever."""
    import subprocess

    try:
        proc.stdin.close()
    except OSError:
        pass
    try:
        proc.wait(timeout=WORKER_EXIT_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def _serve(todo: Any, events: Any, choice: Any, threads: int) -> None:
    """One worker's thread: start the process, feed it jobs until none is left, stop it. The job
    it was on when it failed (or every job, if it did not start) is the build's to report; it
    always ends with an ``("exit", None)`` event."""
    import queue as queue_mod
    import subprocess
    import sys

    proc = subprocess.Popen(
        list(WORKER_ARGV or [sys.executable, "-m", "texmorph_datasets.render_worker"]),
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        bufsize=1,
    )
    current = None
    try:
        _send(proc, (choice, threads))
        if not proc.stdout.readline():
            raise WorkerError(f"render worker exited at start-up (status {proc.wait()})")
        while True:
            try:
                current = todo.get_nowait()
            except queue_mod.Empty:
                break
            _render_on(proc, current, events)
            current = None
        proc.stdin.write("\n")
        proc.stdin.flush()
    except Exception as e:  # noqa: BLE001 - the job (or all left) fail, the build reports them
        if current is not None:
            events.put(("error", current.obj.id, e))
    finally:
        try:
            _stop(proc)
        finally:
            events.put(("exit", None))


def _workers(n_jobs: int) -> int:
    """``$TEXMORPH_BUILD_WORKERS``, else the CPU cores (at most 2, at most one per job)."""
    env = os.environ.get(ENV_WORKERS, "").strip()
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            raise TexmorphError(f"{ENV_WORKERS} must be an integer, got {env!r}") from None
    return max(1, min(2, os.cpu_count() or 1, n_jobs))


def choose_executor(n_jobs: int) -> RenderExecutor:
    """The one place a backend is chosen for ``n_jobs`` objects: the Ray cluster in use (``build
    --executor ray``), else a process pool when more than one worker would run, else this process."""
    from texmorph.executor import current_ray

    from .render import choose_variant

    choice = choose_variant()
    cluster = current_ray()
    if cluster is not None:
        return RayRenders(cluster, choice)
    workers = min(_workers(n_jobs), n_jobs)
    if workers <= 1:
        return InProcess()
    return ProcessPool(workers, choice, max(1, (os.cpu_count() or 1) // workers))


def render_objects(jobs: list[ObjectJob], progress: Progress, views: int) -> dict[str, Any]:
    """Render every job not in the cache on the backend :func:`choose_executor` picks; returns
    ``{object id: metadata or Exception}``; progress counts views."""
    total = float(len(jobs) * views)
    done_views: dict[str, int] = {}
    results: dict[str, Any] = {}
    todo = []
    for job in jobs:
        meta = cached_meta(Path(job.entry))
        if meta is not None:
            results[job.obj.id] = meta
            done_views[job.obj.id] = views
            progress(sum(done_views.values()), total, f"{job.obj.id}: cached")
        else:
            if (Path(job.entry) / "object.json").is_file():
                progress(sum(done_views.values()), total, f"{job.obj.id}: cached renders damaged, rendering again")
            todo.append(job)
    if not todo:
        return results
    Path(todo[0].entry).parent.mkdir(parents=True, exist_ok=True)
    executor = choose_executor(len(todo))
    for kind, oid, *rest in executor.run(todo):
        if kind == "progress":
            done_views[oid] = rest[0]
            progress(sum(done_views.values()), total, f"{oid} view {rest[0]}/{rest[1]}")
            continue
        results[oid] = rest[0]
        done_views[oid] = views
        outcome = "rendered" if kind == "done" else "FAILED"
        progress(sum(done_views.values()), total, f"{oid}: {outcome}{executor.label}")
    return results
