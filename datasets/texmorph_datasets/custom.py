"""Custom splits from a pairs file: ``texmorph build --pairs FILE.yaml --name NAME``.

The YAML schema (docs/datasets.md has the full description and an example)::

    description: free text
    render: {resolution: 128, spp: 32, n_input: 24, n_eval: 8, ...}   # optional overrides
    times: [0, 0.25, 0.5, 0.75, 1]                                     # optional
    objects:                                                           # optional named entries
      bull: {gso: ../shared/assets/gso_bull, yaw: 90, category: cow}
    pairs:
      - {id: dog-bull, source: {procedural: dog, seed: 3}, target: bull}
      - {source: {mesh: spot/spot.obj, up: y, yaw: -90}, target: {photos: axe/images, masks: axe/masks}}

Object entries: ``procedural`` (+ ``seed``), ``gso`` (a Google Scanned Objects folder),
``mesh`` (any textured OBJ / GLB / PLY), ``photos`` (+ optional ``masks``) and ``colmap``
(+ ``images``; both through :mod:`texmorph_datasets.phone`). Relative paths are resolved
against the YAML file's folder. A bad entry (missing file, untextured mesh, unreadable
image, failed registration) is reported with the entry's name and recorded under
``failed_entries`` in ``split.json``; the other pairs still build. Only when no pair can
be built is it an error.
"""

from __future__ import annotations

import re
import shutil
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable

from texmorph.errors import TexmorphError, WorkerError

from .capture_io import write_json
from .recipes import ObjectRecipe, PairRecipe, ScanRecipe, SplitRecipe
from .recipes import MINI_RECIPE

__all__ = ["build_pairs_split", "parse_pairs_file", "RENDER_KEYS"]

Progress = Callable[[float, float, str], None]

#: render settings a pairs file (``render:``) or ``--set`` may override -> parser
RENDER_KEYS: dict[str, Callable[[Any], Any]] = {
    "resolution": lambda v: _resolution(v),
    "spp": int,
    "n_input": int,
    "n_eval": int,
    "max_depth": int,
    "seed": int,
    "radius": float,
    "fov_x_deg": float,
    "eval_elevation_deg": float,
    "eval_companion_deg": float,
    "depth": lambda v: _bool(v),
    "normals": lambda v: _bool(v),
    "exr": lambda v: _bool(v),
}
_FIELD = {"depth": "write_depth", "normals": "write_normals", "exr": "write_exr"}
_KINDS = ("procedural", "gso", "mesh", "photos", "colmap")


def _bool(v: Any) -> bool:
    if isinstance(v, bool):
        return v
    s = str(v).strip().lower()
    if s in ("1", "true", "yes", "on"):
        return True
    if s in ("0", "false", "no", "off"):
        return False
    raise TexmorphError(f"expected true or false, got {v!r}")


def _resolution(v: Any) -> tuple[int, int]:
    if isinstance(v, (list, tuple)) and len(v) == 2:
        return int(v[0]), int(v[1])
    s = str(v).lower()
    if "x" in s:
        w, h = s.split("x", 1)
        return int(w), int(h)
    return int(s), int(s)


def _slug(s: str) -> str:
    out = re.sub(r"[^a-z0-9_-]+", "-", s.lower()).strip("-_")
    return out or "object"


def _apply_render(recipe: SplitRecipe, items: dict[str, Any], origin: str) -> SplitRecipe:
    changes = {}
    for k, v in items.items():
        if k not in RENDER_KEYS:
            raise TexmorphError(f"{origin}: unknown render setting {k!r}; available: {', '.join(RENDER_KEYS)}")
        try:
            changes[_FIELD.get(k, k)] = RENDER_KEYS[k](v)
        except (TypeError, ValueError, TexmorphError) as e:
            raise TexmorphError(f"{origin}: bad value for {k!r}: {v!r} ({e})") from None
    return replace(recipe, **changes)


