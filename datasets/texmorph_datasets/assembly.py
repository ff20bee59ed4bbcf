"""Assemble a split folder from rendered cache entries: the pairs' folders (inputs apart from the
ground truth, hard links where possible) and ``split.json``. Built-in and custom splits alike
end here (:func:`write_split`); a phone pair's captures go through :func:`separate_truth` too."""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from .capture_io import DEPTH_UNIT, write_json
from .recipes import LICENCE, SplitRecipe

__all__ = ["Renders", "write_split", "separate_truth", "PUBLIC_META"]


@dataclass(frozen=True)
class Renders:
    """A split's rendered objects: the settings and cameras they were rendered with, each
    object's job (its cache entry) and its metadata (or the exception it failed with)."""

    settings: Any  # RenderSettings
    inputs: tuple  # input Cameras
    evals: tuple  # eval Cameras
    jobs: dict[str, Any]  # object id -> ObjectJob
    results: dict[str, Any]  # object id -> metadata or Exception

    @property
    def views(self) -> int:
        return len(self.inputs) + len(self.evals)

    @property
    def failed(self) -> dict[str, Exception]:
        return {oid: r for oid, r in self.results.items() if isinstance(r, Exception)}


def _link_tree(src: Path, dst: Path) -> None:
    """Copy a folder as hard links (a plain copy across file systems)."""

    def link(s: str, d: str) -> None:
        try:
            os.link(s, d)
        except OSError:
            shutil.copy2(s, d)

    shutil.copytree(src, dst, copy_function=link)


