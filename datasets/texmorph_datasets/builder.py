"""Build a split folder from a :class:`~texmorph_datasets.recipes.SplitRecipe`.

Each object (procedural or scanned) is loaded into Mitsuba once and rendered from all its
views (input views, then evaluation views) by one worker; objects are spread over a pool
of worker processes (``$TEXMORPH_BUILD_WORKERS``, default: the number of CPU cores, at
most 2), each given ``cores / workers`` Dr.Jit threads so they do not oversubscribe.

Rendered objects go to a persistent cache, ``<data>/cache/objects/<key>/`` (``<data>``
is the folder holding ``splits/``; ``$TEXMORPH_OBJECT_CACHE`` overrides it), keyed by a
sha256 of everything that determines the files (object recipe, generator version or
mesh bytes, render settings, cameras, variant, Mitsuba version). An entry is written
under a temporary name and renamed when complete, so a killed build leaves only
finished objects behind and the next build resumes from them. The split folder is then
assembled from the cache (hard links where possible). The output is a pure function of
the recipe, the Mitsuba variant and the Mitsuba version (all recorded in ``split.json``).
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
from typing import Any, Callable, Sequence

from texmorph.errors import TexmorphError, WorkerError

from .capture_io import DEPTH_UNIT, write_json
from .recipes import LICENCE, ObjectRecipe, ScanRecipe, SplitRecipe

__all__ = [
    "build_synthetic_split",
    "render_settings_for",
    "cache_dir_for",
    "object_key",
    "render_objects",
    "write_split",
    "separate_truth",
    "PUBLIC_META",
    "ENV_WORKERS",
    "ENV_CACHE",
    "CACHE_VERSION",
    "ObjectJob",
    "init_worker",
    "render_object",
    "make_jobs",
]

ENV_WORKERS = "TEXMORPH_BUILD_WORKERS"
ENV_CACHE = "TEXMORPH_OBJECT_CACHE"
CACHE_VERSION = "1"
Progress = Callable[[float, float, str], None]


def render_settings_for(recipe: SplitRecipe, variant: str | None = None):
    """The recipe's RenderSettings with the Mitsuba variant resolved (without importing Mitsuba)."""
    from .render import STUDIO, RenderSettings, choose_variant

    return RenderSettings(
        spp=recipe.spp,
        seed=recipe.seed,
        max_depth=recipe.max_depth,
        lighting=STUDIO,
        variant=variant or choose_variant().variant,
    )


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


# --- workers --------------------------------------------------------------------------------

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
    for ln in lines:
        if ln.lower().startswith("licence") or ln.lower().startswith("license"):
            return ln.split(":", 1)[-1].strip()
    return "see attribution"


def _entry_intact(entry: Path) -> bool:
    """Whether a cache entry's files match the ``files.sha256`` written with it (entries of
    before that manifest are trusted)."""
    from texmorph.splits import FILES_MANIFEST, damaged_files

    if not (entry / FILES_MANIFEST).is_file():
        return True
    return not any(damaged_files(entry).values())


def render_object(job: ObjectJob) -> dict[str, Any]:
    """Render one object into its cache entry (atomically); returns the object's metadata."""
    from texmorph.imageio import write_rgba

    from .capture_io import write_capture
    from .render import ObjectRenderer

    entry = Path(job.entry)
    if (entry / "object.json").is_file():
        if _entry_intact(entry):
            return json.loads((entry / "object.json").read_text())
        # a split's files are hard links into this entry: damage done through a split shows here,
        # and is repaired by rendering the object again
        aside = entry.parent / f".{entry.name}.damaged-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        try:
            os.replace(entry, aside)
        except OSError:
            pass
        shutil.rmtree(aside, ignore_errors=True)
    mesh, shape, meta = _load_object(job.obj)
    meta.update(dict(job.extra_meta))
    renderer = ObjectRenderer(mesh, job.settings)
    cams = list(job.inputs) + list(job.evals)
    results = []
    t0 = time.perf_counter()
    for k, cam in enumerate(cams):
        results.append(renderer.render(cam, index=k))
        if _QUEUE is not None:
            _QUEUE.put((job.obj.id, k + 1, len(cams)))
    seconds = time.perf_counter() - t0
    tmp = entry.parent / f".{entry.name}.partial-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    n_in = len(job.inputs)
    try:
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
            "views": len(cams),
        }
        write_json(tmp / "object.json", info)
        from texmorph.splits import write_files_manifest

        write_files_manifest(tmp)
        _read_only(tmp)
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


