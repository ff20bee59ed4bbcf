"""Where the units of work of ``eval`` and ``build`` run: in this process, one after another
(``local``, the default), or as tasks on a Ray cluster (``ray``; docs/cluster.md).

With Ray, ``eval`` submits one task per object preparation (a method's ``prepare_object``:
its Gaussian fit) and one per pair, each with the resources the method's spec declares;
``build`` submits one task per object render. The driver (the ``texmorph`` process) keeps
the run folder's lock and writes every status, manifest and result itself; a task writes
only its pair's frames (renamed into place when complete) and the method's scratch space.
A task whose worker dies is retried (``max_retries``), and a pair whose task fails is
recorded like a local failure. Tasks that no alive node can run any more (the only node
with the resources they ask for was lost) are given up after ``node_wait_s`` as
:class:`TaskLost`, instead of waiting for ever. Ray is an optional extra (``pip install
texmorph[ray]``), imported only here, and only when asked for.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

from .errors import TexmorphError

__all__ = ["EXECUTORS", "RayOptions", "RayCluster", "TaskLost", "current_ray", "parse_resources", "use_ray"]

EXECUTORS = ("local", "ray")


@dataclass(frozen=True)
class RayOptions:
    """How ``--executor ray`` reaches Ray."""

    address: str | None = None  # an existing cluster ("auto", "HOST:PORT", "ray://HOST:10001"); None: a local Ray
    workers: int | None = None  # local Ray only: CPU slots it gets (default: this machine's cores)
    max_retries: int = 3  # times a task is run again when its worker dies (system failures, not exceptions)
    resources: Any = None  # texmorph.method.Resources per task instead of the method spec's (--resources)
    node_wait_s: float = 300.0  # how long tasks wait while no alive node can run them (a lost node, one an
    #                             autoscaler is adding) before they are given up as TaskLost (--node-wait)

    def __post_init__(self) -> None:
        if self.workers is not None and (
            isinstance(self.workers, bool) or not isinstance(self.workers, int) or self.workers < 1
        ):
            raise TexmorphError(f"--workers must be a positive integer, got {self.workers!r}")
        if self.workers is not None and self.address:
            raise TexmorphError(
                "--workers sizes the local Ray that texmorph starts; with --address the "
                "cluster's own resources decide (drop one of the two)"
            )
        if not isinstance(self.max_retries, int) or self.max_retries < 0:
            raise TexmorphError(f"max_retries must be an integer >= 0, got {self.max_retries!r}")
        if (
            isinstance(self.node_wait_s, bool)
            or not isinstance(self.node_wait_s, (int, float))
            or not math.isfinite(self.node_wait_s)
            or self.node_wait_s < 0
        ):
            raise TexmorphError(f"--node-wait must be a finite number of seconds >= 0, got {self.node_wait_s!r}")


def parse_resources(text: str) -> Any:
    """``--resources cpus=2,gpus=1,memory_mb=8000`` as a :class:`texmorph.method.Resources`."""
    from .method import Resources

    fields = {"cpus": float, "gpus": float, "memory_mb": int}
    kw: dict[str, Any] = {}
    for item in filter(None, (i.strip() for i in text.split(","))):
        key, sep, value = item.partition("=")
        if not sep or key.strip() not in fields:
            raise TexmorphError(
                f"--resources takes KEY=VALUE items separated by commas, KEY among {sorted(fields)}; got {item!r}"
            )
        try:
            kw[key.strip()] = fields[key.strip()](value.strip())
        except ValueError:
            raise TexmorphError(f"--resources {key.strip()} expects a number, got {value.strip()!r}") from None
    return Resources(**kw)


class TaskLost(TexmorphError):
    """A task that did not come back: its worker died more often than it was retried, or
    the cluster lost it."""


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise TexmorphError(
            "--executor ray needs Ray, an optional extra: pip install 'texmorph[ray]' "
            "(or pip install 'ray>=2.9'); --executor local runs here without it"
        ) from None
    return ray


class RayCluster:
    """A connection to Ray for the length of a ``with`` block: a local Ray started on entry
    (and shut down on exit) when ``options.address`` is None, else the cluster at that
    address (left running). ``env`` is set for every task (e.g. ``TEXMORPH_HOME``, which must
    name the same shared folder on every node)."""

    def __init__(self, options: RayOptions, env: dict[str, str] | None = None):
        self.options, self.env = options, dict(env or {})
        self.ray: Any = None
        self.started = False
        self._asked: dict[str, float] = {}  # placement_lost's state, per task shape
        self._stuck: dict[str, float] = {}
        self._verdict: dict[str, str] = {}

    def __enter__(self) -> "RayCluster":
        ray = self.ray = _import_ray()
        if ray.is_initialized():  # e.g. a notebook or a test that connected already
            return self
        kw: dict[str, Any] = {"log_to_driver": False, "logging_level": logging.WARNING}
        if self.options.address:
            kw["address"] = self.options.address
        else:  # "local": a new Ray, even where $RAY_ADDRESS or a `ray start` of this machine names a cluster
            kw.update(
                address="local",
                num_cpus=self.options.workers or os.cpu_count() or 1,
                include_dashboard=False,
                object_store_memory=100 * 1024 * 1024,
            )  # the tasks pass paths and small dicts only
        try:
            ray.init(**kw)
        except Exception as e:  # noqa: BLE001 - Ray's own errors are many; say where we tried
            where = f"the Ray cluster at {self.options.address!r}" if self.options.address else "a local Ray"
            raise TexmorphError(f"could not start or reach {where}: {type(e).__name__}: {e}") from e
        self.started = True
        return self

    def __exit__(self, *exc: Any) -> None:
        if self.started:
            self.ray.shutdown()

    def resources(self) -> dict[str, float]:
        return dict(self.ray.cluster_resources())

    def nodes(self) -> list[dict[str, float]]:
        """The resources of each node alive now."""
        return [dict(n.get("Resources") or {}) for n in self.ray.nodes() if n.get("Alive")]

    def unplaceable(self, options: dict[str, Any]) -> str:
        """Why no alive node can run a task with ``options`` (a task runs on one node: the
        cluster's sum does not count), or '' when one can."""
        need = {
            k: v
            for k, v in (
                ("CPU", options.get("num_cpus", 1)),
                ("GPU", options.get("num_gpus", 0)),
                ("memory", options.get("memory", 0)),
            )
            if v
        }
        nodes = self.nodes()
        if any(all(n.get(k, 0) >= v for k, v in need.items()) for n in nodes):
            return ""
        most = {k: max((n.get(k, 0) for n in nodes), default=0) for k in need}
        total = {k: sum(n.get(k, 0) for n in nodes) for k in need}
        return (
            f"asks for {_amounts(need)} per task, but no node of the Ray cluster has that (the most one node "
            f"has: {_amounts(most)}; {len(nodes)} node{'s' if len(nodes) != 1 else ''} alive, "
            f"{_amounts(total)} in all)"
        )

    def check_fits(self, options: dict[str, Any], what: str) -> None:
        """Refuse, before anything is submitted, a task no node of the cluster could run."""
        why = self.unplaceable(options)
        if why:
            raise TexmorphError(
                f"{what} {why}; give a local Ray more with --workers, or run on a cluster with a node that has them"
            )

    def placement_lost(self, options: dict[str, Any]) -> str:
        """'' while tasks with ``options`` can be placed, or have been unplaceable for at most
        ``node_wait_s``; then why they are given up (asked at most every 2 s: it asks the GCS)."""
        now = time.monotonic()
        key = repr(sorted(options.items()))
        if now - self._asked.get(key, -math.inf) < 2.0:
            return self._verdict.get(key, "")
        self._asked[key] = now
        why = self.unplaceable(options)
        if not why:
            self._stuck.pop(key, None)
            self._verdict[key] = ""
            return ""
        since = self._stuck.setdefault(key, now)
        waited = now - since
        self._verdict[key] = (
            f"waited {waited:.0f} s (--node-wait {self.options.node_wait_s:g}) for a node that "
            f"can run it: it {why}; the node that had them may have been lost: start one and run "
            "the same command again (what finished is kept)"
            if waited >= self.options.node_wait_s
            else ""
        )
        return self._verdict[key]

    def submit(self, fn: Callable[..., Any], *args: Any, options: dict[str, Any], name: str) -> Any:
        if self.env:  # per task, so that it holds on a cluster someone else connected to as well
            options = {**options, "runtime_env": {"env_vars": self.env}}
        remote = self.ray.remote(fn).options(
            name=name, max_retries=self.options.max_retries, retry_exceptions=False, **options
        )
        return remote.remote(*args)

    def wait(self, refs: Sequence[Any], timeout: float) -> list[Any]:
        """The refs of ``refs`` that have finished within ``timeout`` seconds (maybe none)."""
        if not refs:
            return []
        done, _ = self.ray.wait(list(refs), num_returns=len(refs), timeout=timeout, fetch_local=True)
        return done

    def result(self, ref: Any) -> Any:
        """A finished task's value; a task that raised re-raises its exception, a lost one raises
        :class:`TaskLost`."""
        exc = self.ray.exceptions
        try:
            return self.ray.get(ref)
        except exc.RayTaskError as e:
            cause = e.as_instanceof_cause() if hasattr(e, "as_instanceof_cause") else e
            raise cause from None
        except (
            exc.WorkerCrashedError,
            exc.NodeDiedError,
            exc.ObjectLostError,
            exc.TaskCancelledError,
            exc.RaySystemError,
        ) as e:
            raise TaskLost(
                f"the Ray task did not come back after {self.options.max_retries} retries: "
                f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
            ) from None

    def cancel(self, refs: Sequence[Any]) -> None:
        for r in refs:
            with contextlib.suppress(Exception):
                self.ray.cancel(r, force=True)


def _amounts(res: dict[str, float]) -> str:
    return ", ".join(f"{k} {v / 2**20:g} MiB" if k == "memory" else f"{k} {v:g}" for k, v in res.items())


def set_task_threads(threads: int) -> None:
    """In a worker: the thread pools of torch and of the BLAS libraries sized to the task's CPUs
    (a reused worker may have run a task with a different size before)."""
    os.environ["OMP_NUM_THREADS"] = str(threads)
    import sys

    torch = sys.modules.get("torch")
    if torch is None:
        with contextlib.suppress(ImportError):
            import torch  # noqa: F811 - only to size its pool before the method imports it
    if torch is not None:
        torch.set_num_threads(threads)


_CURRENT: list[RayCluster] = []


@contextlib.contextmanager
def use_ray(options: RayOptions, data: str | os.PathLike | None = None) -> Iterator[RayCluster]:
    """Within the block, :func:`current_ray` is a connected cluster (``build`` renders its
    objects there); ``data`` (the data folder) is given to the workers as ``TEXMORPH_HOME``."""
    env = {"TEXMORPH_HOME": str(Path(data).resolve())} if data is not None else {}
    with RayCluster(options, env) as cluster:
        _CURRENT.append(cluster)
        try:
            yield cluster
        finally:
            _CURRENT.remove(cluster)


def current_ray() -> RayCluster | None:
    """The cluster of the innermost :func:`use_ray` block, or None (work runs here)."""
    return _CURRENT[-1] if _CURRENT else None
