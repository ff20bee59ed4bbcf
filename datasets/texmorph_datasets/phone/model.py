"""A sparse model of a photo folder: its records (:class:`View`, :class:`Reconstruction`), reading
an existing COLMAP model, and checking how many of the photos it registered.

pycolmap is imported inside the functions: importing texmorph_datasets stays cheap.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from texmorph.errors import TexmorphError

from .options import SfMOptions

__all__ = [
    "Reconstruction",
    "RegistrationError",
    "View",
    "from_pycolmap",
    "load_colmap_model",
    "check_registration",
    "list_images",
    "IMAGE_SUFFIXES",
]

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp", ".webp")


class RegistrationError(TexmorphError):
    """Too few photos registered; the message names them and the options to try."""


@dataclass(frozen=True, eq=False)
class View:
    """One registered photo: its COLMAP camera and its pose."""

    name: str  # file name relative to the photo folder, as COLMAP stores it
    model: str  # COLMAP camera model name, e.g. "SIMPLE_RADIAL"
    params: np.ndarray  # COLMAP camera parameters of that model
    width: int
    height: int
    c2w_cv: np.ndarray  # [4, 4] camera-to-world, OpenCV convention (COLMAP's), model units
    camera: Any = field(repr=False)  # the pycolmap.Camera (projection with distortion)

    @property
    def K(self) -> np.ndarray:
        """[3, 3] pinhole part of the camera (distortion excluded)."""
        return np.asarray(self.camera.calibration_matrix(), dtype=np.float64)

    @property
    def centre(self) -> np.ndarray:
        return self.c2w_cv[:3, 3].copy()


@dataclass(frozen=True, eq=False)
class Reconstruction:
    """A sparse reconstruction of a photo folder, in COLMAP's (arbitrary) world frame."""

    images: tuple[str, ...]  # every photo of the folder (names relative to it), sorted
    views: tuple[View, ...]  # the registered ones, sorted by name
    points: np.ndarray  # [P, 3] sparse 3D points
    colors: np.ndarray  # [P, 3] uint8 colours
    tracks: tuple[tuple[tuple[int, np.ndarray], ...], ...]  # per point: (view index, [2] pixel xy)
    stats: Mapping[str, Any]  # registration statistics (written to the capture metadata)
    model_path: Path | None = None  # where the model is stored (COLMAP binary), if anywhere

    @property
    def registered(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.views)

    @property
    def unregistered(self) -> tuple[str, ...]:
        reg = set(self.registered)
        return tuple(n for n in self.images if n not in reg)


def list_images(folder: Path) -> list[str]:
    """Photo file names in ``folder`` (not recursive), sorted."""
    folder = Path(folder)
    if not folder.is_dir():
        raise TexmorphError(f"photo folder {folder} does not exist or is not a folder")
    names = sorted(p.name for p in folder.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)
    if not names:
        raise TexmorphError(f"{folder} holds no photos (looked for {', '.join(IMAGE_SUFFIXES)})")
    return names


def from_pycolmap(rec: Any, images: Sequence[str], stats: dict[str, Any], model_path: Path | None) -> Reconstruction:
    """A pycolmap.Reconstruction as a :class:`Reconstruction` (``images``: every photo of the folder)."""
    by_name = {}
    for im in rec.images.values():
        if im.has_pose:
            by_name[im.name] = im
    names = sorted(by_name)
    views, index = [], {}
    for k, n in enumerate(names):
        im = by_name[n]
        cam = rec.cameras[im.camera_id]
        w2c = np.eye(4)
        w2c[:3, :4] = np.asarray(im.cam_from_world().matrix(), dtype=np.float64)
        views.append(
            View(
                n,
                cam.model.name,
                np.asarray(cam.params, dtype=np.float64).copy(),
                int(cam.width),
                int(cam.height),
                np.linalg.inv(w2c),
                cam,
            )
        )
        index[im.image_id] = k
    pts, cols, tracks = [], [], []
    for pid in sorted(rec.points3D):
        p = rec.points3D[pid]
        obs = []
        for el in p.track.elements:
            if el.image_id in index:
                xy = np.asarray(rec.images[el.image_id].points2D[el.point2D_idx].xy, dtype=np.float64)
                obs.append((index[el.image_id], xy))
        if obs:
            pts.append(np.asarray(p.xyz, dtype=np.float64))
            cols.append(np.asarray(p.color, dtype=np.uint8))
            tracks.append(tuple(obs))
    missing = sorted(set(images) - set(names)) if images else []
    all_images = tuple(sorted(set(images) | set(names)))
    stats = {
        **stats,
        "num_images": len(all_images),
        "num_registered": len(names),
        "unregistered": missing,
        "num_points3D": len(pts),
        "mean_reprojection_error_px": float(rec.compute_mean_reprojection_error()),
    }
    return Reconstruction(
        all_images,
        tuple(views),
        np.array(pts).reshape(-1, 3),
        np.array(cols, np.uint8).reshape(-1, 3),
        tuple(tracks),
        stats,
        model_path,
    )