def _workers(n_jobs: int) -> int:
    env = os.environ.get(ENV_WORKERS, "").strip()
    if env:
        try:
            return max(1, int(env))
        except ValueError:
            raise TexmorphError(f"{ENV_WORKERS} must be an integer, got {env!r}") from None
    return max(1, min(2, os.cpu_count() or 1, n_jobs))


def render_objects(jobs: list[ObjectJob], progress: Progress, views: int) -> dict[str, Any]:
    """Render every job not in the cache (in a process pool when there is more than one);
    returns ``{object id: metadata or Exception}``; progress counts views."""
    total = float(len(jobs) * views)
    done_views: dict[str, int] = {}
    results: dict[str, Any] = {}
    todo = []
    for job in jobs:
        ent = Path(job.entry)
        if (ent / "object.json").is_file() and _entry_intact(ent):
            results[job.obj.id] = json.loads((ent / "object.json").read_text())
            done_views[job.obj.id] = views
            progress(sum(done_views.values()), total, f"{job.obj.id}: cached")
        else:
            if (ent / "object.json").is_file():
                progress(sum(done_views.values()), total, f"{job.obj.id}: cached renders damaged, rendering again")
            todo.append(job)
    if not todo:
        return results
    Path(todo[0].entry).parent.mkdir(parents=True, exist_ok=True)
    from texmorph.executor import current_ray

    from .render import choose_variant

    choice = choose_variant()
    cluster = current_ray()
    if cluster is not None:  # `build --executor ray`: one task per object, on the cluster's workers
        for oid, res in _run_on_ray(cluster, todo, choice):
            results[oid] = res
            done_views[oid] = views
            progress(
                sum(done_views.values()),
                total,
                f"{oid}: {'FAILED' if isinstance(res, Exception) else 'rendered'} (ray)",
            )
        return results
    workers = min(_workers(len(todo)), len(todo))
    if workers <= 1:
        for job in todo:
            try:
                results[job.obj.id] = render_object(job)
            except Exception as e:  # noqa: BLE001 - reported per object
                results[job.obj.id] = e
            done_views[job.obj.id] = views
            progress(sum(done_views.values()), total, f"{job.obj.id}: rendered")
        return results
    threads = max(1, (os.cpu_count() or 1) // workers)
    for event in _run_workers(todo, workers, choice, threads):
        kind, oid = event[0], event[1]
        if kind == "progress":
            done_views[oid] = event[2]
            progress(sum(done_views.values()), total, f"{oid} view {event[2]}/{event[3]}")
            continue
        results[oid] = event[2]
        done_views[oid] = views
        progress(sum(done_views.values()), total, f"{oid}: {'rendered' if kind == 'done' else 'FAILED'}")
    return results


def _ray_render_task(job: ObjectJob, choice: Any) -> dict[str, Any]:
    """One object's renders on a Ray worker (one CPU: one Dr.Jit thread)."""
    init_worker(choice, 1, None)
    return render_object(job)


def _run_on_ray(cluster: Any, jobs: list[ObjectJob], choice: Any):
    """Yield ``(object id, metadata or Exception)`` as the objects' Ray tasks finish (a
    :class:`~texmorph.executor.TaskLost` for those no node is left to run)."""
    from texmorph.executor import TaskLost

    options = {"num_cpus": 1.0}
    cluster.check_fits(options, "`build --executor ray`")
    refs = {
        cluster.submit(_ray_render_task, job, choice, options=options, name=f"render {job.obj.id}"): job.obj.id
        for job in jobs
    }
    try:
        while refs:
            for ref in cluster.wait(list(refs), timeout=1.0):
                oid = refs.pop(ref)
                try:
                    yield oid, cluster.result(ref)
                except Exception as e:  # noqa: BLE001 - reported per object, like a local failure
                    yield oid, e
            lost = cluster.placement_lost(options) if refs else ""
            if lost and not cluster.wait(list(refs), timeout=0):  # none came back meanwhile
                cluster.cancel(list(refs))
                for oid in list(refs.values()):
                    yield oid, TaskLost(lost)
                refs.clear()
    except BaseException:
        cluster.cancel(list(refs))
        raise


#: seconds a render worker has to exit once its input is closed, before it is killed
WORKER_EXIT_TIMEOUT_S = 60.0
#: the render worker's command line (None: ``python -m texmorph_datasets.render_worker``); tests swap it
WORKER_ARGV: Sequence[str] | None = None


def _run_workers(jobs: list[ObjectJob], workers: int, choice: Any, threads: int):
    """Yield ``("progress", id, k, n)``, ``("done", id, meta)`` and ``("error", id, exc)`` from
    ``workers`` render-worker subprocesses that take jobs from one shared queue."""
    import base64
    import pickle
    import queue as queue_mod
    import subprocess
    import sys
    import threading

    todo: queue_mod.Queue = queue_mod.Queue()
    for job in jobs:
        todo.put(job)
    events: queue_mod.Queue = queue_mod.Queue()

    def enc(obj: Any) -> str:
        return base64.b64encode(pickle.dumps(obj)).decode() + "\n"

    def run_one() -> None:
        proc = subprocess.Popen(
            list(WORKER_ARGV or [sys.executable, "-m", "texmorph_datasets.render_worker"]),
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            bufsize=1,
        )
        current = None
        try:
            proc.stdin.write(enc((choice, threads)))
            proc.stdin.flush()
            ready = proc.stdout.readline()
            if not ready:
                raise WorkerError(f"render worker exited at start-up (status {proc.wait()})")
            while True:
                try:
                    current = todo.get_nowait()
                except queue_mod.Empty:
                    break
                proc.stdin.write(enc(current))
                proc.stdin.flush()
                while True:
                    line = proc.stdout.readline()
                    if not line:
                        raise WorkerError(f"render worker died while rendering {current.obj.id} (status {proc.wait()})")
                    msg = json.loads(line)
                    if "progress" in msg:
                        events.put(("progress", *msg["progress"]))
                    elif "done" in msg:
                        events.put(("done", msg["done"], msg["meta"]))
                        break
                    elif "error" in msg:
                        # as in one process: the object's bad input a TexmorphError, anything else a plain error
                        kind = TexmorphError if msg.get("bad_input") else RuntimeError
                        events.put(("error", msg["error"], kind(msg["message"])))
                        break
                current = None
            proc.stdin.write("\n")
            proc.stdin.flush()
        except Exception as e:  # noqa: BLE001 - the job (or all left) fail, the build reports them
            if current is not None:
                events.put(("error", current.obj.id, e))
        finally:
            try:
                try:
                    proc.stdin.close()
                except OSError:
                    pass
                try:  # a worker that does not end when its input does is killed, not waited for forever
                    proc.wait(timeout=WORKER_EXIT_TIMEOUT_S)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait()
            finally:  # the consumer loop counts these: one per worker, whatever happened
                events.put(("exit", None))

    threads_ = [threading.Thread(target=run_one, daemon=True) for _ in range(workers)]
    for t in threads_:
        t.start()
    alive = workers
    while alive:
        ev = events.get()
        if ev[0] == "exit":
            alive -= 1
            continue
        yield ev
    while not todo.empty():  # every worker died: the rest failed
        job = todo.get_nowait()
        yield ("error", job.obj.id, WorkerError("no render worker left"))


def _link_tree(src: Path, dst: Path) -> None:
    """Copy a folder as hard links (a plain copy across file systems)."""

    def link(s: str, d: str) -> None:
        try:
            os.link(s, d)
        except OSError:
            shutil.copy2(s, d)

    shutil.copytree(src, dst, copy_function=link)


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


def _link_file(src: Path, dst: Path) -> None:
    dst.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def make_jobs(
    objects: Sequence[Any], recipe: SplitRecipe, settings: Any, inputs: Sequence, evals: Sequence, cache: Path
) -> list[ObjectJob]:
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


def write_split(
    recipe: SplitRecipe,
    out: Path,
    pairs: Sequence[Any],
    jobs_by_id: dict[str, ObjectJob],
    meta_by_id: dict[str, dict],
    settings: Any,
    inputs: Sequence,
    evals: Sequence,
    extra: dict[str, Any] | None = None,
) -> None:
    """Assemble ``out`` from cache entries: per pair source/target captures and eval images."""
    import numpy as np
    from importlib.metadata import version

    from .cameras import companion_view_pairs, min_separation_deg

    from texmorph.types import SPLIT_FORMAT_VERSION, TRUTH_FOLDER

    for pair in pairs:
        proot = out / pair.id
        for role, obj in (("source", pair.source), ("target", pair.target)):
            ent = Path(jobs_by_id[obj.id].entry)
            separate_truth(ent / "capture", proot / role, proot / TRUTH_FOLDER / role)
            _link_tree(ent / "eval", proot / "eval" / role)
        view_pairs = companion_view_pairs([c.id for c in evals])
        write_json(
            proot / "eval" / "cameras.json",
            {
                "camera_convention": "opengl",
                "cameras": {c.id: c.to_json() for c in evals},
                **({"view_pairs": [list(vp) for vp in view_pairs]} if view_pairs else {}),
            },
        )
    separation = min_separation_deg(np.array([c.position for c in inputs]), np.array([c.position for c in evals]))
    used = dict.fromkeys(o.id for p in pairs for o in (p.source, p.target))
    objects_meta = {
        oid: {k: v for k, v in meta_by_id[oid].items() if k not in ("key", "render_seconds", "views")} for oid in used
    }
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
        "render": {
            **settings.to_json(),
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
        },
        "licence": LICENCE if licences == [LICENCE] else "; ".join(x for x in licences if x),
    }
    if attribution:
        doc["attribution"] = attribution
    if extra:
        doc.update(extra)
    write_json(out / "split.json", doc)


