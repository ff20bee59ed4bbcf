"""Image-pair baselines: they see only the two ground-truth endpoint images of each view.

They are reference points for every table, not morphs: a cross-fade shows how far a
purely 2D blend gets on each metric (and why ghosting exists), a cut shows what no
transition at all scores.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from texmorph import Camera, MethodInputs, MethodSpec, TexmorphError
from texmorph.imageio import read_rgba
from texmorph.srgb import linear_to_srgb, srgb_to_linear


def premultiplied_blend(a: np.ndarray, b: np.ndarray, t: float, space: str = "srgb") -> np.ndarray:
    """``(1 - t) * A + t * B`` on premultiplied colour, then back to straight alpha.

    ``a``, ``b``: [H, W, 4] straight-alpha sRGB in [0, 1]. With ``space="linear"`` the
    colours are blended in linear light and re-encoded as sRGB.
    """
    ca, cb = a[..., :3].astype(np.float64), b[..., :3].astype(np.float64)
    if space == "linear":
        ca, cb = srgb_to_linear(ca), srgb_to_linear(cb)
    aa, ab = a[..., 3:4].astype(np.float64), b[..., 3:4].astype(np.float64)
    alpha = (1 - t) * aa + t * ab
    prem = (1 - t) * aa * ca + t * ab * cb
    rgb = np.divide(prem, alpha, out=np.zeros_like(prem), where=alpha > 0)
    if space == "linear":
        rgb = linear_to_srgb(rgb)
    return np.concatenate([np.clip(rgb, 0, 1), alpha], axis=-1)


class _EndpointMethod:
    """Loads the two endpoint images of each evaluation camera in ``prepare``."""

    def __init__(self, spec: MethodSpec, config: Any):
        self.spec, self.config = spec, config
        self._ends: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self._inputs: MethodInputs | None = None

    def prepare(self, inputs: MethodInputs, workdir: Path, progress: Any) -> None:
        if not inputs.endpoints:
            raise TexmorphError(f"method {self.spec.id!r} needs the endpoint images (image-pair track)")
        # float64, so that blending and the final rounding to 8 bits happen at full precision
        self._ends = {
            cid: (read_rgba(pa, dtype=np.float64), read_rgba(pb, dtype=np.float64))
            for cid, (pa, pb) in inputs.endpoints.items()
        }
        self._inputs = inputs

    def endpoints(self, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
        cid = self._inputs.camera_id(camera) if self._inputs is not None else ""
        if cid not in self._ends:
            raise TexmorphError(
                f"method {self.spec.id!r} is image-pair: it can only render at the evaluation cameras "
                f"{sorted(self._ends)}, got camera {camera.id or '(no id)'!r}"
            )
        return self._ends[cid]


class CrossFade(_EndpointMethod):
    def __init__(self, spec: MethodSpec, config: Any):
        super().__init__(spec, config)
        if config.space not in ("srgb", "linear"):
            raise TexmorphError(f"crossfade: space must be 'srgb' or 'linear', got {config.space!r}")

    def render(self, camera: Camera, t: float) -> np.ndarray:
        a, b = self.endpoints(camera)
        return premultiplied_blend(a, b, t, self.config.space)


class Cut(_EndpointMethod):
    def render(self, camera: Camera, t: float) -> np.ndarray:
        a, b = self.endpoints(camera)
        return (a if t < self.config.switch else b).copy()


def _flow_picture(img: np.ndarray, shape_weight: float, upscale: int) -> np.ndarray:
    """The 8-bit picture the flow is computed on: grey of the object composited over white,
    mixed with the distance transform of its silhouette (so that silhouettes align even where
    the two textures share nothing), upscaled by ``upscale``. ``img``: [H, W, 4]."""
    import cv2

    a = img[..., 3]
    grey = (img[..., :3] @ np.array([0.299, 0.587, 0.114])) * a + (1.0 - a)
    mask = (a > 0.5).astype(np.uint8)
    dist = cv2.distanceTransform(mask, cv2.DIST_L2, 5)
    dist = dist / max(float(dist.max()), 1.0)  # 0 outside and on the border, 1 deepest inside
    pic = (1.0 - shape_weight) * grey + shape_weight * (1.0 - dist)
    pic = np.clip(np.rint(pic * 255.0), 0, 255).astype(np.uint8)
    if upscale > 1:
        pic = cv2.resize(pic, None, fx=upscale, fy=upscale, interpolation=cv2.INTER_CUBIC)
    return pic


def dense_flow(
    src: np.ndarray, dst: np.ndarray, method: str = "dis", preset: str = "medium", upscale: int = 1
) -> np.ndarray:
    """Flow ``[H, W, 2]`` (x, y) in pixels of the 8-bit pictures ``src``, ``dst`` (upscaled by
    ``upscale``), brought back to the original pixel grid: ``src(p) ~ dst(p + flow(p))``."""
    import cv2

    if method == "dis":
        presets = {
            "ultrafast": cv2.DISOPTICAL_FLOW_PRESET_ULTRAFAST,
            "fast": cv2.DISOPTICAL_FLOW_PRESET_FAST,
            "medium": cv2.DISOPTICAL_FLOW_PRESET_MEDIUM,
        }
        flow = cv2.DISOpticalFlow_create(presets[preset]).calc(src, dst, None)
    else:
        flow = cv2.calcOpticalFlowFarneback(
            src, dst, None, pyr_scale=0.5, levels=5, winsize=21, iterations=5, poly_n=7, poly_sigma=1.5, flags=0
        )
    if upscale > 1:
        H, W = src.shape[0] // upscale, src.shape[1] // upscale
        flow = cv2.resize(flow, (W, H), interpolation=cv2.INTER_AREA) / upscale
    return flow.astype(np.float32)


def _warp(img: np.ndarray, flow: np.ndarray) -> np.ndarray:
    """Backward warp of premultiplied ``img [H, W, 4]``: ``out(p) = img(p + flow(p))``, transparent outside."""
    import cv2

    H, W = img.shape[:2]
    xs, ys = np.meshgrid(np.arange(W, dtype=np.float32), np.arange(H, dtype=np.float32))
    return cv2.remap(
        img.astype(np.float32),
        xs + flow[..., 0],
        ys + flow[..., 1],
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=0,
    )


class FlowMorph(_EndpointMethod):
    """Classical 2D morph of each view's endpoint pair (docs/methods.md, "flow-morph").

    With F01 the flow from A to B and F10 from B to A (both alpha-aware, :func:`_flow_picture`),
    the flows from the frame at t back to each end follow the linear-motion approximation of
    Super SloMo (Jiang et al. 2018):

        F_t0 = -(1 - t) t F01 + t^2 F10,        F_t1 = (1 - t)^2 F01 - t (1 - t) F10

    and the frame is ``(1 - t) warp(A, F_t0) + t warp(B, F_t1)`` on premultiplied colour,
    back to straight alpha. At t = 0 and t = 1 it returns the endpoint images themselves.
    """

    def __init__(self, spec: MethodSpec, config: Any):
        super().__init__(spec, config)
        if config.flow not in ("dis", "farneback"):
            raise TexmorphError(f"flow-morph: flow must be 'dis' or 'farneback', got {config.flow!r}")
        if config.preset not in ("ultrafast", "fast", "medium"):
            raise TexmorphError(f"flow-morph: preset must be 'ultrafast', 'fast' or 'medium', got {config.preset!r}")
        if not 0.0 <= config.shape_weight <= 1.0:
            raise TexmorphError(f"flow-morph: shape_weight must be in [0, 1], got {config.shape_weight}")
        if int(config.upscale) != config.upscale or config.upscale < 1:
            raise TexmorphError(f"flow-morph: upscale must be a positive integer, got {config.upscale}")
        self._flows: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def prepare(self, inputs: MethodInputs, workdir: Path, progress: Any) -> None:
        super().prepare(inputs, workdir, progress)
        self._flows = {}  # by camera id: a camera id of the next pair is another view of other objects

    def _flows_of(self, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
        key = camera.id
        if key not in self._flows:
            a, b = self.endpoints(camera)
            c = self.config
            pa, pb = (_flow_picture(x, c.shape_weight, int(c.upscale)) for x in (a, b))
            self._flows[key] = (
                dense_flow(pa, pb, c.flow, c.preset, int(c.upscale)),
                dense_flow(pb, pa, c.flow, c.preset, int(c.upscale)),
            )
        return self._flows[key]

    def render(self, camera: Camera, t: float) -> np.ndarray:
        a, b = self.endpoints(camera)
        if t <= 0.0:
            return a.copy()
        if t >= 1.0:
            return b.copy()
        f01, f10 = self._flows_of(camera)
        ft0 = -(1.0 - t) * t * f01 + t * t * f10
        ft1 = (1.0 - t) ** 2 * f01 - t * (1.0 - t) * f10
        pa = np.concatenate([a[..., :3] * a[..., 3:], a[..., 3:]], -1)
        pb = np.concatenate([b[..., :3] * b[..., 3:], b[..., 3:]], -1)
        prem = (1.0 - t) * _warp(pa, ft0).astype(np.float64) + t * _warp(pb, ft1).astype(np.float64)
        alpha = prem[..., 3:4]
        rgb = np.divide(prem[..., :3], alpha, out=np.zeros_like(prem[..., :3]), where=alpha > 1e-8)
        return np.concatenate([np.clip(rgb, 0, 1), np.clip(alpha, 0, 1)], axis=-1)