def load_colmap_model(path: str | Path, images_dir: str | Path | None = None) -> Reconstruction:
    """Read an existing COLMAP model (a folder with ``cameras/images/points3D`` as ``.bin``
    or ``.txt``). With ``images_dir``, photos of the folder missing from the model count as
    unregistered.

    >>> rec = load_colmap_model("sparse/0", "images")            # doctest: +SKIP
    >>> len(rec.views), rec.stats["mean_reprojection_error_px"]  # doctest: +SKIP
    (48, 0.105)
    """
    import pycolmap

    path = Path(path)
    if not path.is_dir() or not any((path / f"cameras.{e}").is_file() for e in ("bin", "txt")):
        found = sorted(p.name for p in path.iterdir()) if path.is_dir() else "no such folder"
        raise TexmorphError(
            f"{path} is not a COLMAP model: expected cameras.bin or cameras.txt (+ images, points3D); found: {found}"
        )
    rec = pycolmap.Reconstruction(str(path))
    images = list_images(Path(images_dir)) if images_dir is not None else []
    rec_obj = from_pycolmap(rec, images, {"source": "colmap_model", "model": str(path)}, path)
    unknown = sorted(set(rec_obj.registered) - set(images)) if images else []
    if unknown:
        raise TexmorphError(
            f"COLMAP model {path} names {len(unknown)} images that are not in {images_dir}: "
            f"{unknown[:10]}{' ...' if len(unknown) > 10 else ''}"
        )
    return rec_obj


def _advice(opts: SfMOptions, masked: bool) -> str:
    """The options worth trying when too few photos registered with ``opts``."""
    tips = []
    if not masked:
        tips.append(
            "give masks (masks=FOLDER; black = background): on a turntable the background does not move with the object"
        )
    if opts.camera_model not in ("SIMPLE_RADIAL", "SIMPLE_PINHOLE", "RADIAL"):
        tips.append(
            f"camera_model='SIMPLE_RADIAL' (now {opts.camera_model!r}; many distortion parameters "
            "over-fit the first pairs)"
        )
    if opts.max_image_size != -1:
        tips.append(
            f"max_image_size=-1 (now {opts.max_image_size}: small objects lose features when photos are downscaled)"
        )
    tips.append(f"peak_threshold={opts.peak_threshold / 2:.4g} (more features on low-contrast surfaces)")
    tips.append(
        f"abs_pose_min_num_inliers={max(8, opts.abs_pose_min_num_inliers // 2)} and "
        f"init_min_num_inliers={max(30, opts.init_min_num_inliers // 2)}"
    )
    if not opts.estimate_affine_shape:
        tips.append("estimate_affine_shape=True, domain_size_pooling=True (wide baselines)")
    if opts.camera_mode == "per_image":
        tips.append("camera_mode='auto' or 'single' (shared intrinsics)")
    return "; ".join(tips)


def check_registration(
    rec: Reconstruction,
    opts: SfMOptions,
    masked: bool,
    tried: Sequence[Mapping[str, Any]] = (),
    log_file: Path | None = None,
) -> None:
    """Raise :class:`RegistrationError` below ``opts.min_registered_fraction`` (naming what
    the ladder ``tried``, if anything, and pycolmap's ``log_file``); warn below 1."""
    n, total = len(rec.views), len(rec.images)
    missing = list(rec.unregistered)
    if n >= total:
        return
    shown = ", ".join(missing[:20]) + (f" and {len(missing) - 20} more" if len(missing) > 20 else "")
    msg = f"registered {n} of {total} photos ({100.0 * n / total:.0f}%); unregistered: {shown}"
    if n < opts.min_registered_fraction * total:
        ladder = ""
        if len(tried) > 1:
            ladder = (
                " after the ladder of options ("
                + "; ".join(f"{e['step']}: {e['registered']}" for e in tried)
                + " registered)"
            )
        where = f" (pycolmap's log: {log_file})" if log_file is not None else ""
        raise RegistrationError(
            f"{msg}{ladder}. Below the required {opts.min_registered_fraction:.0%}; try: {_advice(opts, masked)}{where}"
        )
    warnings.warn(msg, stacklevel=3)
    log.warning(msg)