def render_failure(failed: dict[str, Exception]) -> Exception:
    """The error of a build whose objects failed: bad input (exit 2) only when every failure was
    the input's fault, else an internal :class:`WorkerError` (exit 3) naming them all. A Ray task
    that did not come back (:class:`~texmorph.executor.TaskLost`) is a lost worker, not bad input."""
    from texmorph.executor import TaskLost

    text = "objects failed to render: " + "; ".join(f"{k}: {type(v).__name__}: {v}" for k, v in failed.items())
    bad_input = all(isinstance(v, TexmorphError) and not isinstance(v, TaskLost) for v in failed.values())
    return TexmorphError(text) if bad_input else WorkerError(text)


def build_synthetic_split(recipe: SplitRecipe, out: Path, progress: Progress) -> None:
    """Build a recipe's split into ``out`` (rendering through the object cache)."""
    from .cameras import input_and_eval_cameras

    out = Path(out)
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
    objects = list(dict.fromkeys(o for p in recipe.pairs for o in (p.source, p.target)))
    views = len(inputs) + len(evals)
    cache = cache_dir_for(out)
    jobs = make_jobs(objects, recipe, settings, inputs, evals, cache)
    progress(
        0, float(len(objects) * views), f"{len(objects)} objects x {views} views ({settings.variant}); cache {cache}"
    )
    results = render_objects(jobs, progress, views)
    failed = {oid: r for oid, r in results.items() if isinstance(r, Exception)}
    if failed:
        raise render_failure(failed)
    write_split(recipe, out, recipe.pairs, {j.obj.id: j for j in jobs}, results, settings, inputs, evals)
    total = float(len(objects) * views)
    progress(total, total, "done")