def _link_file(src: Path, dst: Path) -> None:
    """Hard-link one file (a plain copy across file systems)."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


#: the capture metadata a method may see; the rest (seed, generator, pose, source file) is ground truth
PUBLIC_META = ("category", "kind", "licence", "attribution")
#: the per-frame keys of a rendered capture's transforms that name ground-truth files
_TRUTH_FRAME_KEYS = ("depth_file_path", "normal_file_path", "exr_file_path")


def separate_truth(
    capture: Path,
    inputs: Path,
    truth: Path,
    public: Callable[[dict[str, Any]], dict[str, Any]] | None = None,
    skip: Sequence[str] = (),
) -> None:
    """Assemble one object of a pair from its rendered capture (a cache entry's ``capture/``):
    ``inputs`` gets the input views and nothing else (``images/`` as hard links, and a
    ``transforms_train.json`` without the frames' depth, normal and EXR paths and with only
    the :data:`PUBLIC_META` metadata); ``truth`` gets everything else (mesh, texture, part
    labels, depth, normals, EXR, a phone capture's COLMAP model; hard links) and
    ``truth.json``, which names each input view's ground-truth files and holds the full
    metadata (docs/formats.md, "What a method may see"). ``public`` picks the metadata a
    method may see (default: the :data:`PUBLIC_META` keys); top-level text files (licence
    notices) go with the inputs; names in ``skip`` go nowhere."""
    doc = json.loads((capture / "transforms_train.json").read_text())
    meta = dict(doc.get("texmorph", {}))
    frames_in, frames_truth = [], []
    for f in doc.get("frames", []):
        frames_in.append({k: v for k, v in f.items() if k not in _TRUTH_FRAME_KEYS})
        frames_truth.append({"file_path": f["file_path"], **{k: f[k] for k in _TRUTH_FRAME_KEYS if k in f}})
    shown = public(meta) if public is not None else {k: meta[k] for k in PUBLIC_META if k in meta}
    in_doc = {k: v for k, v in doc.items() if k not in ("frames", "texmorph", "depth_unit_scale_factor")}
    write_json(inputs / "transforms_train.json", {**in_doc, "frames": frames_in, "texmorph": shown})
    _link_tree(capture / "images", inputs / "images")
    truth.mkdir(parents=True, exist_ok=True)
    for item in sorted(capture.iterdir()):
        if item.name in ("images", "transforms_train.json") or item.name in skip:
            continue
        if item.is_file() and item.suffix.lower() in (".txt", ".md"):
            _link_file(item, inputs / item.name)
        elif item.is_dir():
            _link_tree(item, truth / item.name)
        else:
            _link_file(item, truth / item.name)
    truth_doc: dict[str, Any] = {
        "format": "texmorph-truth",
        "format_version": 1,
        "frames": frames_truth,
        "texmorph": meta,
    }
    if "depth_unit_scale_factor" in doc:
        truth_doc["depth_unit_scale_factor"] = doc["depth_unit_scale_factor"]
    write_json(truth / "truth.json", truth_doc)


def _write_pair_folders(out: Path, pairs: Sequence[Any], renders: Renders) -> None:
    """Per pair: the source and target captures (inputs apart from the truth), their evaluation
    images, and ``eval/cameras.json`` (with the close view pairs of the 3D-consistency metric)."""
    from texmorph.types import TRUTH_FOLDER

    from .cameras import companion_view_pairs

    view_pairs = companion_view_pairs([c.id for c in renders.evals])
    cameras = {
        "camera_convention": "opengl",
        "cameras": {c.id: c.to_json() for c in renders.evals},
        **({"view_pairs": [list(vp) for vp in view_pairs]} if view_pairs else {}),
    }
    for pair in pairs:
        proot = out / pair.id
        for role, obj in (("source", pair.source), ("target", pair.target)):
            ent = Path(renders.jobs[obj.id].entry)
            separate_truth(ent / "capture", proot / role, proot / TRUTH_FOLDER / role)
            _link_tree(ent / "eval", proot / "eval" / role)
        write_json(proot / "eval" / "cameras.json", cameras)


def _objects_doc(pairs: Sequence[Any], renders: Renders) -> dict[str, dict]:
    """The metadata of the objects the pairs use, without what varies between builds of the
    same files (cache key, render time, view count)."""
    used = dict.fromkeys(o.id for p in pairs for o in (p.source, p.target))
    return {
        oid: {k: v for k, v in renders.results[oid].items() if k not in ("key", "render_seconds", "views")}
        for oid in used
    }


def _render_doc(recipe: SplitRecipe, renders: Renders) -> dict[str, Any]:
    """``split.json``'s ``render``: settings, renderer, what each file holds, the camera layout."""
    from importlib.metadata import version

    import numpy as np

    from .cameras import min_separation_deg

    inputs, evals = renders.inputs, renders.evals
    separation = min_separation_deg(np.array([c.position for c in inputs]), np.array([c.position for c in evals]))
    return {
        **renders.settings.to_json(),
        "renderer": "mitsuba",
        "mitsuba": version("mitsuba"),
        "integrator": "aov(depth, sh_normal) around path(hide_emitters=True)",
        "film": "hdrfilm, box filter; RGB un-premultiplied and sRGB-encoded, straight alpha",
        "depth": f"z-depth along the camera's -Z axis, 16-bit PNG, value * {DEPTH_UNIT} (0 = background)"
        if recipe.write_depth
        else "not written",
        "normals": "world-space unit normals, 8-bit RGB PNG, rgb = (n + 1) / 2, background black"
        if recipe.write_normals
        else "not written",
        "exr": "linear premultiplied RGBA, half float, zip (OpenImageIO)" if recipe.write_exr else "not written",
        "cameras": {
            "radius": recipe.radius,
            "fov_x_deg": recipe.fov_x_deg,
            "n_input": recipe.n_input,
            "input_layout": "fibonacci-sphere",
            "n_eval": recipe.n_eval,
            "eval_layout": "ring",
            "eval_elevation_deg": recipe.eval_elevation_deg,
            "eval_companion_deg": recipe.eval_companion_deg,
            "n_eval_views": len(evals),
            "min_eval_input_separation_deg": round(separation, 3),
        },
    }


def write_split(recipe: SplitRecipe, out: Path, renders: Renders, extra: dict[str, Any] | None = None) -> None:
    """Assemble ``out`` from the cache entries of ``renders``: the folders of ``recipe.pairs`` and
    ``split.json`` (``extra`` merged into it: a custom split's failed entries and pairs file)."""
    from texmorph.types import SPLIT_FORMAT_VERSION

    pairs = recipe.pairs
    _write_pair_folders(out, pairs, renders)
    objects_meta = _objects_doc(pairs, renders)
    licences = sorted({m.get("licence", "") for m in objects_meta.values()})
    attribution = {oid: m["attribution"] for oid, m in objects_meta.items() if m.get("attribution")}
    doc = {
        "format": "texmorph-split",
        "format_version": SPLIT_FORMAT_VERSION,
        "id": recipe.id,
        "description": recipe.description,
        **({} if recipe.aligned else {"aligned": False}),  # absent: aligned (the manifests of earlier splits)
        "times": list(recipe.times),
        "resolution": list(recipe.resolution),
        "background": [1.0, 1.0, 1.0],
        "pairs": [
            {
                "id": p.id,
                "category": [p.source.category, p.target.category],
                "group": p.group,
                "kind": p.kind,
                "source_object": p.source.id,
                "target_object": p.target.id,
            }
            for p in pairs
        ],
        "objects": objects_meta,
        "render": _render_doc(recipe, renders),
        "licence": LICENCE if licences == [LICENCE] else "; ".join(x for x in licences if x),
    }
    if attribution:
        doc["attribution"] = attribution
    if extra:
        doc.update(extra)
    write_json(out / "split.json", doc)
