"""The object cache: what one object's renders are keyed by, and rendering one object into its entry.

Rendered objects go to a persistent cache, ``<data>/cache/objects/<key>/`` (``<data>``
is the folder holding ``splits/``; ``$TEXMORPH_OBJECT_CACHE`` overrides it), keyed by a
sha256 of everything that determines the files (object recipe, generator version or
mesh bytes, render settings, cameras, variant, Mitsuba version). An entry is written
under a temporary name and renamed when complete, so a killed build leaves only
finished objects behind and the next build resumes from them. :func:`render_object` is
what every render backend (:mod:`texmorph_datasets.render_exec`) runs, in this process,
in a render worker process or in a Ray task.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
import uuid
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

from texmorph.errors import TexmorphError

from .capture_io import write_json
from .recipes import LICENCE, ObjectRecipe, ScanRecipe, SplitRecipe

__all__ = [
    "ObjectJob",
    "ENV_CACHE",
    "CACHE_VERSION",
    "cache_dir_for",
    "object_key",
    "make_jobs",
    "cached_meta",
    "entry_intact",
    "init_worker",
    "render_object",
]

ENV_CACHE = "TEXMORPH_OBJECT_CACHE"
CACHE_VERSION = "1"


def cache_dir_for(out: Path) -> Path:
    """The object cache for a split built into ``out`` (a temporary folder under ``<data>/splits``)."""
    env = os.environ.get(ENV_CACHE)
    if env:
        return Path(env).expanduser()
    for parent in Path(out).resolve().parents:
        if parent.name == "splits":
            return parent.parent / "cache" / "objects"
    from texmorph.splits import data_dir

    return data_dir() / "cache" / "objects"


@dataclass(frozen=True)
class ObjectJob:
    """One object to render: what it is, how, from where, and where its cache entry goes."""

    obj: Any  # ObjectRecipe | ScanRecipe
    settings: Any  # RenderSettings
    inputs: tuple  # input Cameras
    evals: tuple  # eval Cameras
    write_depth: bool
    write_normals: bool
    write_exr: bool
    key: str
    entry: str  # cache entry folder
    extra_meta: tuple = ()  # (key, value) pairs merged into the capture metadata (e.g. attribution)


def _object_descriptor(obj: Any) -> dict[str, Any]:
    """What identifies an object's own content in its cache key (a scan: the bytes of its files)."""
    if isinstance(obj, ObjectRecipe):
        from .shapes import generator_version

        version = generator_version(obj.category)
        doc = {"kind": "synthetic", "category": obj.category, "seed": obj.seed, "generator_version": version}
        if obj.yaw_deg:
            doc["yaw_deg"] = obj.yaw_deg
        return doc
    if isinstance(obj, ScanRecipe):
        from .scan import LOADER_VERSION, content_hash, find_mesh

        mesh = find_mesh(obj.path)
        files = sorted(
            p
            for p in mesh.parent.iterdir()
            if p.is_file()
            and p.suffix.lower() in (".obj", ".mtl", ".png", ".jpg", ".jpeg", ".glb", ".gltf", ".ply", ".bin")
        )
        tex_dir = mesh.parent.parent / "materials" / "textures"
        if tex_dir.is_dir():
            files += sorted(tex_dir.iterdir())
        return {
            "kind": "scan",
            "category": obj.category,
            "up": obj.up,
            "yaw_deg": obj.yaw_deg,
            "loader_version": LOADER_VERSION,
            "content": content_hash(*files),
        }
    raise TexmorphError(f"unknown object recipe {obj!r}")


def object_key(obj: Any, settings: Any, inputs: Sequence, evals: Sequence, flags: dict[str, bool]) -> str:
    """sha256 of everything that determines an object's rendered files."""
    from importlib.metadata import version

    doc = {
        "cache": CACHE_VERSION,
        "object": _object_descriptor(obj),
        "settings": settings.to_json(),
        "mitsuba": version("mitsuba"),
        "flags": flags,
        "inputs": [c.to_json() for c in inputs],
        "evals": {c.id: c.to_json() for c in evals},
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:32]


def make_jobs(
    objects: Sequence[Any], recipe: SplitRecipe, settings: Any, inputs: Sequence, evals: Sequence, cache: Path
) -> list[ObjectJob]:
    """One job per object, each with its cache key and entry folder under ``cache``."""
    flags = {"depth": recipe.write_depth, "normals": recipe.write_normals, "exr": recipe.write_exr}
    jobs = []
    for obj in objects:
        key = object_key(obj, settings, inputs, evals, flags)
        jobs.append(
            ObjectJob(
                obj,
                settings,
                tuple(inputs),
                tuple(evals),
                recipe.write_depth,
                recipe.write_normals,
                recipe.write_exr,
                key,
                str(cache / key),
            )
        )
    return jobs


def entry_intact(entry: Path) -> bool:
    """Whether a cache entry's files match the ``files.sha256`` written with it (entries of
    before that manifest are trusted)."""
    from texmorph.splits import FILES_MANIFEST, damaged_files

    if not (entry / FILES_MANIFEST).is_file():
        return True
    return not any(damaged_files(entry).values())


def cached_meta(entry: Path) -> dict[str, Any] | None:
    """A finished, intact entry's object metadata; None when it must be rendered (again)."""
    if (entry / "object.json").is_file() and entry_intact(entry):
        return json.loads((entry / "object.json").read_text())
    return None


# --- one object, in whichever process renders it ------------------------------------------

_QUEUE = None  # progress sink in a worker process: put((object id, views done, views))


