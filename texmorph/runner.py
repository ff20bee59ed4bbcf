"""`texmorph eval`: run a method on every pair of a split, write predictions, score them.

Layout under ``out/<method>/<split>/`` (append-only, resumable)::

    run.json              identity of the run: method, config, split sha256
    predictions/          the submission layout of formats.md (predictions.json + frames)
    pairs/<pair>.json     per-pair status: ok (seconds, peak memory, device) or error
    work/<pair>/          the method's scratch space (caches, checkpoints)
    inputs/<pair>/        while a pair runs: copies of what its method may see (MethodInputs.for_pair)
    .scores/<pair>.json   per-pair scores keyed by frame hashes and metric versions
    results.json          the scored results
    sheets/<pair>.png     contact sheet: GT A, the K frames, GT B, for up to three cameras
    sheets/<pair>.webp    orbit-and-morph animation (and <pair>.mp4 with imageio-ffmpeg)

A pair's frames are rendered into a hidden folder and renamed into place when complete,
so an interrupted run never leaves a pair that looks finished but is not.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import threading
import time
import traceback
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from .errors import TexmorphError, check_id
from .executor import RayOptions
from .imageio import atomic_write_bytes, write_rgba
from .method import MethodInputs, MethodSpec, declared_inputs
from .metric import MetricSpec, PairCost
from .results import build_results, write_results
from .scoring import ScoreCache, predictions_sha256, score_predictions
from .types import Camera, Split
from .validate import PREDICTIONS_FORMAT_VERSION, SubmissionError, frame_name, validate_predictions

__all__ = [
    "evaluate",
    "EvalOutcome",
    "render_pair",
    "run_pair",
    "check_frame",
    "run_dir",
    "run_science",
    "config_hash",
    "write_json",
    "changed_frames",
    "RunLock",
]


@dataclass
class EvalOutcome:
    results: dict[str, Any]
    results_path: Path
    sheets: list[Path]
    failed: list[str]
    resumed: list[str]
    write_status: str


def run_science(identity: Any) -> dict[str, Any]:
    """What decides whether a run folder's predictions can be reused: the method (id,
    version, name), its config and the split; not provenance (the installed package), how
    tables group it (ablation_of), how its card describes it (description) or what it declares
    it used (inputs: the spec's, or the config's ``inputs_used``, which the config already holds)."""
    if not isinstance(identity, dict):
        return {"damaged": True}
    method = m if isinstance(m := identity.get("method"), dict) else {}
    provenance = ("package", "ablation_of", "inputs", "description")
    return {
        "method": {k: v for k, v in method.items() if k not in provenance},
        "config": identity.get("config"),
        "config_hash": identity.get("config_hash"),
        "split": identity.get("split"),
        **({"damaged": identity["damaged"]} if "damaged" in identity else {}),
    }


def run_dir(out: Path, method_id: str, split_id: str) -> Path:
    return Path(out) / check_id("method", method_id) / check_id("split", split_id)


class PeakMemory:
    """Peak resident memory of this process while the block runs (polls /proc, 20 Hz)."""

    def __init__(self, interval: float = 0.05):
        self.interval, self.peak_mb = interval, 0.0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    @staticmethod
    def rss_mb() -> float:
        try:
            with open("/proc/self/statm") as f:
                return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
        except (OSError, ValueError):
            import resource

            return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0

    def _poll(self) -> None:
        while not self._stop.wait(self.interval):
            self.peak_mb = max(self.peak_mb, self.rss_mb())

    def __enter__(self) -> "PeakMemory":
        self.peak_mb = self.rss_mb()
        self._thread = threading.Thread(target=self._poll, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        if self._thread:
            self._thread.join()
        self.peak_mb = max(self.peak_mb, self.rss_mb())


def check_frame(img: Any, camera: Camera, method_id: str, t: float) -> np.ndarray:
    """A method's frame, checked: ``[H, W, 4]`` finite values in [0, 1]."""
    arr = np.asarray(img)
    want = (camera.height, camera.width, 4)
    if arr.shape != want:
        raise TexmorphError(
            f"method {method_id!r} rendered shape {list(arr.shape)} at camera {camera.id!r}, "
            f"t={t:g}; expected {list(want)} (H, W, RGBA)"
        )
    if arr.dtype != np.float64:  # float64 is kept: rounding to 8 bits happens once, at the end
        arr = arr.astype(np.float32, copy=False)
    if not np.all(np.isfinite(arr)):
        raise TexmorphError(f"method {method_id!r} rendered non-finite values at camera {camera.id!r}, t={t:g}")
    lo, hi = float(arr.min()), float(arr.max())
    if lo < -1e-3 or hi > 1 + 1e-3:
        raise TexmorphError(
            f"method {method_id!r} rendered values in [{lo:.4g}, {hi:.4g}] at camera "
            f"{camera.id!r}, t={t:g}; expected straight-alpha RGBA in [0, 1]"
        )
    return np.clip(arr, 0.0, 1.0)


