"""Structure from motion with pycolmap on the CPU, or an existing COLMAP model.

pycolmap is imported inside the functions: importing texmorph_datasets stays cheap.
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import sys
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

import numpy as np

from texmorph.errors import TexmorphError

from .options import SfMOptions

__all__ = [
    "Reconstruction",
    "RegistrationError",
    "View",
    "reconstruct",
    "load_colmap_model",
    "list_images",
    "IMAGE_SUFFIXES",
    "LADDER",
    "ladder_steps",
    "ColmapLog",
    "SFM_LOG",
]

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp", ".webp")
Progress = Callable[[int, int, str], None]


#: the name of the file, in a capture's ``colmap/`` folder (``reconstruct``: in its work folder),
#: that gets pycolmap's log lines and the loader's own log records
SFM_LOG = "sfm.log"


class ColmapLog:
    """pycolmap's log lines (COLMAP logs through glog, from C++, to file descriptor 2: hundreds
    of lines per capture) go to ``path`` instead of the terminal while a pycolmap call runs
    (``with log.capturing(): pycolmap...``); between the calls the terminal is the user's, for
    their progress. :meth:`note` writes a line of ours between glog's (the stage that follows).

    The file descriptor, not ``sys.stderr``, is redirected: glog writes to it directly. A
    Python callback that pycolmap calls in the middle of a call (the mapper's next-image
    callback) reports through :meth:`to_terminal`.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._saved: int | None = None  # the terminal's file descriptor while fd 2 is the log
        self._file: Any = None

    def __enter__(self) -> "ColmapLog":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "w", buffering=1)  # a new log for each run
        return self

    def __exit__(self, *exc: object) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def note(self, msg: str) -> None:
        if self._file is not None:
            self._file.write(f"texmorph {time.strftime('%Y-%m-%d %H:%M:%S')}: {msg}\n")

    @contextlib.contextmanager
    def capturing(self) -> Iterator[None]:
        """File descriptor 2 points at the log for the block (nested blocks are one)."""
        if self._saved is not None or self._file is None:
            yield
            return
        self._redirect()
        try:
            yield
        finally:
            self._restore()

    @contextlib.contextmanager
    def to_terminal(self) -> Iterator[None]:
        """The terminal back for the block, inside :meth:`capturing` (a progress report)."""
        if self._saved is None:
            yield
            return
        self._restore()
        try:
            yield
        finally:
            self._redirect()

    def _redirect(self) -> None:
        sys.stderr.flush()
        self._file.flush()
        self._saved = os.dup(2)
        os.dup2(self._file.fileno(), 2)

    def _restore(self) -> None:
        sys.stderr.flush()
        os.dup2(self._saved, 2)
        os.close(self._saved)
        self._saved = None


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


def _from_pycolmap(rec: Any, images: Sequence[str], stats: dict[str, Any], model_path: Path | None) -> Reconstruction:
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
    rec_obj = _from_pycolmap(rec, images, {"source": "colmap_model", "model": str(path)}, path)
    unknown = sorted(set(rec_obj.registered) - set(images)) if images else []
    if unknown:
        raise TexmorphError(
            f"COLMAP model {path} names {len(unknown)} images that are not in {images_dir}: "
            f"{unknown[:10]}{' ...' if len(unknown) > 10 else ''}"
        )
    return rec_obj


def _advice(opts: SfMOptions, masked: bool) -> str:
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


def _masks_for_colmap(names: Sequence[str], masks: Mapping[str, Path], out: Path) -> Path:
    """COLMAP reads the mask of ``a/b.jpg`` from ``<mask_path>/a/b.jpg.png`` (0 = ignore);
    write that layout (binary PNG, white = object) from the matched user masks."""
    from .masks import read_mask

    from PIL import Image

    out.mkdir(parents=True, exist_ok=True)
    for n in names:
        m = read_mask(masks[n])
        Image.fromarray(np.where(m, 255, 0).astype(np.uint8)).save(out / f"{n}.png")
    return out


