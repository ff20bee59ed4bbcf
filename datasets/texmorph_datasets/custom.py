"""Custom splits from a pairs file: ``texmorph build --pairs FILE.yaml --name NAME``.

The file's schema is :mod:`texmorph_datasets.pairs_file`'s (docs/datasets.md has the full
description and an example). The build checks every entry, renders the renderable objects
through the same pipeline as the built-in splits (:func:`~texmorph_datasets.builder.render_stage`,
then :func:`~texmorph_datasets.assembly.write_split`), loads the photo and COLMAP entries
through :mod:`texmorph_datasets.phone`, and adds the phone pairs. A bad entry (missing file,
untextured mesh, unreadable image, failed registration) is reported with the entry's name and
recorded under ``failed_entries`` in ``split.json``; the other pairs still build. Only when no
pair can be built is it an error; a dead render worker (or a lost Ray task) stops the build.
"""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable

from texmorph.errors import TexmorphError, WorkerError

from .assembly import separate_truth, write_split
from .builder import render_failure, render_stage
from .capture_io import write_json
from .pairs_file import category_of, check_entry, object_id, parse_pairs_file, public_entry
from .recipes import PairRecipe

__all__ = ["build_pairs_split", "add_phone_pairs", "crop_to_resolution"]

Progress = Callable[[float, float, str], None]


def build_pairs_split(
    pairs_file: Path, name: str, out: Path, progress: Progress, overrides: dict[str, str] | None = None
) -> None:
    """The ``texmorph.builders`` entry point ``pairs``: build the pairs of ``pairs_file`` into ``out``."""
    out = Path(out)
    recipe, entries, bad = parse_pairs_file(Path(pairs_file), name, overrides)
    failed = [dict(f, entry=public_entry(f.get("entry"))) for f in bad]
    ok_pairs = _checked_pairs(entries, failed, progress)
    # renderable objects go through the shared object cache; phone entries through the loader
    renderable = list(
        dict.fromkeys(r for p in ok_pairs for r in (p["source_recipe"], p["target_recipe"]) if not isinstance(r, tuple))
    )
    renders = render_stage(recipe, renderable, out, progress)
    from texmorph.executor import TaskLost

    dead = {oid: r for oid, r in renders.failed.items() if isinstance(r, (WorkerError, TaskLost))}
    if dead:  # a dead render worker (or lost Ray task) is no bad entry: the build stops (exit 3); a re-run resumes
        raise render_failure(dead)
    built, phone_pairs = _buildable_pairs(ok_pairs, renders.failed, out, progress, failed)
    if not built and not phone_pairs:
        raise TexmorphError(
            f"no pair of {pairs_file} could be built:\n  " + "\n  ".join(f"{f['pair']}: {f['error']}" for f in failed)
        )
    recipe = replace(recipe, pairs=tuple(built))
    write_split(recipe, out, renders, {"failed_entries": failed, "pairs_file": str(Path(pairs_file).name)})
    if phone_pairs:
        add_phone_pairs(out, phone_pairs, recipe.resolution)
    shutil.rmtree(out / ".phone", ignore_errors=True)
    for f in failed:
        progress(1, 1, f"FAILED {f['pair']}: {f['error']}")


def _fail(failed: list[dict], p: dict, errs: list[str], progress: Progress, what: str) -> None:
    """Record a pair that is not built (``failed_entries``) and say so."""
    failed.append(
        {"pair": p["id"], "error": "; ".join(errs), "entry": {r: public_entry(p[r]) for r in ("source", "target")}}
    )
    progress(0, 1, f"pair {p['id']} {what}: {'; '.join(errs)}")


def _checked_pairs(entries: list[dict], failed: list[dict], progress: Progress) -> list[dict]:
    """The pairs whose two entries are good, each given its ``source_recipe`` / ``target_recipe``
    (an entry used twice is checked once); the others go to ``failed``."""
    checked: dict[int, Any] = {}
    ok_pairs = []
    for p in entries:
        errs = []
        for role in ("source", "target"):
            e = p[role]
            try:
                if id(e) not in checked:
                    checked[id(e)] = check_entry(e)
                p[role + "_recipe"] = checked[id(e)]
            except TexmorphError as err:
                checked[id(e)] = err
                errs.append(str(err))
            if isinstance(checked[id(e)], TexmorphError) and str(checked[id(e)]) not in errs:
                errs.append(str(checked[id(e)]))
        if errs:
            _fail(failed, p, errs, progress, "skipped")
        else:
            ok_pairs.append(p)
    return ok_pairs