def render_pair(
    impl: Any, spec: MethodSpec, split: Split, pair_id: str, dest: Path, tick: Callable[[str], None]
) -> None:
    """Render every camera and time of one pair into ``dest`` (the final folder), atomically."""
    pair = split.pair(pair_id)
    partial = dest.parent / f".{dest.name}.partial"
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir(parents=True)
    try:
        for cid, cam in pair.cameras.items():
            for k, t in enumerate(split.times):
                frame = check_frame(impl.render(cam, float(t)), cam, spec.id, t)
                write_rgba(partial / cid / frame_name(k), frame)
                tick(f"{pair_id} {cid} t={t:.2f}")
        if hasattr(impl, "export_geometry") and "geometry" in spec.outputs:
            for k, t in enumerate(split.times):
                impl.export_geometry(float(t), partial / "geometry" / f"{k:03d}.ply")
        if hasattr(impl, "export_gaussians") and "gaussians" in spec.outputs:
            from .splats import reduce_gaussians_ply

            for k, t in enumerate(split.times):  # for viewers: the most visible, SH degree 0 (texmorph.splats)
                full = partial / "gaussians" / f".{k:03d}.full.ply"
                impl.export_gaussians(float(t), full)
                reduce_gaussians_ply(full, partial / "gaussians" / f"{k:03d}.ply")
                full.unlink()
        if hasattr(impl, "correspondence") and "correspondence" in spec.outputs:
            arrays = {k: np.asarray(v) for k, v in impl.correspondence().items()}
            with open(partial / "correspondence.npz", "wb") as f:
                np.savez_compressed(f, **arrays)  # type: ignore[arg-type]  # numpy's stub: allow_pickle
        if dest.exists():
            shutil.rmtree(dest)
        os.replace(partial, dest)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise


def _cannot_run(spec: MethodSpec, pair: Any) -> str:
    """Why ``spec`` cannot run on ``pair`` at all (not a failure: the pair is skipped), or ''."""
    if "endpoints" in spec.inputs:
        missing = [c for c in pair.cameras if c not in pair.gt_source or c not in pair.gt_target]
        if missing:
            return (
                f"image-pair methods need both endpoint images at every evaluation camera; pair {pair.id!r} "
                f"({pair.kind}) has them at none of {missing[:3]}{'...' if len(missing) > 3 else ''}"
            )
    return ""


