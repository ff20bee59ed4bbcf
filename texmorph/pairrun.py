"""One pair of `texmorph eval`: its method prepared on the pair's inputs, every frame rendered and checked,
its status (seconds, peak memory, device, the frames' sha256, or the error). The same code runs in the
``texmorph`` process and in a Ray task (:mod:`texmorph.raypairs`).

A pair's frames are rendered into a hidden folder and renamed into place when complete,
so an interrupted run never leaves a pair that looks finished but is not.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .errors import TexmorphError
from .imageio import write_rgba
from .method import MethodInputs, MethodSpec
from .runfolder import frame_hashes
from .types import Camera, Pair, Split
from .validate import frame_name

__all__ = ["run_pair", "render_pair", "check_frame", "cannot_run", "PeakMemory", "jsonable"]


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
        _write_extras(impl, spec, split, partial)
        if dest.exists():
            shutil.rmtree(dest)
        os.replace(partial, dest)
    except BaseException:
        shutil.rmtree(partial, ignore_errors=True)
        raise


def _write_extras(impl: Any, spec: MethodSpec, split: Split, partial: Path) -> None:
    """The outputs beside the frames that the spec declares and the implementation writes: geometry,
    Gaussians (reduced for viewers), correspondence."""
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


def cannot_run(spec: MethodSpec, pair: Pair) -> str:
    """Why ``spec`` cannot run on ``pair`` at all (not a failure: the pair is skipped), or ''."""
    if "endpoints" in spec.inputs:
        missing = [c for c in pair.cameras if c not in pair.gt_source or c not in pair.gt_target]
        if missing:
            return (
                f"image-pair methods need both endpoint images at every evaluation camera; pair {pair.id!r} "
                f"({pair.kind}) has them at none of {missing[:3]}{'...' if len(missing) > 3 else ''}"
            )
    return ""


def _device_of(impl: Any) -> str:
    dev = getattr(impl, "device", None)
    if dev:
        return str(dev)
    torch = sys.modules.get("torch")
    if torch is not None and torch.cuda.is_available():
        return f"cuda:{torch.cuda.get_device_name(0)}"
    return "cpu"


def jsonable(x: Any) -> Any:
    """A method's report as plain JSON (numpy scalars and tuples converted; NaN and inf as None)."""
    return json.loads(
        json.dumps(x, default=lambda o: o.item() if hasattr(o, "item") else str(o)), parse_constant=lambda c: None
    )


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
            "frames_sha256": frame_hashes(pred / pid),
        }
        if callable(getattr(impl, "summary", None)):
            st["report"] = jsonable(impl.summary())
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
