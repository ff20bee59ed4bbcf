"""Structure from motion with pycolmap on the CPU: features, matching, incremental mapping, and the
ladder of relaxed options tried when too few photos register.

pycolmap is imported inside the functions: importing texmorph_datasets stays cheap. The
records it makes and the reader of an existing model are in :mod:`.model`.
"""

from __future__ import annotations

import logging
import shutil
import time
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from texmorph.errors import TexmorphError

from .colmap_log import SFM_LOG, ColmapLog
from .model import Reconstruction, check_registration, from_pycolmap, list_images
from .options import SfMOptions

__all__ = ["reconstruct", "LADDER", "ladder_steps"]

log = logging.getLogger(__name__)

Progress = Callable[[int, int, str], None]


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
    log_path = Path(log_file) if log_file is not None else work_dir / SFM_LOG
    with ColmapLog(log_path) as clog:
        tried, best = _climb(pycolmap, steps, options, images_dir, work_dir, names, masks_dir, report, clog)
    stats = _chosen_stats(pycolmap, best, tried, options, names, masked)
    chosen_opts = steps[best[1]][1] if best is not None else options
    if best is None:
        empty = Reconstruction(tuple(names), (), np.zeros((0, 3)), np.zeros((0, 3), np.uint8), (), stats)
        check_registration(empty, chosen_opts, masked, tried, log_path)
    chosen = work_dir / "model"
    chosen.mkdir()
    best[2].write(str(chosen))
    rec = from_pycolmap(best[2], names, stats, chosen)
    check_registration(rec, chosen_opts, masked, tried, log_path)
    return rec


#: the best model of the ladder so far: ((registered, points), step index, pycolmap model, its step's stats)
_Best = tuple[tuple[int, int], int, Any, dict[str, Any]]


def _climb(
    pycolmap: Any,
    steps: list[tuple[str, SfMOptions]],
    options: SfMOptions,
    images_dir: Path,
    work_dir: Path,
    names: Sequence[str],
    masks_dir: Path | None,
    report: Progress,
    clog: ColmapLog,
) -> tuple[list[dict[str, Any]], _Best | None]:
    """Run the ladder's steps in turn until one registers ``options.ladder_until`` of the photos
    (a step that changes only the mapper maps the previous step's database again): (what each
    step tried and gave, the best model or None)."""

    def tell(d: int, n: int, m: str) -> None:  # the user, and the log between glog's lines
        clog.note(m)
        report(d, n, m)

    tried: list[dict[str, Any]] = []
    best: _Best | None = None
    db, db_options = None, None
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
    return tried, best


def _chosen_stats(
    pycolmap: Any,
    best: _Best | None,
    tried: list[dict[str, Any]],
    options: SfMOptions,
    names: Sequence[str],
    masked: bool,
) -> dict[str, Any]:
    """The registration statistics of the model kept (the capture metadata's ``registration``)."""
    chosen_stats = best[3] if best is not None else {"matcher": _matcher(options, len(names)), "model_sizes": []}
    return {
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
