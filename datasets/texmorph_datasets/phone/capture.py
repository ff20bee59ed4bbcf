"""Photos (+ masks, or a COLMAP model) -> a normalised capture folder (NeRF-synthetic layout)."""

from __future__ import annotations

import logging
import os
import re
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from texmorph.types import Capture

from ..capture_io import write_capture, write_json
from .geometry import (
    Similarity,
    Undistorter,
    convergence_point,
    normalisation,
    object_point_mask,
    shared_pinhole,
    texmorph_camera,
)
from .colmap_log import SFM_LOG
from .masks import compute_masks, match_masks, read_mask
from .model import Reconstruction, check_registration, list_images, load_colmap_model
from .options import SfMOptions
from .sfm import reconstruct

__all__ = ["load_photo_capture", "object_seeds", "read_source_notes", "PHONE_FORMAT_VERSION"]

log = logging.getLogger(__name__)

#: version of the "texmorph" metadata a phone capture writes
PHONE_FORMAT_VERSION = 1
_STAGES = 6  # features, matching, mapping, masks, normalisation, writing


def read_source_notes(photos: Path) -> dict[str, Any]:
    """Licence and attribution from a ``SOURCE.txt`` beside or above the photo folder
    (``Licence: ...`` line, ``Attribution ...`` paragraph), and the files to copy along."""
    out: dict[str, Any] = {}
    for folder in (photos, photos.parent):
        src = folder / "SOURCE.txt"
        if not src.is_file():
            continue
        text = src.read_text(errors="replace")
        lines = text.splitlines()
        for k, line in enumerate(lines):
            m = re.match(r"\s*Licen[cs]e\s*:\s*(.*)", line)
            if m and "licence" not in out:
                out["licence"] = m.group(1).strip()
            if line.startswith("Attribution") and "attribution" not in out:
                para = [line.split(":", 1)[-1].strip()]
                j = k + 1
                while j < len(lines) and lines[j].startswith((" ", "\t")):
                    para.append(lines[j].strip())
                    j += 1
                out["attribution"] = " ".join(p for p in para if p)
        out["notice_files"] = [
            str(p)
            for p in sorted(folder.iterdir())
            if p.is_file() and (p.name == "SOURCE.txt" or p.name.upper().startswith("LICENSE"))
        ]
        break
    return out


def likely_object_points(rec: Reconstruction) -> np.ndarray:
    """Bool ``[P]``: the sparse points that probably belong to the object: observed in at
    least 3 views and within half the median camera distance of the point the cameras
    converge on (the object an orbit looks at)."""
    c = convergence_point(rec.views)
    dist_cam = np.median([np.linalg.norm(v.centre - c) for v in rec.views])
    near = np.linalg.norm(rec.points - c, axis=1) <= 0.5 * dist_cam
    long_track = np.array([len(t) >= 3 for t in rec.tracks], bool)
    return near & long_track


def object_seeds(rec: Reconstruction) -> dict[str, np.ndarray]:
    """Pixels ``[N, 2]`` per photo of the :func:`likely_object_points`, for GrabCut."""
    keep = likely_object_points(rec)
    seeds = {v.name: [] for v in rec.views}
    for k in np.nonzero(keep)[0]:
        for vi, xy in rec.tracks[k]:
            seeds[rec.views[vi].name].append(xy)
    return {n: np.array(s).reshape(-1, 2) for n, s in seeds.items()}


def _photo(path: Path) -> np.ndarray:
    from PIL import Image

    with Image.open(path) as im:
        return np.asarray(im.convert("RGB"))


def _frames_json(doc: dict[str, Any], cams: list, names: list[str], prefix: str) -> dict[str, Any]:
    """Add per-frame intrinsics and the source photo to a transforms document."""
    for f, cam, name in zip(doc["frames"], cams, names):
        f.update(
            {
                "fl_x": cam.fx,
                "fl_y": cam.fy,
                "cx": cam.cx,
                "cy": cam.cy,
                "w": cam.width,
                "h": cam.height,
                "source_image": name,
            }
        )
        f["file_path"] = f["file_path"].replace("images/", prefix, 1)
    return doc