def _buildable_pairs(
    ok_pairs: list[dict], bad_objects: dict[str, Exception], out: Path, progress: Progress, failed: list[dict]
) -> tuple[list[PairRecipe], list[tuple[dict, Any, Any]]]:
    """(rendered pairs whose objects rendered, phone pairs whose two captures loaded: ``(entry,
    source capture, target capture)``); the others go to ``failed``. A phone entry used twice is
    loaded once, into ``out/.phone/``."""
    phone_caps: dict[int, Any] = {}
    built: list[PairRecipe] = []
    phone_pairs: list[tuple[dict, Any, Any]] = []
    for p in ok_pairs:
        errs = []
        caps = {}
        for role in ("source", "target"):
            r = p[role + "_recipe"]
            if isinstance(r, tuple):
                key = id(r[1])
                if key not in phone_caps:
                    try:
                        phone_caps[key] = _load_phone(r[1], out / ".phone" / object_id(r[1]), progress)
                    except TexmorphError as err:
                        phone_caps[key] = err
                if isinstance(phone_caps[key], TexmorphError):
                    errs.append(str(phone_caps[key]))
                caps[role] = phone_caps[key]
            elif r.id in bad_objects:
                errs.append(f"{p[role]['_name']}: rendering failed ({bad_objects[r.id]})")
        if caps and len(caps) != 2:
            errs.append(
                f"pair {p['id']}: a phone capture can only be paired with another phone capture "
                "(a rendered object has no photos at the phone's cameras)"
            )
        if errs:
            _fail(failed, p, errs, progress, "failed")
        elif caps:
            phone_pairs.append((p, caps.get("source"), caps.get("target")))
        else:
            kind = "scan" if "scan" in (p["source_recipe"].kind, p["target_recipe"].kind) else "synthetic"
            built.append(PairRecipe(p["id"], p["source_recipe"], p["target_recipe"], p["group"], kind))
    return built, phone_pairs


def _load_phone(e: dict, out: Path, progress: Progress):
    """Run the phone-capture loader (lazily imported) for a photos / COLMAP entry."""
    name = e["_name"]
    try:
        from . import phone
    except ImportError as err:
        raise TexmorphError(
            f"{name}: the phone-capture loader (texmorph_datasets.phone) is not available ({err})"
        ) from None
    load = getattr(phone, "load_photo_capture", None)
    if load is None:
        raise TexmorphError(f"{name}: texmorph_datasets.phone has no load_photo_capture")
    kwargs: dict[str, Any] = {
        "masks": Path(e["masks"]) if e.get("masks") else None,
        "progress": lambda d, n, m: progress(d, n, f"{name}: {m}"),
    }
    if e["_kind"] == "colmap":
        photos = Path(e.get("images") or Path(e["colmap"]).parent.parent / "images")
        kwargs["colmap_model"] = Path(e["colmap"])
    else:
        photos = Path(e["photos"])
    if e.get("sfm") and hasattr(phone, "SfMOptions"):
        kwargs["options"] = phone.SfMOptions(**dict(e["sfm"]))
    try:
        return load(photos, out, **kwargs)
    except TexmorphError as err:
        raise TexmorphError(f"{name}: {err}") from None
    except Exception as err:  # noqa: BLE001 - any failure of this entry is this entry's error
        raise TexmorphError(f"{name}: phone capture failed ({type(err).__name__}: {err})") from None


#: a phone capture's metadata that a method may not see: where the photos (held-out ones too) are
_PHONE_PRIVATE_META = ("photos", "colmap_model")


