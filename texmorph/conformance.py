"""`texmorph test-method ID`: a checklist any method (built-in or third-party) should pass.

Runs the method on one pair of a split and checks what the runner and the scorer rely
on: the spec loads, the implementation builds and prepares, frames have the right shape
and range at every evaluation camera and at times between the grid, rendering is
deterministic, multiview methods render at cameras they were never asked about, the
endpoints are reproduced (a method below 20 dB endpoint PSNR is flagged in tables), and a
pair's frames do not depend on which pair the implementation (or the process) prepared
before it: the same implementation prepared on another pair first must give the same bits.
"""

from __future__ import annotations

import math
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .imageio import read_rgba
from .method import MethodInputs, MethodSpec
from .pairrun import check_frame
from .types import Camera, Split

__all__ = ["check_method", "Check"]


@dataclass
class Check:
    name: str
    status: str  # "pass" | "warn" | "fail"
    detail: str = ""


def _psnr(x: np.ndarray, y: np.ndarray, bg: tuple[float, float, float]) -> float:
    from .imageops import over_background, psnr

    return psnr(over_background(x, bg), over_background(y, bg))


def _orbit(camera: Camera, degrees: float) -> Camera:
    """The same camera rotated about the world Z axis (a view nobody asked for)."""
    a = math.radians(degrees)
    rot = np.eye(4)
    rot[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    return Camera(camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy, rot @ camera.c2w)


def check_method(
    spec: MethodSpec,
    split: Split,
    pair_id: str | None = None,
    report: Callable[[Check], None] | None = None,
    overrides: dict[str, str] | None = None,
    order_check: bool = True,
) -> list[Check]:
    """Run the checklist of the module docstring on one pair (``pair_id``, else the first);
    ``order_check`` adds the check that costs two more ``prepare`` calls (another pair, then
    this one again on the same implementation)."""
    checks: list[Check] = []

    def add(name: str, ok: bool | None, detail: str = "", warn: bool = False) -> bool:
        status = "pass" if ok else ("warn" if warn else "fail")
        c = Check(name, status, detail)
        checks.append(c)
        if report:
            report(c)
        return bool(ok)

    what = "the default config" if not overrides else f"its config with {overrides}"
    try:
        config = spec.make_config(overrides)
        impl = spec.build(config)
    except Exception as e:
        add(f"spec builds its implementation with {what}", False, f"{type(e).__name__}: {e}")
        return checks
    add(f"spec builds its implementation with {what}", True, spec.implementation)
    pair = split.pair(pair_id) if pair_id else split.pairs[0]
    times = sorted({0.0, 0.37, 0.5, 1.0})
    t0 = time.perf_counter()
    # the workdir lives until the frames are checked: a method may keep what it computed there
    with tempfile.TemporaryDirectory() as work, tempfile.TemporaryDirectory() as stage:
        inputs = MethodInputs.for_pair(
            spec, pair, split.resolution, split.background, tuple(times), stage=Path(stage) / "inputs"
        )
        try:
            impl.prepare(inputs, Path(work), lambda *a: None)
        except Exception as e:
            add(f"prepare on pair {pair.id}", False, f"{type(e).__name__}: {e}")
            return checks
        add(f"prepare on pair {pair.id}", True, f"{time.perf_counter() - t0:.1f} s")
        frames: dict[tuple[str, float], np.ndarray] = {}
        _check_rendering(checks, add, spec, impl, pair, split, times, frames)
    others = [p for p in split.pairs if p.id != pair.id and not _needs_missing_endpoints(spec, p)]
    if order_check and frames and others and all(c.status != "fail" for c in checks):
        _check_order(add, spec, config, pair, others[0], split, times, frames)
    return checks


def _needs_missing_endpoints(spec: MethodSpec, pair: Any) -> bool:
    return "endpoints" in spec.inputs and any(c not in pair.gt_source or c not in pair.gt_target for c in pair.cameras)


def _check_order(
    add: Callable[..., bool],
    spec: MethodSpec,
    config: Any,
    pair: Any,
    other: Any,
    split: Split,
    times: list[float],
    frames: dict[tuple[str, float], np.ndarray],
) -> None:
    """One implementation prepared on ``other``, rendered there, then prepared on ``pair``:
    its frames of ``pair`` must be the bits of a fresh one's (what the method kept from the
    other pair, in the instance or in the process, must not change a pair's scores)."""
    name = "a pair's frames do not depend on the pair prepared before it (same implementation)"
    try:
        impl = spec.build(config)
        with tempfile.TemporaryDirectory() as work, tempfile.TemporaryDirectory() as stage:
            impl.prepare(
                MethodInputs.for_pair(
                    spec, other, split.resolution, split.background, tuple(times), stage=Path(stage) / "other"
                ),
                Path(work) / "other",
                lambda *a: None,
            )
            for cam in other.cameras.values():
                impl.render(cam, 0.5)
            impl.prepare(
                MethodInputs.for_pair(
                    spec, pair, split.resolution, split.background, tuple(times), stage=Path(stage) / "pair"
                ),
                Path(work) / "pair",
                lambda *a: None,
            )
            diff = {}
            for (cid, t), want in frames.items():
                got = check_frame(impl.render(pair.cameras[cid], t), pair.cameras[cid], spec.id, t)
                if not np.array_equal(got, want):
                    diff[cid, t] = float(np.abs(got - want).max())
    except Exception as e:
        add(name, False, f"{type(e).__name__}: {e}")
        return
    worst = max(diff.items(), key=lambda kv: kv[1]) if diff else None
    add(
        name,
        not diff,
        f"after pair {other.id}: "
        + (
            f"{len(diff)} of {len(frames)} frames differ (largest: camera {worst[0][0]}, t = {worst[0][1]:g}, "
            f"max difference {worst[1]:.3g}); reset what prepare computes for a pair, per pair"
            if worst
            else f"{len(frames)} frames identical"
        ),
    )


def _check_rendering(
    checks: list[Check],
    add: Callable[..., bool],
    spec: MethodSpec,
    impl: Any,
    pair: Any,
    split: Split,
    times: list[float],
    frames: dict[tuple[str, float], np.ndarray],
) -> list[Check]:
    """The checks of a prepared method's frames (``check_method`` after ``prepare``); the
    frames at the evaluation cameras go into ``frames``."""
    try:
        for cid, cam in pair.cameras.items():
            for t in times:
                frames[cid, t] = check_frame(impl.render(cam, t), cam, spec.id, t)
        add(
            "frames are [H, W, 4] in [0, 1] at every evaluation camera, also between grid times",
            True,
            f"{len(frames)} frames, t in {times}",
        )
    except Exception as e:
        add(
            "frames are [H, W, 4] in [0, 1] at every evaluation camera, also between grid times",
            False,
            f"{type(e).__name__}: {e}",
        )
        frames.clear()
        return checks

    cid, cam = next(iter(pair.cameras.items()))
    again = check_frame(impl.render(cam, 0.37), cam, spec.id, 0.37)
    add(
        "rendering is deterministic (same camera and t give the same frame)",
        bool(np.array_equal(again, frames[cid, 0.37])),
        f"max difference {float(np.abs(again - frames[cid, 0.37]).max()):.3g}",
    )

    if spec.track == "multiview":
        try:
            other = _orbit(cam, 17.0)
            check_frame(impl.render(other, 0.5), other, spec.id, 0.5)
            add("renders at a camera that is not an evaluation camera (multiview)", True)
        except Exception as e:
            add("renders at a camera that is not an evaluation camera (multiview)", False, f"{type(e).__name__}: {e}")

    mid = [frames[c, 0.5] for c in pair.cameras]
    nonempty = any(float(f[..., 3].max()) > 0 for f in mid)
    add(
        "the middle frame is not empty",
        nonempty,
        "" if nonempty else "all middle frames are entirely transparent",
        warn=True,
    )

    psnrs = []
    for c in pair.cameras:
        if c in pair.gt_source:
            psnrs.append(_psnr(frames[c, 0.0], read_rgba(pair.gt_source[c]), split.background))
        if c in pair.gt_target:
            psnrs.append(_psnr(frames[c, 1.0], read_rgba(pair.gt_target[c]), split.background))
    mean = float(np.mean(psnrs)) if psnrs else float("nan")
    add(
        "endpoints reproduce A at t = 0 and B at t = 1 (PSNR >= 20 dB, else flagged in tables)",
        mean >= 20,
        f"mean endpoint PSNR {mean:.1f} dB",
        warn=True,
    )
    return checks