#: The options tried, in this order, when the given ones register fewer than
#: ``SfMOptions.ladder_until`` of the photos (``SfMOptions.ladder``): each step relaxes the
#: previous one (never makes the user's options stricter). Measured on the hand-held skull
#: (66 photos, no masks): the given options register 44; the relaxed mapper on the same
#: features 64 (12 s more); more features 64; affine-covariant features 65
#: (docs/phone_captures.md).
LADDER: tuple[tuple[str, dict[str, Any]], ...] = (
    ("relaxed mapper", {"abs_pose_min_num_inliers": 15, "init_min_num_inliers": 50, "init_min_tri_angle": 4.0}),
    ("more features", {"peak_threshold": 0.0033}),
    ("affine features", {"estimate_affine_shape": True, "domain_size_pooling": True}),
)
#: Options that change the SIFT features (a step that changes one extracts and matches again;
#: the others map the same database again).
_EXTRACTION_FIELDS = (
    "camera_model",
    "camera_mode",
    "max_image_size",
    "max_num_features",
    "peak_threshold",
    "estimate_affine_shape",
    "domain_size_pooling",
    "mask_features",
)
_MATCHING_FIELDS = ("matcher", "sequential_overlap", "guided_matching", "min_num_inliers")
_LOWER = ("abs_pose_min_num_inliers", "init_min_num_inliers", "init_min_tri_angle", "peak_threshold")


def ladder_steps(options: SfMOptions) -> list[tuple[str, SfMOptions]]:
    """The given options, then each :data:`LADDER` step applied on top of the previous one;
    a threshold is only ever lowered, a feature option only switched on; steps that change
    nothing are left out."""
    import dataclasses

    steps = [("given", options)]
    cur = options
    for name, changes in LADDER:
        upd = {}
        for k, v in changes.items():
            old = getattr(cur, k)
            new = min(old, v) if k in _LOWER else (old or v)
            if new != old:
                upd[k] = new
        if upd:
            cur = dataclasses.replace(cur, **upd)
            steps.append((name, cur))
    return steps


def _changed(a: SfMOptions, b: SfMOptions) -> dict[str, Any]:
    ja, jb = a.to_json(), b.to_json()
    return {k: jb[k] for k in jb if ja[k] != jb[k]}


def _extract_and_match(
    pycolmap: Any,
    db: Path,
    images_dir: Path,
    names: Sequence[str],
    options: SfMOptions,
    masks_dir: Path | None,
    report: Progress,
    clog: ColmapLog,
) -> dict[str, float]:
    """SIFT features of every photo into a new database ``db``, then matching and two-view
    verification; returns the seconds of each."""
    threads = int(options.num_threads)
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = options.camera_model
    if masks_dir is not None:
        reader.mask_path = str(masks_dir)
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.num_threads = threads
    extraction.max_image_size = int(options.max_image_size)
    sift = extraction.sift
    sift.max_num_features = int(options.max_num_features)
    sift.peak_threshold = float(options.peak_threshold)
    sift.estimate_affine_shape = bool(options.estimate_affine_shape)
    sift.domain_size_pooling = bool(options.domain_size_pooling)
    mode = {
        "auto": pycolmap.CameraMode.AUTO,
        "single": pycolmap.CameraMode.SINGLE,
        "per_image": pycolmap.CameraMode.PER_IMAGE,
    }[options.camera_mode]
    report(0, 3, f"SIFT features of {len(names)} photos{' (masked)' if masks_dir is not None else ''}")
    log.info("extracting features of %d photos in %s (masked: %s)", len(names), images_dir, masks_dir is not None)
    timings: dict[str, float] = {}
    t = time.perf_counter()
    with clog.capturing():
        pycolmap.extract_features(
            db,
            images_dir,
            image_names=list(names),
            camera_mode=mode,
            reader_options=reader,
            extraction_options=extraction,
            device=pycolmap.Device.cpu,
        )
    timings["extract_s"] = time.perf_counter() - t

    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = threads
    matching.guided_matching = bool(options.guided_matching)
    verification = pycolmap.TwoViewGeometryOptions()
    verification.min_num_inliers = int(options.min_num_inliers)
    verification.ransac.random_seed = int(options.seed)
    matcher = _matcher(options, len(names))
    report(1, 3, f"{matcher} matching")
    log.info("%s matching", matcher)
    t = time.perf_counter()
    with clog.capturing():
        if matcher == "exhaustive":
            pycolmap.match_exhaustive(
                db, matching_options=matching, verification_options=verification, device=pycolmap.Device.cpu
            )
        else:
            pairing = pycolmap.SequentialPairingOptions()
            pairing.overlap = int(options.sequential_overlap)
            pycolmap.match_sequential(
                db,
                matching_options=matching,
                pairing_options=pairing,
                verification_options=verification,
                device=pycolmap.Device.cpu,
            )
    timings["match_s"] = time.perf_counter() - t
    return timings


