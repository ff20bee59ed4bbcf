"""Cameras, undistortion to a shared pinhole, and the object-centred normalisation."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Sequence

import numpy as np

from texmorph.errors import TexmorphError
from texmorph.types import Camera

from .model import Reconstruction, View

__all__ = [
    "Similarity",
    "texmorph_camera",
    "shared_pinhole",
    "undistort_points",
    "Undistorter",
    "project_views",
    "object_point_mask",
    "normalisation",
    "convergence_point",
]


@dataclass(frozen=True, eq=False)
class Similarity:
    """``x -> scale * R @ (x - centre)``: COLMAP's world frame to the normalised frame."""

    scale: float
    R: np.ndarray  # [3, 3] rotation (rows: the new x, y, z axes in the old frame)
    centre: np.ndarray  # [3] old-frame point that becomes the origin

    def points(self, x: np.ndarray) -> np.ndarray:
        return self.scale * (np.asarray(x, dtype=np.float64) - self.centre) @ self.R.T

    def c2w(self, c2w: np.ndarray) -> np.ndarray:
        """A camera-to-world matrix (either convention) moved into the new frame."""
        out = np.eye(4)
        out[:3, :3] = self.R @ c2w[:3, :3]
        out[:3, 3] = self.points(c2w[:3, 3][None])[0]
        return out

    def to_json(self) -> dict:
        return {"scale": float(self.scale), "rotation": self.R.tolist(), "centre": self.centre.tolist()}


IDENTITY = Similarity(1.0, np.eye(3), np.zeros(3))


def texmorph_camera(
    view: View, K: np.ndarray | None = None, size: tuple[int, int] | None = None, transform: Similarity = IDENTITY
) -> Camera:
    """The texmorph (OpenGL) camera of a view: its pose (moved by ``transform``) with the
    intrinsics ``K`` at ``size`` = (width, height); by default the view's own pinhole
    part, which ignores its lens distortion (undistort the image, or its points, with
    :class:`Undistorter` / :func:`undistort_points` to match it)."""
    K = view.K if K is None else np.asarray(K, dtype=np.float64)
    w, h = size if size is not None else (view.width, view.height)
    return Camera.from_opencv(K, transform.c2w(view.c2w_cv), w, h)


def shared_pinhole(views: Sequence[View], resolution: int) -> tuple[np.ndarray, tuple[int, int], np.ndarray]:
    """One pinhole for all views: the median focal length of their cameras, principal point
    at the image centre, then scaled so the long side is ``resolution`` (0: unscaled).

    Returns ``(K_full, (w, h), K_out)``: the target at the photos' size, the output size and
    the target at the output size (a resize from W x H to w x h scales x by w/W, y by h/H in
    the pixel-centre convention)."""
    sizes = {(v.width, v.height) for v in views}
    if len(sizes) != 1:
        raise TexmorphError(f"photos of one capture must share a size, got {sorted(sizes)}")
    ((W, H),) = sizes
    f = float(np.median([np.sqrt(v.K[0, 0] * v.K[1, 1]) for v in views]))
    K_full = np.array([[f, 0, W / 2], [0, f, H / 2], [0, 0, 1.0]])
    if resolution <= 0:
        return K_full, (W, H), K_full.copy()
    s = resolution / max(W, H)
    w, h = max(1, round(W * s)), max(1, round(H * s))
    K_out = np.diag([w / W, h / H, 1.0]) @ K_full
    return K_full, (w, h), K_out


def undistort_points(view: View, xy: np.ndarray, K_target: np.ndarray) -> np.ndarray:
    """Pixels ``[N, 2]`` of the (distorted) photo -> pixels of the pinhole ``K_target``."""
    rays = np.asarray(view.camera.cam_from_img(np.asarray(xy, dtype=np.float64).reshape(-1, 2)), dtype=np.float64)
    hom = np.concatenate([rays, np.ones((len(rays), 1))], axis=1) @ np.asarray(K_target).T
    return hom[:, :2] / hom[:, 2:]