def init_worker(choice: Any, threads: int, queue: Any) -> None:
    """A render worker's start: reuse the parent's variant choice (no probe), limit Dr.Jit threads."""
    global _QUEUE
    from .render import variant as var

    var.use_choice(choice)
    if choice.llvm_path:
        os.environ[var.ENV_LLVM] = choice.llvm_path
    var.activate(choice.variant)
    import drjit as dr

    dr.set_thread_count(max(1, int(threads)))
    _QUEUE = queue


def _load_object(obj: Any):
    """(mesh, shape or None, metadata) for a recipe."""
    if isinstance(obj, ObjectRecipe):
        from .shapes import make

        shape = make(obj.category, obj.seed)
        meta = {
            "object": obj.id,
            "category": obj.category,
            "seed": obj.seed,
            "kind": "synthetic",
            "generator": shape.generator,
            "generator_version": shape.generator_version,
            "licence": LICENCE,
        }
        if obj.yaw_deg:
            import numpy as np

            a = np.radians(obj.yaw_deg)
            rot = np.eye(4)
            rot[:2, :2] = [[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]]
            shape.mesh.apply_transform(rot)  # the GT mesh, renders and parts turn together
            meta["yaw_deg"] = obj.yaw_deg
        return shape.mesh, shape, meta
    from .scan import load_textured_mesh

    so = load_textured_mesh(obj.path, obj.up, obj.yaw_deg)
    meta = {
        "object": obj.id,
        "category": obj.category,
        "kind": "scan",
        "source": str(so.source.name),
        "up": obj.up,
        "yaw_deg": obj.yaw_deg,
        "licence": _licence_of(so.attribution),
        "attribution": so.attribution,
    }
    return so.mesh, None, meta


def _licence_of(lines: list[str]) -> str:
    """The licence a scan's attribution lines name (``Licence: ...``)."""
    for ln in lines:
        if ln.lower().startswith("licence") or ln.lower().startswith("license"):
            return ln.split(":", 1)[-1].strip()
    return "see attribution"


def _set_aside_damaged(entry: Path) -> None:
    """Remove a finished entry whose files no longer match its manifest: a split's files are hard
    links into it, so damage done through a split shows here, and is repaired by rendering again."""
    aside = entry.parent / f".{entry.name}.damaged-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    try:
        os.replace(entry, aside)
    except OSError:
        pass
    shutil.rmtree(aside, ignore_errors=True)


def _render_views(job: ObjectJob, mesh: Any) -> tuple[list, float]:
    """Every view of a job (inputs, then evaluations) in one loaded scene; (results, seconds)."""
    from .render import ObjectRenderer

    renderer = ObjectRenderer(mesh, job.settings)
    cams = list(job.inputs) + list(job.evals)
    results = []
    t0 = time.perf_counter()
    for k, cam in enumerate(cams):
        results.append(renderer.render(cam, index=k))
        if _QUEUE is not None:
            _QUEUE.put((job.obj.id, k + 1, len(cams)))
    return results, time.perf_counter() - t0


def _write_entry(tmp: Path, job: ObjectJob, mesh: Any, shape: Any, meta: dict, results: list, seconds: float) -> dict:
    """Write an entry's capture, evaluation images, ``object.json`` and manifest into ``tmp``."""
    from texmorph.imageio import write_rgba
    from texmorph.splits import write_files_manifest

    from .capture_io import write_capture

    n_in = len(job.inputs)
    rs = results[:n_in]
    write_capture(
        tmp / "capture",
        list(job.inputs),
        [r.rgba for r in rs],
        meta,
        depths=[r.depth for r in rs] if job.write_depth else None,
        shape=shape,
        normals=[r.normals for r in rs] if job.write_normals else None,
        linear=[r.linear for r in rs] if job.write_exr else None,
        mesh=mesh if shape is None else None,
    )
    for cam, r in zip(job.evals, results[n_in:]):
        write_rgba(tmp / "eval" / f"{cam.id}.png", r.rgba)
    info = {
        **meta,
        "faces": int(len(mesh.faces)),
        "key": job.key,
        "parts": list(shape.labels) if shape is not None else [],
        "render_seconds": round(seconds, 3),
        "views": len(results),
    }
    write_json(tmp / "object.json", info)
    write_files_manifest(tmp)
    _read_only(tmp)
    return info


def render_object(job: ObjectJob) -> dict[str, Any]:
    """Render one object into its cache entry (atomically); returns the object's metadata."""
    entry = Path(job.entry)
    if (entry / "object.json").is_file():
        if entry_intact(entry):
            return json.loads((entry / "object.json").read_text())
        _set_aside_damaged(entry)
    mesh, shape, meta = _load_object(job.obj)
    meta.update(dict(job.extra_meta))
    results, seconds = _render_views(job, mesh)
    tmp = entry.parent / f".{entry.name}.partial-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    try:
        info = _write_entry(tmp, job, mesh, shape, meta, results, seconds)
        try:
            os.replace(tmp, entry)
        except OSError:  # another build finished the same entry first: keep theirs
            if not (entry / "object.json").is_file():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return info


def _read_only(folder: Path) -> None:
    """Drop the write bits of every file of a cache entry: a split's files are hard links to
    them, so an edit through a split would otherwise change the cache (and every split that
    links the entry). A user other than root then cannot write them; root can, and a build
    still notices such damage from the entry's files.sha256 (docs/datasets.md, Integrity)."""
    import stat

    for f in folder.rglob("*"):
        if f.is_file() and not f.is_symlink():
            os.chmod(f, stat.S_IMODE(f.stat().st_mode) & ~0o222)