def _matcher(options: SfMOptions, n: int) -> str:
    return options.matcher if options.matcher != "auto" else ("exhaustive" if n <= 150 else "sequential")


def _map(
    pycolmap: Any,
    db: Path,
    images_dir: Path,
    sparse: Path,
    options: SfMOptions,
    report: Progress,
    clog: ColmapLog,
    n_photos: int,
) -> tuple[Any, dict[int, int], float]:
    """Incremental mapping of ``db`` into ``sparse``; the best model (most registered photos,
    then most points, or None), every model's size and the seconds. Reports each photo the
    mapper registers (of all the models it tries: a count of work done, not of the result)."""
    pipeline = pycolmap.IncrementalPipelineOptions()
    pipeline.num_threads = int(options.num_threads)
    pipeline.random_seed = int(options.seed)
    pipeline.min_model_size = int(options.min_model_size)
    pipeline.multiple_models = bool(options.multiple_models)
    pipeline.mapper.init_min_num_inliers = int(options.init_min_num_inliers)
    pipeline.mapper.abs_pose_min_num_inliers = int(options.abs_pose_min_num_inliers)
    pipeline.mapper.init_min_tri_angle = float(options.init_min_tri_angle)
    pipeline.mapper.random_seed = int(options.seed)
    sparse.mkdir(parents=True)
    report(2, 3, "incremental mapping")
    log.info("incremental mapping")
    added = [0]

    def next_image() -> None:  # called by the mapper, inside the pycolmap call
        added[0] += 1
        with clog.to_terminal():
            report(2, 3, f"incremental mapping: {added[0]} registrations so far, {n_photos} photos")

    t = time.perf_counter()
    with clog.capturing():
        models = pycolmap.incremental_mapping(db, images_dir, sparse, pipeline, next_image_callback=next_image)
    seconds = time.perf_counter() - t
    report(3, 3, "mapping done")
    sizes = {int(k): int(r.num_reg_images()) for k, r in models.items()}
    if not models:
        return None, sizes, seconds
    best = max(models, key=lambda k: (models[k].num_reg_images(), models[k].num_points3D()))
    return models[best], sizes, seconds