class Undistorter:
    """Resamples photos into the shared pinhole with the COLMAP camera's own projection
    (``Camera.img_from_cam``), so every model COLMAP fits is handled exactly; one map per
    distinct camera."""

    def __init__(self, K_full: np.ndarray, size_full: tuple[int, int]) -> None:
        self.K_full = np.asarray(K_full, dtype=np.float64)
        self.W, self.H = size_full
        self._maps: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}

    def _map(self, view: View) -> tuple[np.ndarray, np.ndarray]:
        key = (view.model, view.width, view.height, tuple(np.round(view.params, 12)))
        if key not in self._maps:
            xs, ys = np.meshgrid(np.arange(self.W) + 0.5, np.arange(self.H) + 0.5)
            pix = np.stack([xs.ravel(), ys.ravel(), np.ones(xs.size)], 1)
            rays = pix @ np.linalg.inv(self.K_full).T
            src = np.asarray(view.camera.img_from_cam(rays), dtype=np.float64) - 0.5  # cv2: centre at integers
            self._maps[key] = (
                src[:, 0].reshape(self.H, self.W).astype(np.float32),
                src[:, 1].reshape(self.H, self.W).astype(np.float32),
            )
        return self._maps[key]

    def rgba(self, view: View, rgb: np.ndarray, mask: np.ndarray, out_size: tuple[int, int]) -> np.ndarray:
        """Undistorted straight-alpha RGBA float ``[h, w, 4]``: ``rgb`` uint8 ``[H, W, 3]``,
        ``mask`` bool ``[H, W]`` (alpha; 0 outside the photo), resized to ``out_size`` with
        area averaging of the premultiplied colour (no background bleeds into the edges)."""
        import cv2

        mx, my = self._map(view)
        col = cv2.remap(
            rgb.astype(np.float32) / 255.0, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0
        )
        a = cv2.remap(mask.astype(np.float32), mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        if out_size != (self.W, self.H):
            pre = cv2.resize(col * a[..., None], out_size, interpolation=cv2.INTER_AREA)
            a = cv2.resize(a, out_size, interpolation=cv2.INTER_AREA)
            col = np.where(a[..., None] > 1e-6, pre / np.maximum(a, 1e-6)[..., None], 0.0)
        a = np.where(a < 0.5 / 255, 0.0, np.clip(a, 0.0, 1.0))  # what rounds to alpha 0 in 8 bits is background
        col = np.where(a[..., None] > 0, np.clip(col, 0.0, 1.0), 0.0)
        return np.concatenate([col, a[..., None]], axis=-1)


def project_view(view: View, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(xy [P, 2] pixels, depth [P], in_frame [P] bool)`` of world ``points`` through the view's
    distorted camera (x right, y down, pixel centres at +0.5; xy is -1 behind the camera)."""
    w2c = np.linalg.inv(view.c2w_cv)
    pc = points @ w2c[:3, :3].T + w2c[:3, 3]
    front = pc[:, 2] > 1e-9
    xy = np.full((len(points), 2), -1.0)
    if front.any():
        xy[front] = np.asarray(view.camera.img_from_cam(pc[front]), dtype=np.float64)
    ok = front & (xy[:, 0] >= 0) & (xy[:, 0] < view.width) & (xy[:, 1] >= 0) & (xy[:, 1] < view.height)
    return xy, pc[:, 2], ok


def project_views(rec: Reconstruction, points: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """For each view: ``(xy [P, 2], in_frame [P] bool)`` of ``points`` through its distorted camera."""
    return [(xy, ok) for xy, _, ok in (project_view(v, points) for v in rec.views)]


def object_point_mask(
    rec: Reconstruction, masks: Mapping[str, np.ndarray], min_fraction: float, min_views: int = 3
) -> np.ndarray:
    """Bool ``[P]``: the sparse points inside the mask in at least ``min_fraction`` of the
    (at least ``min_views``) views that see them in frame. A silhouette covers every
    point of the object, occluded or not, so this is a visual-hull test."""
    P = len(rec.points)
    inside, seen = np.zeros(P), np.zeros(P)
    for v, (xy, ok) in zip(rec.views, project_views(rec, rec.points)):
        m = masks[v.name]
        ij = np.floor(xy[ok]).astype(int)
        inside[ok] += m[ij[:, 1], ij[:, 0]]
        seen[ok] += 1
    return (seen >= min_views) & (inside >= min_fraction * np.maximum(seen, 1))


def convergence_point(views: Sequence[View]) -> np.ndarray:
    """[3] the point closest (least squares) to every view's optical axis: what an orbit looks at."""
    A, b = np.zeros((3, 3)), np.zeros(3)
    for v in views:
        d = v.c2w_cv[:3, 2] / np.linalg.norm(v.c2w_cv[:3, 2])
        P = np.eye(3) - np.outer(d, d)
        A += P
        b += P @ v.centre
    return np.linalg.lstsq(A, b, rcond=None)[0]


def _up_vector(views: Sequence[View], method: str) -> np.ndarray:
    ups = np.array([-v.c2w_cv[:3, 1] for v in views])  # OpenCV: camera +Y points down the image
    mean_up = ups.mean(0)
    if np.linalg.norm(mean_up) < 1e-9:
        raise TexmorphError("the cameras' up vectors cancel out; give SfMOptions(up='orbit_plane')")
    mean_up /= np.linalg.norm(mean_up)
    if method == "cameras":
        return mean_up
    C = np.array([v.centre for v in views])
    n = np.linalg.svd(C - C.mean(0))[2][2]
    return n if n @ mean_up >= 0 else -n


def normalisation(
    rec: Reconstruction, object_points: np.ndarray, up: str, radius_percentile: float, object_radius: float
) -> Similarity:
    """The similarity that puts the object at the origin, +Z up, inside the unit sphere.

    z = the up vector (``up``: "cameras" or "orbit_plane", see SfMOptions); x = the object
    points' principal horizontal axis, signed so their third moment along it is positive
    (the longer tail points to +x); y = z cross x. Centre = the middle of the points'
    0.5-99.5 percentile box in that frame; scale puts the ``radius_percentile`` percentile
    of their distances from the centre at ``object_radius``."""
    pts = np.asarray(object_points, dtype=np.float64).reshape(-1, 3)
    if len(pts) < 10:
        raise TexmorphError(
            f"normalisation needs at least 10 object points inside the masks, got {len(pts)}; "
            "are the masks white on the object?"
        )
    z = _up_vector(rec.views, up)
    c0 = np.median(pts, 0)
    flat = (pts - c0) - np.outer((pts - c0) @ z, z)
    x = np.linalg.svd(flat, full_matrices=False)[2][0]
    x -= (x @ z) * z
    x /= np.linalg.norm(x)
    if np.mean((flat @ x) ** 3) < 0:
        x = -x
    R = np.stack([x, np.cross(z, x), z])
    q = (pts - c0) @ R.T
    lo, hi = np.percentile(q, 0.5, axis=0), np.percentile(q, 99.5, axis=0)
    centre = c0 + R.T @ (0.5 * (lo + hi))
    d = np.linalg.norm(pts - centre, axis=1)
    r = float(np.percentile(d, radius_percentile))
    if r <= 0:
        raise TexmorphError("object points all coincide; cannot normalise")
    return Similarity(object_radius / r, R, centre)