def parse_pairs_file(
    path: Path, name: str, overrides: dict[str, str] | None = None
) -> tuple[SplitRecipe, list[dict], list[dict]]:
    """(recipe without pairs, pair entries ``[{id, source, target, group}]`` with resolved object
    entries, entries that are already bad)."""
    import yaml

    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise TexmorphError(f"{path}: not valid YAML ({e})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("pairs"), list) or not doc["pairs"]:
        raise TexmorphError(f"{path}: expected a mapping with a non-empty 'pairs' list (see docs/datasets.md)")
    base = replace(MINI_RECIPE, id=name, pairs=(), description=str(doc.get("description", f"custom split {name}")))
    if "times" in doc:
        base = replace(base, times=tuple(float(t) for t in doc["times"]))
    base = _apply_render(base, dict(doc.get("render") or {}), f"{path}: render")
    base = _apply_render(base, dict(overrides or {}), "--set")
    named = dict(doc.get("objects") or {})
    root = path.parent
    pairs, bad = [], []
    seen: set[str] = set()
    for i, p in enumerate(doc["pairs"]):
        label = f"pairs[{i}]"
        if not isinstance(p, dict) or "source" not in p or "target" not in p:
            bad.append({"pair": label, "entry": p, "error": f"{label}: needs 'source' and 'target'"})
            continue
        ents = {}
        for role in ("source", "target"):
            e = p[role]
            ename = f"{label}.{role}"
            if isinstance(e, str):
                if e not in named:
                    ents[role] = {
                        "_error": f"{ename}: {e!r} is not an entry of 'objects' (have: {', '.join(named) or 'none'})",
                        "_name": e,
                    }
                    continue
                ename, e = e, named[e]
            if not isinstance(e, dict):
                ents[role] = {"_error": f"{ename}: expected a mapping with one of {', '.join(_KINDS)}", "_name": ename}
                continue
            e = dict(e)
            kinds = [k for k in _KINDS if k in e]
            if len(kinds) != 1:
                e["_error"] = f"{ename}: give exactly one of {', '.join(_KINDS)} (got {sorted(e)})"
            e["_kind"] = kinds[0] if kinds else None
            e["_name"] = ename
            for k in ("gso", "mesh", "photos", "masks", "colmap", "images"):
                if k in e and isinstance(e[k], str):
                    q = Path(e[k]).expanduser()
                    e[k] = str(q if q.is_absolute() else (root / q))
            ents[role] = e
        pid = p.get("id") or f"{_object_id(ents['source'])}-{_object_id(ents['target'])}"
        pid = _slug(str(pid))
        while pid in seen:
            pid += "-2"
        seen.add(pid)
        pairs.append(
            {
                "id": pid,
                "source": ents["source"],
                "target": ents["target"],
                "group": _slug(str(p.get("group", "custom"))),
            }
        )
    return base, pairs, bad


def _object_id(e: dict) -> str:
    if e.get("id"):
        return _slug(str(e["id"]))
    k = e.get("_kind")
    if k == "procedural":
        return f"{_slug(str(e['procedural']))}-s{int(e.get('seed', 0))}"
    if k in ("gso", "mesh", "photos", "colmap"):
        p = Path(str(e[k]))
        return _slug(p.stem if p.suffix else (p.name if p.name not in ("0", "sparse", "images") else p.parent.name))
    return _slug(str(e.get("_name", "object")))


def _category(e: dict) -> str:
    if e.get("category"):
        return str(e["category"])
    if e.get("_kind") == "procedural":
        return str(e["procedural"])
    return _object_id(e)


def _check_entry(e: dict) -> Any:
    """A recipe for a renderable entry (``ObjectRecipe`` / ``ScanRecipe``) or ``("phone", e)``;
    raises TexmorphError naming the entry when it is bad."""
    if "_error" in e:
        raise TexmorphError(e["_error"])
    name, kind = e["_name"], e["_kind"]
    if kind == "procedural":
        from .shapes import GENERATORS

        if e["procedural"] not in GENERATORS:
            raise TexmorphError(
                f"{name}: unknown procedural category {e['procedural']!r}; available: {', '.join(GENERATORS)}"
            )
        return ObjectRecipe(str(e["procedural"]), int(e.get("seed", 0)))
    if kind in ("gso", "mesh"):
        from .scan import load_textured_mesh

        p = Path(e[kind])
        if not p.exists():
            raise TexmorphError(f"{name}: {p} does not exist")
        try:
            load_textured_mesh(p, str(e.get("up", "z")), float(e.get("yaw", 0.0)))
        except TexmorphError as err:
            raise TexmorphError(f"{name}: {err}") from None
        return ScanRecipe(_object_id(e), str(p), _category(e), str(e.get("up", "z")), float(e.get("yaw", 0.0)))
    if kind in ("photos", "colmap"):
        p = Path(e[kind])
        if not p.exists():
            raise TexmorphError(f"{name}: {p} does not exist")
        return ("phone", e)
    raise TexmorphError(f"{name}: unknown entry kind")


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


def build_pairs_split(
    pairs_file: Path, name: str, out: Path, progress: Progress, overrides: dict[str, str] | None = None
) -> None:
    """The ``texmorph.builders`` entry point ``pairs``: build the pairs of ``pairs_file`` into ``out``."""
    from .builder import cache_dir_for, make_jobs, render_failure, render_objects, render_settings_for, write_split
    from .cameras import input_and_eval_cameras

    out = Path(out)
    recipe, entries, failed = parse_pairs_file(Path(pairs_file), name, overrides)
    failed = [dict(f, entry=_public(f.get("entry"))) for f in failed]
    checked: dict[int, Any] = {}
    ok_pairs = []
    for p in entries:
        errs = []
        for role in ("source", "target"):
            e = p[role]
            try:
                if id(e) not in checked:
                    checked[id(e)] = _check_entry(e)
                p[role + "_recipe"] = checked[id(e)]
            except TexmorphError as err:
                checked[id(e)] = err
                errs.append(str(err))
            if isinstance(checked[id(e)], TexmorphError) and str(checked[id(e)]) not in errs:
                errs.append(str(checked[id(e)]))
        if errs:
            failed.append(
                {"pair": p["id"], "error": "; ".join(errs), "entry": {r: _public(p[r]) for r in ("source", "target")}}
            )
            progress(0, 1, f"pair {p['id']} skipped: {'; '.join(errs)}")
        else:
            ok_pairs.append(p)
    # renderable objects go through the shared object cache; phone entries through the loader
    settings = render_settings_for(recipe)
    inputs, evals = input_and_eval_cameras(
        recipe.n_input,
        recipe.n_eval,
        recipe.resolution,
        recipe.radius,
        recipe.fov_x_deg,
        recipe.eval_elevation_deg,
        companion_deg=recipe.eval_companion_deg,
    )
    renderable = list(
        dict.fromkeys(r for p in ok_pairs for r in (p["source_recipe"], p["target_recipe"]) if not isinstance(r, tuple))
    )
    views = len(inputs) + len(evals)
    cache = cache_dir_for(out)
    jobs = make_jobs(renderable, recipe, settings, inputs, evals, cache) if renderable else []
    results = render_objects(jobs, progress, views) if jobs else {}
    bad_objects = {oid: r for oid, r in results.items() if isinstance(r, Exception)}
    from texmorph.executor import TaskLost

    dead = {oid: r for oid, r in bad_objects.items() if isinstance(r, (WorkerError, TaskLost))}
    if dead:  # a dead render worker (or lost Ray task) is no bad entry: the build stops (exit 3); a re-run resumes
        raise render_failure(dead)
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
                        phone_caps[key] = _load_phone(r[1], out / ".phone" / _object_id(r[1]), progress)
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
            failed.append(
                {"pair": p["id"], "error": "; ".join(errs), "entry": {r: _public(p[r]) for r in ("source", "target")}}
            )
            progress(0, 1, f"pair {p['id']} failed: {'; '.join(errs)}")
            continue
        if caps:
            phone_pairs.append((p, caps.get("source"), caps.get("target")))
        else:
            built.append(
                PairRecipe(
                    p["id"],
                    p["source_recipe"],
                    p["target_recipe"],
                    p["group"],
                    "scan" if "scan" in (p["source_recipe"].kind, p["target_recipe"].kind) else "synthetic",
                )
            )
    if not built and not phone_pairs:
        raise TexmorphError(
            f"no pair of {pairs_file} could be built:\n  " + "\n  ".join(f"{f['pair']}: {f['error']}" for f in failed)
        )
    extra: dict[str, Any] = {"failed_entries": failed, "pairs_file": str(Path(pairs_file).name)}
    recipe = replace(recipe, pairs=tuple(built))
    write_split(recipe, out, built, {j.obj.id: j for j in jobs}, results, settings, inputs, evals, extra)
    if phone_pairs:
        add_phone_pairs(out, phone_pairs, recipe.resolution)
    shutil.rmtree(out / ".phone", ignore_errors=True)
    for f in failed:
        progress(1, 1, f"FAILED {f['pair']}: {f['error']}")


def _public(e: Any) -> Any:
    if isinstance(e, dict):
        return {k: v for k, v in e.items() if not k.startswith("_")}
    return e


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

    from .builder import separate_truth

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
            cats.append(str(cap.meta.get("category", _category(p[role]))))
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
                "source_object": _object_id(p["source"]),
                "target_object": _object_id(p["target"]),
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