def reconstruct(
    images_dir: str | Path,
    work_dir: str | Path,
    options: SfMOptions = SfMOptions(),
    masks: Mapping[str, Path] | None = None,
    progress: Progress | None = None,
    log_file: str | Path | None = None,
) -> Reconstruction:
    """Feature extraction, matching and incremental mapping with pycolmap on the CPU.

    ``masks`` maps photo names to mask files (white = object), used to drop background
    features when ``options.mask_features``. When the options register fewer than
    ``options.ladder_until`` of the photos and ``options.ladder`` is on, the steps of
    :data:`LADDER` are tried in turn (reusing the features and matches where a step changes
    only the mapper) until one registers that many; the best model is kept, and what each step tried and gave is in
    ``stats["ladder"]``. The COLMAP database and the chosen model are kept in ``work_dir``
    (``database*.db``, ``model/``). pycolmap's log lines go to ``log_file`` (default
    ``work_dir/sfm.log``, :class:`ColmapLog`), not to the terminal; ``progress(done, total,
    message)`` hears of each stage of each ladder step and of each photo the mapper
    registers. Raises :class:`RegistrationError` when even the best model registers fewer
    than ``options.min_registered_fraction`` of the photos (its message names the log).

    >>> rec = reconstruct("axe/images", "/tmp/axe_sfm", masks=match_masks(...))  # doctest: +SKIP
    >>> len(rec.views)                                                          # doctest: +SKIP
    48
    """
    import pycolmap

    images_dir, work_dir = Path(images_dir), Path(work_dir)
    names = list_images(images_dir)
    if len(names) < 3:
        raise TexmorphError(f"{images_dir}: structure from motion needs at least 3 photos, found {len(names)}")
    report = progress or (lambda done, total, msg: None)
    if work_dir.exists():
        shutil.rmtree(work_dir)
    work_dir.mkdir(parents=True)
    masked = bool(masks) and options.mask_features
    masks_dir = _masks_for_colmap(names, masks, work_dir / "colmap_masks") if masks and masked else None

    steps = ladder_steps(options) if options.ladder else [("given", options)]
    tried: list[dict[str, Any]] = []
    best: tuple[tuple[int, int], int, Any, dict[str, Any]] | None = None  # (size key, step, model, stats)
    db, db_options = None, None
    log_path = Path(log_file) if log_file is not None else work_dir / SFM_LOG
    with ColmapLog(log_path) as clog:

        def tell(d: int, n: int, m: str) -> None:  # the user, and the log between glog's lines
            clog.note(m)
            report(d, n, m)

        for k, (name, opts) in enumerate(steps):
            if k and best is not None and best[0][0] >= options.ladder_until * len(names):
                break  # enough photos registered: the ladder stops
            label = "" if k == 0 else f"ladder step {k + 1}/{len(steps)}, {name}: "

            def step_report(d: int, n: int, m: str, label: str = label) -> None:
                tell(d, n, label + m)

            pycolmap.set_random_seed(int(opts.seed))
            t0 = time.perf_counter()
            timings: dict[str, float] = {}
            reuse = db is not None and all(
                getattr(opts, f) == getattr(db_options, f) for f in (*_EXTRACTION_FIELDS, *_MATCHING_FIELDS)
            )
            if not reuse:
                db, db_options = work_dir / ("database.db" if k == 0 else f"database-{k}.db"), opts
                timings.update(_extract_and_match(pycolmap, db, images_dir, names, opts, masks_dir, step_report, clog))
            model, sizes, timings["map_s"] = _map(
                pycolmap, db, images_dir, work_dir / f"sparse-{k}", opts, step_report, clog, len(names)
            )
            n_reg = int(model.num_reg_images()) if model is not None else 0
            n_pts = int(model.num_points3D()) if model is not None else 0
            entry = {
                "step": name,
                "changes": _changed(options, opts),
                "registered": n_reg,
                "points3D": n_pts,
                "reused_features": reuse,
                "model_sizes": sorted(sizes.values(), reverse=True),
                **{key: round(v, 1) for key, v in timings.items()},
                "seconds": round(time.perf_counter() - t0, 1),
            }
            tried.append(entry)
            log.info("registration step %r: %d of %d photos (%.0f s)", name, n_reg, len(names), entry["seconds"])
            if model is not None and (best is None or (n_reg, n_pts) > best[0]):
                best = ((n_reg, n_pts), k, model, {**entry, "matcher": _matcher(opts, len(names))})
            if n_reg < options.ladder_until * len(names) and k + 1 < len(steps):
                tell(
                    3,
                    3,
                    f"{n_reg} of {len(names)} photos registered; trying ladder step {k + 2}/{len(steps)}, "
                    f"{steps[k + 1][0]}",
                )
    chosen_stats = best[3] if best is not None else {"matcher": _matcher(options, len(names)), "model_sizes": []}
    stats: dict[str, Any] = {
        "source": "pycolmap",
        "pycolmap": pycolmap.__version__,
        "masked_features": masked,
        "matcher": chosen_stats["matcher"],
        "model_sizes": chosen_stats["model_sizes"],
        **{key: chosen_stats[key] for key in ("extract_s", "match_s", "map_s") if key in chosen_stats},
        "ladder": tried,
        "chosen_step": chosen_stats.get("step", "none"),
        "seconds": round(sum(e["seconds"] for e in tried), 1),
    }
    chosen_opts = steps[best[1]][1] if best is not None else options
    if best is None:
        empty = Reconstruction(tuple(names), (), np.zeros((0, 3)), np.zeros((0, 3), np.uint8), (), stats)
        check_registration(empty, chosen_opts, masked, tried, log_path)
    chosen = work_dir / "model"
    chosen.mkdir()
    best[2].write(str(chosen))
    rec = _from_pycolmap(best[2], names, stats, chosen)
    check_registration(rec, chosen_opts, masked, tried, log_path)
    return rec