def load_photo_capture(
    photos: str | Path,
    out: str | Path,
    masks: str | Path | None = None,
    colmap_model: str | Path | None = None,
    options: SfMOptions = SfMOptions(),
    progress: Callable[[int, int, str], None] | None = None,
    *,
    meta: Mapping[str, Any] | None = None,
) -> Capture:
    """Turn a folder of photos of one object into a normalised texmorph capture at ``out``.

    Structure from motion (pycolmap, CPU) unless ``colmap_model`` gives an existing model
    (binary or text) of these photos; undistortion to one shared pinhole; masks from
    ``masks`` (one per photo, white = object; names in docs/phone_captures.md) or computed
    with GrabCut; object-centred normalisation (centred, inside the unit sphere, +Z up);
    then ``out/transforms_train.json`` and ``out/transforms_test.json`` (every
    ``options.test_every``-th view) with straight-alpha RGBA PNGs. ``progress(done, total,
    message)`` is called at each stage (and inside the SfM: each ladder step's stages, each
    photo the mapper registers). pycolmap's log lines go to ``out/colmap/sfm.log``, not to
    the terminal. ``meta`` adds to or overrides the capture metadata
    (e.g. ``{"licence": ..., "attribution": ...}``; by default read from a SOURCE.txt
    beside the photos).

    >>> cap = load_photo_capture("axe/images", "/tmp/axe", masks="axe/masks")  # doctest: +SKIP
    >>> len(cap), cap.meta["source"]                                          # doctest: +SKIP
    (48, 'phone')
    """
    photos, out = Path(photos), Path(out)
    t_start = time.perf_counter()
    report = progress or (lambda done, total, msg: None)
    names = list_images(photos)
    given = match_masks(masks, names) if masks is not None else None
    rec = _poses(photos, out, given, colmap_model, options, report)  # 1-3
    t_sfm = time.perf_counter() - t_start
    m = _masks(rec, photos, given, options, report)  # 4

    # 5: normalisation
    report(4, _STAGES, "object-centred normalisation")
    on_object = object_point_mask(rec, m.of, options.mask_inlier_fraction)
    T: Similarity = normalisation(
        rec, rec.points[on_object], options.up, options.radius_percentile, options.object_radius
    )

    # 6: undistort, write
    report(5, _STAGES, f"undistorting and writing {len(rec.views)} views")
    t_write = time.perf_counter()
    cams, imgs, K_full = _undistort(rec, photos, m.of, options, T)
    idx = np.arange(len(cams))
    test = idx[idx % options.test_every == 0] if options.test_every else idx[:0]
    notes = read_source_notes(photos)
    obj = T.points(rec.points[on_object])
    doc_meta: dict[str, Any] = {
        "source": "phone",
        "phone_format_version": PHONE_FORMAT_VERSION,
        "photos": str(photos),
        "masks": m.source,
        "colmap_model": str(colmap_model) if colmap_model else None,
        "registration": dict(rec.stats),
        **({"mask_hull": m.hull_stats} if m.hull_stats else {}),
        # seconds per stage (sfm: extraction, matching, mapping and any ladder steps, or reading a model)
        "stage_seconds": {"sfm": round(t_sfm, 1), **m.timing, "undistort": round(time.perf_counter() - t_write, 1)},
        "normalisation": {
            **T.to_json(),
            "up": options.up,
            "object_points": int(on_object.sum()),
            "object_points_inside_unit_sphere": float(np.mean(np.linalg.norm(obj, axis=1) <= 1.0)),
        },
        "undistortion": {
            "target": "PINHOLE",
            "fl": float(K_full[0, 0]),
            "photo_size": [rec.views[0].width, rec.views[0].height],
        },
        "options": options.to_json(),
        "held_out": [rec.views[k].name for k in test],
        "licence": notes.get("licence", "unknown"),
        "attribution": notes.get("attribution", ""),
    }
    doc_meta.update(dict(meta or {}))
    _write_views(out, cams, imgs, [v.name for v in rec.views], test, doc_meta)
    for f in notes.get("notice_files", []):
        shutil.copyfile(f, out / Path(f).name)
    report(_STAGES, _STAGES, f"capture written to {out} in {time.perf_counter() - t_start:.0f} s")
    return Capture.load(out)


def _undistort(
    rec: Reconstruction, photos: Path, mask_of: Mapping[str, np.ndarray], options: SfMOptions, T: Similarity
) -> tuple[list, list, np.ndarray]:
    """Every posed photo undistorted to one shared pinhole at ``options.resolution``, its mask as
    alpha: (normalised cameras, RGBA float images, the photos' pinhole matrix)."""
    K_full, out_size, K_out = shared_pinhole(rec.views, options.resolution)
    und = Undistorter(K_full, (rec.views[0].width, rec.views[0].height))
    cams, imgs = [], []
    for v in rec.views:
        cams.append(texmorph_camera(v, K_out, out_size, T))
        imgs.append(und.rgba(v, _photo(photos / v.name), mask_of[v.name], out_size).astype(np.float32))
    return cams, imgs, K_full


