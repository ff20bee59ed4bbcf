"""Synthetic views for the metric tests: textured discs, clean morphs, cuts, cross-fades.

All images are straight-alpha sRGB RGBA float32 ``[H, W, 4]`` in [0, 1]; sequences are
``[K, H, W, 4]``. Nothing here imitates a metric: these only build inputs.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from texmorph.imageio import read_rgba, write_rgba
from texmorph.metric import ViewData


def times(K: int) -> tuple[float, ...]:
    """t_k = k / (K - 1)."""
    return tuple(k / (K - 1) for k in range(K))


def view(frames: np.ndarray, ga: np.ndarray, gb: np.ndarray, bg: float = 1.0) -> ViewData:
    """A ViewData of ``frames`` ``[K, H, W, 4]`` with endpoints ``ga``, ``gb`` ``[H, W, 4]``."""
    frames = np.asarray(frames, dtype=np.float32)
    return ViewData(frames, ga, gb, times(frames.shape[0]), background=(bg, bg, bg))


def flat(size: int, rgb: tuple[float, float, float], alpha: float = 1.0) -> np.ndarray:
    """A constant image ``[size, size, 4]``."""
    img = np.empty((size, size, 4), dtype=np.float32)
    img[..., :3] = rgb
    img[..., 3] = alpha
    return img


def grey_of_lightness(L: float) -> float:
    """The sRGB grey level whose CIE L* is ``L`` (L > 8): Y = ((L + 16) / 116)^3, then sRGB encoding."""
    Y = ((L + 16) / 116) ** 3
    return 1.055 * Y ** (1 / 2.4) - 0.055


def patch(size: int, rgb: tuple[float, float, float], lo: int, hi: int) -> np.ndarray:
    """A transparent ``[size, size, 4]`` image with an opaque square ``[lo:hi, lo:hi]`` of colour ``rgb``."""
    img = np.zeros((size, size, 4), dtype=np.float32)
    img[lo:hi, lo:hi, :3] = rgb
    img[lo:hi, lo:hi, 3] = 1.0
    return img


def disc(
    size: int,
    cx: float,
    cy: float,
    radius: float,
    phase: float = 0.0,
    tint: tuple[float, float, float] = (0.8, 0.4, 0.2),
) -> np.ndarray:
    """A textured disc, anti-aliased over about one pixel, on a transparent ``[size, size, 4]`` image.

    The texture is a smooth sinusoidal pattern attached to the disc (it moves with the centre).
    """
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float64) + 0.5
    r = np.hypot(xx - cx, yy - cy)
    alpha = np.clip(radius - r + 0.5, 0.0, 1.0)
    u, v = (xx - cx) / radius, (yy - cy) / radius
    pattern = 0.5 + 0.35 * np.sin(6.0 * u + phase) * np.cos(5.0 * v - phase)
    rgb = np.clip(
        np.stack(
            [tint[0] * pattern + 0.1, tint[1] * (1.2 - pattern) + 0.1, tint[2] + 0.5 * pattern * (1 - tint[2])], axis=-1
        ),
        0.0,
        1.0,
    )
    return np.concatenate([rgb, alpha[..., None]], axis=-1).astype(np.float32)


def morph_endpoints(size: int) -> tuple[dict, dict]:
    """Parameters of the two endpoint discs of :func:`clean_morph`."""
    a = dict(cx=0.35 * size, cy=0.45 * size, radius=0.22 * size, phase=0.0, tint=(0.85, 0.35, 0.15))
    b = dict(cx=0.62 * size, cy=0.55 * size, radius=0.3 * size, phase=1.5, tint=(0.2, 0.5, 0.9))
    return a, b


def clean_morph(size: int = 64, K: int = 11) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A solid, well-behaved morph: a disc whose position, size and texture interpolate linearly.

    Returns ``(frames [K, H, W, 4], ga, gb)`` with ``frames[0] == ga`` and ``frames[-1] == gb``.
    """
    a, b = morph_endpoints(size)
    frames = []
    for t in times(K):
        p = {key: (1 - t) * a[key] + t * b[key] for key in ("cx", "cy", "radius", "phase")}
        tint = tuple((1 - t) * x + t * y for x, y in zip(a["tint"], b["tint"]))
        frames.append(disc(size, tint=tint, **p))
    frames = np.stack(frames)
    return frames, frames[0].copy(), frames[-1].copy()


def crossfade(ga: np.ndarray, gb: np.ndarray, K: int) -> np.ndarray:
    """The 2D cross-fade of premultiplied RGBA: its composite is (1 - t) comp(GA) + t comp(GB)."""
    out = []
    for t in times(K):
        alpha = (1 - t) * ga[..., 3:] + t * gb[..., 3:]
        prem = (1 - t) * ga[..., :3] * ga[..., 3:] + t * gb[..., :3] * gb[..., 3:]
        rgb = np.divide(prem, alpha, out=np.zeros_like(prem), where=alpha > 0)
        out.append(np.concatenate([rgb, alpha], axis=-1))
    return np.stack(out).astype(np.float32)


def cut(ga: np.ndarray, gb: np.ndarray, K: int) -> np.ndarray:
    """The cut: F[k] = GA for t_k < 0.5, GB from t_k = 0.5 on."""
    return np.stack([ga if t < 0.5 else gb for t in times(K)]).astype(np.float32)


def png_roundtrip(img: np.ndarray, folder: Path, name: str) -> np.ndarray:
    """Save ``img`` (``[H, W, 4]`` or ``[K, H, W, 4]``) as 8-bit PNG(s) and read it back."""
    img = np.asarray(img)
    if img.ndim == 4:
        return np.stack([png_roundtrip(f, folder, f"{name}_{k:02d}") for k, f in enumerate(img)])
    path = Path(folder) / f"{name}.png"
    write_rgba(path, img)
    return read_rgba(path)


def view_pair_data(frames: np.ndarray):
    """A PairData of two views showing the same ``frames`` from two cameras 10 degrees apart on a
    ring (a close view pair, as the splits' ``ring-00`` / ``ring-00b``), for pair-scope metrics."""
    from texmorph.metric import PairData
    from texmorph.types import Camera

    frames = np.asarray(frames, dtype=np.float32)
    K, H, W, _ = frames.shape
    cams = {
        c: Camera.look_at(
            [2.7 * np.cos(np.radians(az)), 2.7 * np.sin(np.radians(az)), 1.0],
            (0, 0, 0),
            (0, 0, 1),
            width=W,
            height=H,
            fov_x_deg=45.0,
            id=c,
        )
        for c, az in (("a", 0.0), ("b", 10.0))
    }
    views = [ViewData(frames, None, None, times(K), camera_id=c) for c in cams]
    return PairData("p", views, times=times(K), cameras=cams, view_pairs=(("a", "b"),))
