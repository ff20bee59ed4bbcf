"""Camera layouts around a normalised object: Fibonacci sphere (inputs) and rings (eval)."""

from __future__ import annotations

import math

import numpy as np

from texmorph.errors import TexmorphError
from texmorph.types import Camera

__all__ = [
    "fibonacci_directions",
    "ring_directions",
    "cameras_from_directions",
    "min_separation_deg",
    "input_and_eval_cameras",
    "COMPANION_SUFFIX",
    "companion_view_pairs",
]

#: a ring camera ``ring-03`` has its close companion ``ring-03b`` (the 3D-consistency metric
#: matches features between the two; docs/metrics.md, "tsed")
COMPANION_SUFFIX = "b"


def fibonacci_directions(n: int, azimuth_offset_deg: float = 0.0) -> np.ndarray:
    """``n`` near-uniform unit directions ``[n, 3]`` on the sphere (z from +1 to -1)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = math.pi * (3.0 - math.sqrt(5.0)) * i + math.radians(azimuth_offset_deg)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=-1)


def ring_directions(n: int, elevation_deg: float, azimuth_offset_deg: float = 0.0) -> np.ndarray:
    """``n`` directions ``[n, 3]`` evenly spaced in azimuth at one elevation."""
    az = np.radians(azimuth_offset_deg + 360.0 * np.arange(n) / n)
    el = math.radians(elevation_deg)
    return np.stack([np.cos(az) * math.cos(el), np.sin(az) * math.cos(el), np.full(n, math.sin(el))], axis=-1)


def min_separation_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Smallest angle in degrees between any direction of ``a [N, 3]`` and any of ``b [M, 3]``."""
    an = a / np.linalg.norm(a, axis=1, keepdims=True)
    bn = b / np.linalg.norm(b, axis=1, keepdims=True)
    return float(np.degrees(np.arccos(np.clip((an @ bn.T).max(), -1.0, 1.0))))


def cameras_from_directions(
    dirs: np.ndarray, radius: float, size: tuple[int, int], fov_x_deg: float, ids: list[str] | None = None
) -> list[Camera]:
    """Cameras at ``radius * dirs`` looking at the origin, +Z up."""
    w, h = size
    return [
        Camera.look_at(
            radius * d, (0, 0, 0), (0, 0, 1), width=w, height=h, fov_x_deg=fov_x_deg, id=ids[k] if ids else ""
        )
        for k, d in enumerate(dirs)
    ]


def input_and_eval_cameras(
    n_input: int,
    n_eval: int,
    size: tuple[int, int],
    radius: float = 2.7,
    fov_x_deg: float = 45.0,
    eval_elevation_deg: float = 20.0,
    min_sep_deg: float = 5.0,
    companion_deg: float = 0.0,
) -> tuple[list[Camera], list[Camera]]:
    """Input views on a Fibonacci sphere and eval views (``ring-00`` ...) on a ring.

    The ring is offset by half a step in azimuth and the sphere is rotated (searching whole
    degrees) to maximise the smallest angle between any ring and any input view, so an
    evaluation camera is never among the input views; raises if that angle (companions
    included) is below ``min_sep_deg``.

    ``companion_deg > 0`` adds, after the ring, one companion per ring camera ``companion_deg``
    further in azimuth at the same elevation (``ring-00b`` ...): close view pairs for the
    3D-consistency metric. The companions change neither the input views nor the ring, so
    their renders (and fits of the input views) stay those of a split without companions.
    """
    ring = ring_directions(n_eval, eval_elevation_deg, 180.0 / max(n_eval, 1))
    best = max(range(0, 360), key=lambda off: (min_separation_deg(fibonacci_directions(n_input, off), ring), -off))
    fib = fibonacci_directions(n_input, best)
    ids = [f"ring-{k:02d}" for k in range(n_eval)]
    if companion_deg > 0:
        ring = np.concatenate(
            [ring, ring_directions(n_eval, eval_elevation_deg, 180.0 / max(n_eval, 1) + companion_deg)]
        )
        ids += [f"{i}{COMPANION_SUFFIX}" for i in ids]
    sep = min_separation_deg(fib, ring)
    if sep < min_sep_deg:
        raise TexmorphError(f"eval cameras are only {sep:.1f} deg from an input view (need >= {min_sep_deg})")
    inputs = cameras_from_directions(fib, radius, size, fov_x_deg)
    evals = cameras_from_directions(ring, radius, size, fov_x_deg, ids)
    return inputs, evals


def companion_view_pairs(camera_ids: list[str] | tuple[str, ...]) -> list[tuple[str, str]]:
    """``[(ring-00, ring-00b), ...]``: each camera with its companion, where it has one."""
    have = set(camera_ids)
    return [(c, c + COMPANION_SUFFIX) for c in camera_ids if c + COMPANION_SUFFIX in have]