def _poses(
    photos: Path,
    out: Path,
    given: Mapping[str, Path] | None,
    colmap_model: str | Path | None,
    options: SfMOptions,
    report: Callable[[int, int, str], None],
) -> Reconstruction:
    """Stages 1-3: the photos' poses, from the given COLMAP model or by structure from motion
    (whose model and log are kept in ``out/colmap/``)."""
    if colmap_model is not None:
        report(0, _STAGES, f"reading COLMAP model {colmap_model}")
        rec = load_colmap_model(colmap_model, photos)
        check_registration(rec, options, masked=given is not None)
        report(3, _STAGES, f"COLMAP model: {len(rec.views)} of {len(rec.images)} photos posed")
    else:
        if (out / "colmap").exists():  # a model and log of an earlier run
            shutil.rmtree(out / "colmap")
        with tempfile.TemporaryDirectory(prefix="texmorph_sfm_") as work:
            rec = reconstruct(
                photos,
                Path(work),
                options,
                masks=given,
                progress=lambda d, t, m: report(d, _STAGES, m),
                log_file=out / "colmap" / SFM_LOG,
            )
            shutil.copytree(Path(work) / "model", out / "colmap" / "sparse" / "0")
    log.info("%d of %d photos posed", len(rec.views), len(rec.images))
    return rec


@dataclass(frozen=True)
class _Masks:
    """The object masks of the posed photos, at the photos' resolution, and how they were made."""

    of: dict[str, np.ndarray]  # photo name -> mask
    source: str  # "given", or how they were computed
    timing: dict[str, float]  # seconds per mask stage
    hull_stats: dict[str, Any]  # the voted hull's statistics (empty without it)


def _masks(
    rec: Reconstruction,
    photos: Path,
    given: Mapping[str, Path] | None,
    options: SfMOptions,
    report: Callable[[int, int, str], None],
) -> _Masks:
    """Stage 4: the given masks, or GrabCut seeded from the sparse points (made consistent across
    the views by a voted visual hull when ``options.mask_hull``)."""
    if given is not None:
        report(3, _STAGES, "reading masks")
        return _Masks({v.name: read_mask(given[v.name], (v.width, v.height)) for v in rec.views}, "given", {}, {})
    report(3, _STAGES, f"computing {len(rec.views)} masks with GrabCut")
    t = time.perf_counter()
    seeds = object_seeds(rec)
    mask_of = compute_masks(photos, [v.name for v in rec.views], seeds)
    timing = {"grabcut": round(time.perf_counter() - t, 1)}
    if not options.mask_hull:
        return _Masks(mask_of, "computed (GrabCut seeded from the sparse points)", timing, {})
    from .hull import hull_masks

    report(3, _STAGES, f"making the {len(rec.views)} masks consistent across views (voted hull)")
    hm = hull_masks(
        rec,
        photos,
        mask_of,
        rec.points[likely_object_points(rec)],
        seeds,
        rounds=options.mask_hull_rounds,
        vote=options.mask_hull_vote,
    )
    timing["mask_hull"] = hm.stats["seconds"]
    source = (
        f"computed (GrabCut seeded from the sparse points, refined against a voted visual hull "
        f"of them: vote {options.mask_hull_vote:g}, {options.mask_hull_rounds} round(s))"
    )
    return _Masks(dict(hm), source, timing, {k: v for k, v in hm.stats.items() if k != "seconds"})


def _write_views(
    out: Path, cams: list, imgs: list, view_names: list[str], test: np.ndarray, doc_meta: dict[str, Any]
) -> None:
    """Write the training views (``images/``, ``transforms_train.json``) and the held-out ones
    (``test/``, ``transforms_test.json``) into ``out``, replacing those of an earlier run."""
    import json

    train = np.setdiff1d(np.arange(len(cams)), test)
    out.mkdir(parents=True, exist_ok=True)
    for stale in ("images", "test", "transforms_train.json", "transforms_test.json"):
        p = out / stale
        if p.is_dir():
            shutil.rmtree(p)
        elif p.exists():
            p.unlink()
    tr_cams = [cams[k] for k in train]
    write_capture(out, tr_cams, [imgs[k] for k in train], doc_meta)
    doc = json.loads((out / "transforms_train.json").read_text())
    write_json(out / "transforms_train.json", _frames_json(doc, tr_cams, [view_names[k] for k in train], "images/"))
    if len(test):
        with tempfile.TemporaryDirectory(prefix=".test_", dir=out) as tmp:
            te_cams = [cams[k] for k in test]
            write_capture(Path(tmp), te_cams, [imgs[k] for k in test], doc_meta)
            (out / "test").mkdir()
            for f in sorted((Path(tmp) / "images").iterdir()):
                os.replace(f, out / "test" / f.name)
            doc = json.loads((Path(tmp) / "transforms_train.json").read_text())
            write_json(out / "transforms_test.json", _frames_json(doc, te_cams, [view_names[k] for k in test], "test/"))