def add_phone_pairs(out: Path, phone_pairs: list, resolution: tuple[int, int]) -> None:
    """Phone pairs: nobody can photograph A from B's cameras, so the evaluation cameras are
    each capture's own held-out photos (its ``transforms_test.json``): ``a-<k>`` with A's
    photo in ``eval/source/`` (endpoint t = 0) and ``b-<k>`` with B's in ``eval/target/``
    (t = 1), cropped and resized to the split's resolution (:func:`crop_to_resolution`).
    The ``source/`` and ``target/`` captures keep the training views only, so that no
    method can see a held-out photo (docs/phone_captures.md, "Scoring phone pairs"); the
    COLMAP model (which registered the held-out photos too) and the metadata that names
    the photos' folder go to ``truth/<role>/``."""
    import json

    from texmorph.types import TRUTH_FOLDER

    doc = json.loads((out / "split.json").read_text())
    for p, src, tgt in phone_pairs:
        proot = out / p["id"]
        cats, cams = [], {}
        for role, cap, prefix in (("source", src, "a"), ("target", tgt, "b")):
            separate_truth(
                Path(cap.root),
                proot / role,
                proot / TRUTH_FOLDER / role,
                public=lambda m: {k: v for k, v in m.items() if k not in _PHONE_PRIVATE_META},
                skip=("transforms_test.json", "test"),
            )
            cats.append(str(cap.meta.get("category", category_of(p[role]))))
            held_out = Path(cap.root) / "transforms_test.json"
            if not held_out.is_file():
                raise TexmorphError(
                    f"pair {p['id']}: the {role} phone capture has no held-out photos "
                    "(transforms_test.json), so the pair could not be scored"
                )
            frames = json.loads(held_out.read_text())["frames"]
            for k, f in enumerate(frames):
                cid = f"{prefix}-{k:02d}"
                cams[cid] = _phone_eval_view(Path(cap.root), f, resolution, proot / "eval" / role / f"{cid}.png")
        write_json(proot / "eval" / "cameras.json", {"camera_convention": "opengl", "cameras": cams})
        doc["pairs"].append(
            {
                "id": p["id"],
                "category": cats,
                "group": p["group"],
                "kind": "phone",
                "source_object": object_id(p["source"]),
                "target_object": object_id(p["target"]),
            }
        )
    write_json(out / "split.json", doc)


def crop_to_resolution(rgba: Any, camera: Any, resolution: tuple[int, int]) -> tuple[Any, Any]:
    """Crop a photo to the split's aspect ratio around the projection of the origin (the
    object's centre), clamped to the photo, and resize it (area averaging of premultiplied
    colour) to ``resolution`` = (W, H); the camera moves with it:
    ``fl' = fl * W / crop_w``, ``c' = (c - crop_origin) * W / crop_w``.

    ``rgba``: float [h, w, 4] straight alpha; returns (rgba [H, W, 4], Camera).
    """
    import numpy as np

    from texmorph.imageops import resize_rgba
    from texmorph.types import Camera

    W, H = resolution
    h, w = rgba.shape[:2]
    scale = min(w / W, h / H)
    cw, ch = W * scale, H * scale
    u, v = camera.project(np.zeros((1, 3)))[0]
    x0 = float(np.clip(u - cw / 2, 0, w - cw))
    y0 = float(np.clip(v - ch / 2, 0, h - ch))
    xi, yi = int(round(x0)), int(round(y0))
    cwi, chi = min(w - xi, int(round(cw))), min(h - yi, int(round(ch)))
    small = resize_rgba(rgba[yi : yi + chi, xi : xi + cwi], W, H)
    sx, sy = W / cwi, H / chi
    cam = Camera(W, H, camera.fx * sx, camera.fy * sy, (camera.cx - xi) * sx, (camera.cy - yi) * sy, camera.c2w)
    return small, cam


def _phone_eval_view(root: Path, frame: dict, resolution: tuple[int, int], dest: Path) -> dict:
    from texmorph.imageio import png_size, read_rgba, write_rgba
    from texmorph.types import Camera

    path = root / frame["file_path"]
    if path.suffix == "":
        path = path.with_suffix(".png")
    w, h = png_size(path)
    cam = Camera.from_nerf({"w": w, "h": h, **frame}, frame["transform_matrix"])
    img, cam = crop_to_resolution(read_rgba(path), cam, resolution)
    write_rgba(dest, img)
    return cam.to_json()