def config_hash(spec: MethodSpec, config: dict[str, Any]) -> str:
    blob = json.dumps({"id": spec.id, "version": spec.version, "config": config}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _tell(bar: Any, done: int, message: str) -> None:
    """Move a tqdm bar to ``done`` and show ``message`` (the scoring's progress callback)."""
    bar.update(done - bar.n)
    bar.set_postfix_str(message)


def _device_of(impl: Any) -> str:
    dev = getattr(impl, "device", None)
    if dev:
        return str(dev)
    torch = sys.modules.get("torch")
    if torch is not None and torch.cuda.is_available():
        return f"cuda:{torch.cuda.get_device_name(0)}"
    return "cpu"


def write_json(path: Path, doc: Any) -> None:
    atomic_write_bytes(path, (json.dumps(doc, indent=2) + "\n").encode())


def _frame_hashes(pair_dir: Path) -> dict[str, str]:
    """sha256 of every file a pair's rendering wrote (``<camera>/<k>.png``, geometry, ...), by relative path."""
    from .hashing import folder_digests

    return folder_digests(pair_dir)


def changed_frames(pair_dir: Path, recorded: Mapping[str, str] | None, pair: Any, K: int) -> list[str]:
    """Files of a finished pair that are missing or differ from the hashes recorded when they
    were written; without recorded hashes (runs of before), the frames that are missing."""
    from .hashing import file_sha256
    from .validate import frame_name

    if not recorded:
        return [
            f"{c}/{frame_name(k)}"
            for c in pair.cameras
            for k in range(K)
            if not (pair_dir / c / frame_name(k)).is_file()
        ]
    return [
        rel
        for rel, digest in recorded.items()
        if not (pair_dir / rel).is_file() or file_sha256(pair_dir / rel) != digest
    ]


def evaluate(
    spec: MethodSpec,
    split: Split,
    out: str | Path,
    metrics: list[MetricSpec],
    config_overrides: dict[str, Any] | None = None,
    force: bool = False,
    show_progress: bool = True,
    pairs: list[str] | None = None,
    ray: "RayOptions | None" = None,
    root: Path | None = None,
    write_results_file: bool = True,
) -> EvalOutcome:
    """Run ``spec`` on ``split`` (all pairs, or ``pairs``), then score with ``metrics``.

    Resumes a previous run with the same method config and split sha256; refuses to
    mix runs that differ (``force=True`` discards the old one). One run folder has one
    writer at a time: a second ``evaluate`` on the same folder, in any process, is refused
    while the first holds its lock (``<run>/.lock``; the lock goes with the process).

    With ``ray`` (:class:`texmorph.executor.RayOptions`) the objects' preparations and the
    pairs run as Ray tasks (docs/cluster.md); the results are those of a local run.

    ``root`` is the run folder (default ``out/<method>/<split>``; :mod:`texmorph.studies` puts one seed or
    one config of a study in a folder of its own); without ``write_results_file`` the results are returned
    but not written (a seed of a multi-seed run, whose one results file holds every seed).
    """
    from .splits import verified_digests

    # damaged ground truth is refused before anything runs (docs/datasets.md); the digests check,
    # before scoring, that nothing changed it while the method ran
    _, digests = verified_digests(split.root)
    root = Path(root) if root is not None else run_dir(Path(out), spec.id, split.id)
    with RunLock(root):
        return _evaluate(
            spec,
            split,
            out,
            metrics,
            config_overrides,
            force,
            show_progress,
            pairs,
            ray,
            digests,
            root=root,
            write_results_file=write_results_file,
        )


class RunLock:
    """An exclusive ``flock`` on ``<root>/.lock`` (released by the kernel if the process dies)."""

    def __init__(self, root: Path):
        self.root = Path(root)
        self.fh: Any = None  # the open lock file while held

    def __enter__(self) -> "RunLock":
        import fcntl

        self.root.mkdir(parents=True, exist_ok=True)
        self.fh = open(self.root / ".lock", "a+")
        try:
            fcntl.flock(self.fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.fh.seek(0)
            holder = self.fh.read().strip() or "another process"
            self.fh.close()
            raise TexmorphError(
                f"{self.root} is being written by another `texmorph eval` ({holder}); wait for it "
                "to finish, or give this run another --out"
            ) from None
        self.fh.seek(0)
        self.fh.truncate()
        self.fh.write(f"pid {os.getpid()} since {time.strftime('%Y-%m-%d %H:%M:%S')}\n")
        self.fh.flush()
        return self

    def __exit__(self, *exc: Any) -> None:
        import fcntl

        if self.fh is not None:
            self.fh.seek(0)
            self.fh.truncate()
            fcntl.flock(self.fh.fileno(), fcntl.LOCK_UN)
            self.fh.close()


def _evaluate(
    spec: MethodSpec,
    split: Split,
    out: str | Path,
    metrics: list[MetricSpec],
    config_overrides: dict[str, Any] | None = None,
    force: bool = False,
    show_progress: bool = True,
    pairs: list[str] | None = None,
    ray: "RayOptions | None" = None,
    digests: Mapping[str, str] | None = None,
    root: Path | None = None,
    write_results_file: bool = True,
) -> EvalOutcome:
    """:func:`evaluate` once the split is verified (``digests``: its files' hashes then) and
    the run folder (``root``) locked."""
    from tqdm.auto import tqdm

    config = spec.make_config(config_overrides)
    config_dict = json.loads(json.dumps(spec.config_dict(config)))  # as run.json holds it (tuples are lists)
    inputs_used = declared_inputs(spec, config_dict)  # a bad inputs_used fails here, before anything runs
    try:  # a bad value is refused here, once, before anything is written (not as a failure of every pair)
        impl_at_start = spec.build(config)
    except TexmorphError:
        raise
    except Exception as e:
        raise TexmorphError(
            f"method {spec.id!r} cannot be built with config {config_dict}: {type(e).__name__}: {e}"
        ) from e
    root = Path(root) if root is not None else run_dir(Path(out), spec.id, split.id)
    identity = {
        "method": spec.record(),
        "config": config_dict,
        "config_hash": config_hash(spec, config_dict),
        "split": {"id": split.id, "sha256": split.sha256},
    }
    ident_path = root / "run.json"
    if ident_path.is_file():
        try:
            old = json.loads(ident_path.read_text())
        except (ValueError, UnicodeDecodeError):
            old = {"damaged": str(ident_path)}
        if run_science(old) != run_science(identity):
            if not force:
                was, now = run_science(old), run_science(identity)
                what = (
                    "identity (run.json damaged)"
                    if "damaged" in old
                    else " and ".join(k for k in ("method", "config", "split") if was.get(k) != now.get(k))
                )
                fields = sorted(
                    k
                    for k in set(was.get("method") or {}) | set(now.get("method") or {})
                    if (was.get("method") or {}).get(k) != (now.get("method") or {}).get(k)
                )
                if fields:
                    what += f" ({', '.join(fields)} of the method record)"
                raise TexmorphError(
                    f"{root} holds a run with a different {what or 'method version/config'} "
                    f"(old config hash {old.get('config_hash')}, "
                    f"split sha {str(old.get('split', {}).get('sha256', ''))[:12]}, "
                    f"method {old.get('method', {}).get('id')} v{old.get('method', {}).get('version')}; new "
                    f"{identity['config_hash']}, {split.sha256[:12]}, {spec.id} v{spec.version}). Use --out for a "
                    "separate run, or --force to discard the old predictions"
                )
            for sub in ("predictions", "pairs", ".scores"):
                shutil.rmtree(root / sub, ignore_errors=True)
    root.mkdir(parents=True, exist_ok=True)
    write_json(ident_path, identity)
    pred = root / "predictions"
    pred.mkdir(exist_ok=True)
    status_dir = root / "pairs"
    status_dir.mkdir(exist_ok=True)

    wanted = pairs or [p.id for p in split.pairs]
    for pid in wanted:
        split.pair(pid)  # unknown ids fail now, with the list of pairs
    statuses: dict[str, dict[str, Any]] = {}
    resumed: list[str] = []
    redone: dict[str, list[str]] = {}
    for pid in wanted:
        sp = status_dir / f"{pid}.json"
        if sp.is_file() and (pred / pid).is_dir():
            try:
                st = json.loads(sp.read_text())
            except (ValueError, UnicodeDecodeError):
                continue  # a damaged status: the pair runs again
            if st.get("status") == "ok":
                bad = changed_frames(pred / pid, st.get("frames_sha256"), split.pair(pid), split.K)
                if bad:  # frames lost or overwritten since they were written (e.g. by a concurrent run)
                    redone[pid] = bad
                    shutil.rmtree(pred / pid, ignore_errors=True)
                    continue
                statuses[pid] = st
                resumed.append(pid)
    for pid, bad in redone.items():
        print(
            f"pair {pid}: {len(bad)} frame(s) missing or changed since they were written "
            f"({', '.join(bad[:3])}{' ...' if len(bad) > 3 else ''}); running it again",
            file=sys.stderr,
        )

    frames_per_pair = {pid: len(split.pair(pid).cameras) * split.K for pid in wanted}
    total = sum(frames_per_pair.values())
    done0 = sum(frames_per_pair[p] for p in resumed)
    bar = tqdm(
        total=total,
        initial=done0,
        unit="frame",
        desc=f"{spec.id} on {split.id}",
        disable=not show_progress,
        dynamic_ncols=True,
    )
    impl: Any = impl_at_start  # the first pair's (built to check the config); None: build one per pair
    provenance = _jsonable(spec.provenance(config))  # how it ran (e.g. a program's time-out), not its science

    def manifest() -> dict[str, Any]:
        return {
            "format": "texmorph-predictions",
            "format_version": PREDICTIONS_FORMAT_VERSION,
            "split": split.id,
            "times": list(split.times),
            "track": spec.track,
            "background": list(split.background),
            "method": {
                **spec.record(),
                "inputs": inputs_used,
                "config": config_dict,
                **({"provenance": provenance} if provenance else {}),
            },
            "hardware": _hardware(),
            "seconds_per_pair": {p: s["seconds"] for p, s in statuses.items() if s.get("status") == "ok"},
        }

    todo = []
    for pid in wanted:
        if pid in statuses:
            continue
        reason = _cannot_run(spec, split.pair(pid))
        if reason:
            statuses[pid] = {"status": "skipped", "reason": reason}
            bar.update(frames_per_pair[pid])
            continue
        todo.append(pid)

    def record(pid: str, st: dict[str, Any]) -> None:
        statuses[pid] = st
        if st.get("status") == "error":
            bar.write(f"pair {pid} failed: {st['error']}")
        write_json(status_dir / f"{pid}.json", st)
        write_json(pred / "predictions.json", manifest())

    try:
        if ray is None:
            for pid in todo:
                bar.set_postfix_str(f"{pid}: prepare")
                rendered = [0]

                def tick(msg: str, rendered: list[int] = rendered) -> None:
                    rendered[0] += 1
                    bar.set_postfix_str(f"rendering {msg}", refresh=False)  # drawn by the update
                    bar.update(1)

                # a fresh implementation per pair (the first is the one built to check the config): what
                # a method computed for one pair cannot reach the next, so a pair scores the same
                # alone, after others, resumed or on a Ray worker
                def note(msg: str, pid: str = pid) -> None:
                    bar.set_postfix_str(f"{pid}: {msg}")

                st, _ = run_pair(spec, config, split, pid, root, impl, note=note, tick=tick)
                impl = None
                bar.update(frames_per_pair[pid] - rendered[0])
                record(pid, st)
        else:
            _run_on_ray(ray, spec, config, type(impl), split, todo, root, bar, frames_per_pair, record)
    finally:
        bar.close()
    write_json(pred / "predictions.json", manifest())

    ok = [p for p in wanted if statuses[p].get("status") == "ok"]
    errors = {p: statuses[p]["error"] for p in wanted if statuses[p].get("status") == "error"}
    skipped = {p: statuses[p]["reason"] for p in wanted if statuses[p].get("status") == "skipped"}
    report = validate_predictions(pred, split, pairs=ok)
    if not report.ok:
        raise SubmissionError(report)
    if digests is not None:
        from .splits import check_unchanged

        check_unchanged(split.root, digests, ok)
    costs = {
        p: PairCost(statuses[p]["seconds"], statuses[p].get("peak_memory_mb"), statuses[p].get("device", ""))
        for p in ok
    }
    sbar = tqdm(total=len(ok), unit="pair", desc="scoring", disable=not show_progress, dynamic_ncols=True)
    try:
        score = score_predictions(
            pred,
            split,
            metrics,
            pairs=wanted,
            frame_background=split.background,
            costs=costs,
            errors=errors,
            skipped=skipped,
            cache=ScoreCache(root / ".scores"),
            progress=lambda i, n, pid: _tell(sbar, i, pid),
        )
    finally:
        sbar.close()
    devices = sorted({c.device for c in costs.values() if c.device}) or ["cpu"]
    reports = {p: statuses[p]["report"] for p in ok if "report" in statuses[p]}
    doc = build_results(
        split,
        manifest(),
        score,
        predictions_sha256(pred),
        config=config_dict,
        device=", ".join(devices),
        extra={"method_reports": reports} if reports else None,
    )
    res_path = root / "results.json"
    status = write_results(res_path, doc, keep_previous=True) if write_results_file else "not written"
    from .sheets import write_animations, write_sheets

    sheets = write_sheets(pred, split, ok, root / "sheets")
    write_animations(pred, split, ok, root / "sheets")  # <pair>.webp / .mp4 beside each contact sheet
    return EvalOutcome(doc, res_path, sheets, score.failed, resumed, status)


def run_pair(
    spec: MethodSpec,
    config: Any,
    split: Split,
    pid: str,
    root: Path,
    impl: Any = None,
    note: Callable[[str], None] = lambda msg: None,
    tick: Callable[[str], None] = lambda msg: None,
) -> tuple[dict[str, Any], Any]:
    """Prepare ``spec`` on one pair and render its frames into ``root/predictions/<pid>``
    (atomically); returns the pair's status (ok: seconds, peak memory, device, the frames'
    sha256; error: the message and traceback) and the implementation, for reuse. Exceptions
    of the method are the status, not raised; an interrupt is raised."""
    pair = split.pair(pid)
    t0 = time.perf_counter()
    pred = root / "predictions"
    stage = root / "inputs" / pid
    try:
        with PeakMemory() as mem:
            if impl is None:
                impl = spec.build(config)
            note("copying its inputs")
            inputs = MethodInputs.for_pair(spec, pair, split.resolution, split.background, split.times, stage=stage)
            work = root / "work" / pid
            work.mkdir(parents=True, exist_ok=True)
            impl.prepare(inputs, work, lambda d, n, msg: note(msg))
            render_pair(impl, spec, split, pid, pred / pid, tick)
        st = {
            "status": "ok",
            "seconds": time.perf_counter() - t0,
            "peak_memory_mb": mem.peak_mb,
            "device": _device_of(impl),
            "frames_sha256": _frame_hashes(pred / pid),
        }
        if callable(getattr(impl, "summary", None)):
            st["report"] = _jsonable(impl.summary())
    except (KeyboardInterrupt, SystemExit):
        raise
    except Exception as e:
        st = {
            "status": "error",
            "error": f"{type(e).__name__}: {e}",
            "traceback": traceback.format_exc(limit=12),
            "seconds": time.perf_counter() - t0,
        }
    finally:
        shutil.rmtree(stage, ignore_errors=True)
    return st, impl


# --- Ray (texmorph.executor) -------------------------------------------------------------


def _pair_task(
    spec: MethodSpec, config: Any, split_root: str, pid: str, root: str, threads: int, *after: Any
) -> dict[str, Any]:
    """A pair on a Ray worker (``after``: the object tasks it waits for). Its status is
    returned to the driver, which writes it."""
    from .executor import set_task_threads

    set_task_threads(threads)
    st, _ = run_pair(spec, config, Split.load(Path(split_root)), pid, Path(root))
    st["worker"] = f"{os.uname().nodename}:{os.getpid()}"
    return st


def _object_task(
    spec: MethodSpec, config: Any, capture_root: str, background: tuple[float, float, float], threads: int
) -> dict[str, Any]:
    """One object's ``prepare_object`` on a Ray worker; a failure is returned, not raised (the
    pairs that use the object still run, and fail with the method's own error and traceback)."""
    from .executor import set_task_threads
    from .types import Capture

    import tempfile

    from .method import stage_capture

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


def _capture_key(capture: Any) -> str:
    """Content identity of a capture (its transforms and images): an object used by several
    pairs sits in a folder per pair, and is prepared once."""
    from .hashing import capture_sha256

    return capture_sha256(capture)


def _run_on_ray(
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
    from .executor import TaskLost, use_ray
    from .splits import data_dir

    if not todo:
        return
    root = root.resolve()
    resources = options.resources or spec.resources
    opts = resources.ray_options()
    threads = resources.threads
    with use_ray(options, data_dir()) as cluster:
        cluster.check_fits(opts, f"method {spec.id!r} (resources {resources.to_json()})")
        objects: dict[str, Any] = {}  # capture content key -> its prepare_object task
        names: dict[str, str] = {}
        after: dict[str, list[Any]] = {pid: [] for pid in todo}
        if callable(getattr(impl_cls, "prepare_object", None)):
            for pid in todo:
                pair = split.pair(pid)
                for role in _object_roles(spec):
                    cap = getattr(pair, role)
                    key = _capture_key(cap)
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
        counted = {pid: 0 for pid in todo}
        obj_left = dict(objects)
        pred = root / "predictions"
        try:
            while running:
                for ref in cluster.wait(list(obj_left.values()), timeout=0):
                    key = next(k for k, r in obj_left.items() if r == ref)
                    del obj_left[key]
                    try:
                        res = cluster.result(ref)
                    except Exception as e:  # noqa: BLE001 - the pairs that need it report it
                        res = {"error": f"{type(e).__name__}: {e}"}
                    if res.get("error"):
                        bar.write(f"preparing {names[key]} failed: {res['error']} (its pairs will say more)")
                for ref in cluster.wait(list(running), timeout=0.5):
                    pid = running.pop(ref)
                    try:
                        st = cluster.result(ref)
                    except TaskLost as e:
                        st = {"status": "error", "error": f"TaskLost: {e}", "traceback": "", "seconds": 0.0}
                    except Exception as e:  # noqa: BLE001 - e.g. an object task it waited for was lost
                        st = {"status": "error", "error": f"{type(e).__name__}: {e}", "traceback": "", "seconds": 0.0}
                    bar.update(frames_per_pair[pid] - counted[pid])
                    counted[pid] = frames_per_pair[pid]
                    record(pid, st)
                lost = cluster.placement_lost(opts) if running else ""
                if lost and not cluster.wait(list(running), timeout=0):  # none came back meanwhile
                    cluster.cancel([*running, *obj_left.values()])
                    for pid in running.values():
                        bar.update(frames_per_pair[pid] - counted[pid])
                        counted[pid] = frames_per_pair[pid]
                        record(pid, {"status": "error", "error": f"TaskLost: {lost}", "traceback": "", "seconds": 0.0})
                    running.clear()
                    obj_left.clear()
                for pid in running.values():  # frames of running pairs, as their partial folders show them
                    n = min(frames_per_pair[pid], sum(1 for _ in (pred / f".{pid}.partial").glob("*/*.png")))
                    if n > counted[pid]:
                        bar.update(n - counted[pid])
                        counted[pid] = n
                bar.set_postfix_str(
                    f"ray: {len(running)} pair(s) left" + (f", {len(obj_left)} object(s) preparing" if obj_left else "")
                )
        except BaseException:
            cluster.cancel([*running, *obj_left.values()])
            raise


def _jsonable(x: Any) -> Any:
    """A method's report as plain JSON (numpy scalars and tuples converted; NaN and inf as None)."""
    return json.loads(
        json.dumps(x, default=lambda o: o.item() if hasattr(o, "item") else str(o)), parse_constant=lambda c: None
    )


def _hardware() -> str:
    import platform

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{os.cpu_count()}x {cpu}"
