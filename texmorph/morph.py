"""`texmorph morph SOURCE TARGET --out DIR`: a morph of your own two objects, as a video.

SOURCE and TARGET are each a capture folder (NeRF-synthetic layout, ``transforms_train.json``)
or anything ``texmorph build --pairs`` accepts, written as a path (a textured mesh file, a
Google Scanned Objects folder, a folder of photos) or as ``procedural:CATEGORY[:SEED]``.
Objects that are not captures yet are rendered (or registered with pycolmap) into a
custom split first, through the same builder as ``build --pairs``.

Output::

    DIR/morph.mp4           orbit-and-morph: the camera circles the object once while t goes 0 -> 1
    DIR/frames/<i>.png      the video's frames (straight-alpha RGBA)
    DIR/strip.png           the morph at --ply-steps times from one camera, side by side
    DIR/geometry/<k>.ply    the method's geometry at t_k (if it exports geometry)
    DIR/gaussians/<k>.ply   the method's Gaussians at t_k (if it exports them)
    DIR/viewer.html         the Gaussians and mesh over t in 3D, one file (if either was written; docs/viewer.md)
    DIR/morph.json          what was run: method, config, inputs, times, stage seconds
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .errors import TexmorphError
from .imageio import write_rgba
from .method import MethodInputs, MethodSpec
from .pairrun import check_frame
from .types import Camera, Capture

__all__ = ["object_entry", "resolve_captures", "orbit_cameras", "run_morph"]

_MESH_SUFFIXES = (".obj", ".glb", ".gltf", ".ply", ".off", ".stl")
_IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".heic")


def object_entry(arg: str) -> dict[str, Any] | None:
    """The ``build --pairs`` object entry for a command-line argument, or None when the
    argument is already a capture folder."""
    if arg.startswith("procedural:"):
        parts = arg.split(":")
        if len(parts) not in (2, 3) or not parts[1]:
            raise TexmorphError(f"expected procedural:CATEGORY[:SEED], got {arg!r}")
        seed = parts[2] if len(parts) == 3 else "0"
        if not (seed.isascii() and seed.isdigit()):
            raise TexmorphError(
                f"expected procedural:CATEGORY[:SEED] with SEED a whole number >= 0, got seed {seed!r} in {arg!r}"
            )
        return {"procedural": parts[1], "seed": int(seed)}
    p = Path(arg).expanduser()
    if not p.exists():
        raise TexmorphError(
            f"{arg}: no such file or folder (expected a capture folder, a mesh file, a GSO folder, "
            "a folder of photos, or procedural:CATEGORY[:SEED])"
        )
    if p.is_dir() and (p / "transforms_train.json").is_file():
        return None
    if p.is_file() and p.suffix.lower() in _MESH_SUFFIXES:
        return {"mesh": str(p.resolve())}
    if p.is_dir() and ((p / "meshes" / "model.obj").is_file() or (p / "model.obj").is_file()):
        return {"gso": str(p.resolve())}
    if p.is_dir():
        images = p / "images" if (p / "images").is_dir() else p
        if any(f.suffix.lower() in _IMAGE_SUFFIXES for f in images.iterdir()):
            entry: dict[str, Any] = {"photos": str(images.resolve())}
            if (p / "masks").is_dir():
                entry["masks"] = str((p / "masks").resolve())
            return entry
    raise TexmorphError(
        f"{arg}: not a capture folder (no transforms_train.json), not a mesh file "
        f"({', '.join(_MESH_SUFFIXES)}), not a GSO folder (meshes/model.obj) and not a folder of "
        "photos"
    )


def _object_capture(
    entry: dict[str, Any], data: Path, progress: Callable[[float, float, str], None], render: dict[str, Any]
) -> Capture:
    """Render (or register) one object through the ``build --pairs`` builder, cached by content."""
    import yaml

    from .splits import build_custom_split, custom_split_dir
    from .types import Split

    doc = {
        "description": f"texmorph morph input {entry}",
        "render": render,
        "pairs": [{"id": "object", "source": entry, "target": entry}],
    }
    name = "morph-" + hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:12]
    root = custom_split_dir(name, data)
    if not (root / "split.json").is_file():
        work = data / "morph-inputs"
        work.mkdir(parents=True, exist_ok=True)
        pairs_file = work / f"{name}.yaml"
        pairs_file.write_text(yaml.safe_dump(doc, sort_keys=False))
        root = build_custom_split(pairs_file, name, data, progress)
    split = Split.load(root)
    if not split.pairs:
        raise TexmorphError(f"could not prepare {entry} (see failed_entries in {root / 'split.json'})")
    return split.pairs[0].source


def resolve_captures(
    source: str,
    target: str,
    data: Path,
    progress: Callable[[float, float, str], None],
    render: dict[str, Any] | None = None,
) -> tuple[Capture, Capture]:
    """(capture A, capture B) for two command-line objects (module docstring): capture folders
    as they are, anything else rendered at 128x128 from 24 views (``render`` overrides)."""
    settings = {"resolution": 128, "n_input": 24, "n_eval": 8, **(render or {})}
    caps = []
    for arg in (source, target):
        entry = object_entry(arg)
        caps.append(Capture.load(arg) if entry is None else _object_capture(entry, data, progress, settings))
    return caps[0], caps[1]


def orbit_cameras(
    n: int, size: int, elevation_deg: float = 20.0, radius: float = 2.7, fov_x_deg: float = 45.0
) -> list[Camera]:
    """``n`` cameras on one turn around +Z, looking at the origin."""
    el = math.radians(elevation_deg)
    cams = []
    for i in range(n):
        a = 2 * math.pi * i / max(1, n)
        eye = [radius * math.cos(el) * math.cos(a), radius * math.cos(el) * math.sin(a), radius * math.sin(el)]
        cams.append(Camera.look_at(eye, width=size, height=size, fov_x_deg=fov_x_deg, id=f"orbit{i:03d}"))
    return cams


def _over(img: np.ndarray, bg: tuple[float, float, float]) -> np.ndarray:
    from .imageops import over_background

    return over_background(img, bg)


def run_morph(
    spec: MethodSpec,
    config: Any,
    source: Capture,
    target: Capture,
    out: Path,
    *,
    frames: int = 96,
    size: int = 256,
    steps: int = 11,
    background: tuple[float, float, float] = (1.0, 1.0, 1.0),
    fps: int = 24,
    show_progress: bool = True,
    inputs_desc: dict[str, str] | None = None,
) -> dict[str, Any]:
    """Prepare ``spec`` on (source, target), then write the files of the module docstring."""
    if spec.track != "multiview":
        raise TexmorphError(
            f"method {spec.id!r} is on the {spec.track} track: it needs ground-truth endpoint images "
            "at fixed cameras, which your own objects do not have; use a multiview method "
            "(texmorph ls methods)"
        )
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cams = orbit_cameras(frames, size)
    impl = spec.build(config)
    t0 = time.perf_counter()
    _prepare(impl, spec, source, target, out, size, background, show_progress)
    prepare_s = time.perf_counter() - t0
    video = _render_orbit(impl, spec, cams, out, background, show_progress)
    times = [k / max(1, steps - 1) for k in range(steps)]
    _write_strip(impl, spec, cams[0], times, out / "strip.png", background)
    written: dict[str, Any] = {"frames": len(video), "strip": "strip.png"}
    written.update(_export_3d(impl, times, out, show_progress))
    written["video"] = _write_video(out / "morph.mp4", video, fps)
    if "geometry" in written or "gaussians" in written:  # the 3D view beside the video (docs/viewer.md)
        _write_viewer(spec, out, times, background, inputs_desc)
        written["viewer"] = "viewer.html"
    doc = {
        "format": "texmorph-morph",
        "method": {**spec.record(), "config": spec.config_dict(config)},
        "inputs": inputs_desc or {"source": str(source.root), "target": str(target.root)},
        "frames": frames,
        "size": size,
        "times": times,
        "prepare_seconds": round(prepare_s, 2),
        "report": summary() if callable(summary := getattr(impl, "summary", None)) else {},
        "written": written,
    }
    (out / "morph.json").write_text(json.dumps(doc, indent=2, default=str) + "\n")
    return doc


def _prepare(
    impl: Any,
    spec: MethodSpec,
    source: Capture,
    target: Capture,
    out: Path,
    size: int,
    background: tuple[float, float, float],
    show_progress: bool,
) -> None:
    """The method's ``prepare`` on the two captures (eight orbit cameras stand for the evaluation cameras),
    its scratch space ``out/work``, under a progress bar."""
    from tqdm.auto import tqdm

    eval_cams = {c.id: c for c in orbit_cameras(8, size)}
    bar = tqdm(total=1, desc=f"{spec.id}: prepare", disable=not show_progress, dynamic_ncols=True)

    def progress(done: float, total: float, msg: str) -> None:
        bar.set_description_str(f"{spec.id}: {msg}"[:70])
        if total:
            bar.total = total
            bar.n = min(done, total)
            bar.refresh()

    inputs = MethodInputs(
        pair_id="morph", source=source, target=target, cameras=eval_cams, resolution=(size, size), background=background
    )
    work = out / "work"
    work.mkdir(exist_ok=True)
    impl.prepare(inputs, work, progress)
    bar.close()


def _render_orbit(
    impl: Any, spec: MethodSpec, cams: list[Camera], out: Path, background: tuple[float, float, float], show: bool
) -> list[np.ndarray]:
    """Frame i at orbit camera i and t = i / (frames - 1), written to ``out/frames``; returns the video's
    frames (8-bit RGB over the background)."""
    from tqdm.auto import tqdm

    video: list[np.ndarray] = []
    for i, cam in enumerate(tqdm(cams, desc="orbit frames", disable=not show, dynamic_ncols=True)):
        t = i / max(1, len(cams) - 1)
        img = check_frame(impl.render(cam, t), cam, spec.id, t)
        write_rgba(out / "frames" / f"{i:04d}.png", img)
        video.append(np.clip(np.rint(_over(img, background) * 255), 0, 255).astype(np.uint8))
    return video


def _write_strip(
    impl: Any, spec: MethodSpec, cam: Camera, times: list[float], path: Path, background: tuple[float, float, float]
) -> None:
    """The morph at ``times`` from one camera, side by side."""
    from PIL import Image

    strip = [_over(check_frame(impl.render(cam, t), cam, spec.id, t), background) for t in times]
    Image.fromarray(np.clip(np.rint(np.concatenate(strip, 1) * 255), 0, 255).astype(np.uint8)).save(path)


def _export_3d(impl: Any, times: list[float], out: Path, show_progress: bool) -> dict[str, str]:
    """The geometry and Gaussians at ``times``, where the method exports them; returns what was written."""
    from tqdm.auto import tqdm

    written = {}
    steps = len(times)
    export_geometry = getattr(impl, "export_geometry", None)
    if callable(export_geometry):
        for k, t in enumerate(tqdm(times, desc="geometry", disable=not show_progress, dynamic_ncols=True)):
            export_geometry(t, out / "geometry" / f"{k:03d}.ply")
        written["geometry"] = f"geometry/000..{steps - 1:03d}.ply"
    export_gaussians = getattr(impl, "export_gaussians", None)
    if callable(export_gaussians):
        for k, t in enumerate(times):
            export_gaussians(t, out / "gaussians" / f"{k:03d}.ply")
        written["gaussians"] = f"gaussians/000..{steps - 1:03d}.ply"
    return written


def _write_viewer(
    spec: MethodSpec,
    out: Path,
    times: list[float],
    background: tuple[float, float, float],
    inputs_desc: dict[str, str] | None,
) -> None:
    """``out/viewer.html``: the exported geometry or Gaussians in the interactive 3D viewer."""
    from .viewer import PAGE_MB, budget_gaussians, encode_scene, scene_from_folder, write_viewer_page

    steps = len(times)
    title = f"{(inputs_desc or {}).get('source', 'A')} → {(inputs_desc or {}).get('target', 'B')} ({spec.name})"
    scene = scene_from_folder(
        out, times, background=background, title=title, max_gaussians=budget_gaussians(PAGE_MB, steps)
    )
    write_viewer_page(
        encode_scene(scene),
        out / "viewer.html",
        title,
        f"{spec.name}, {steps} recorded times; the video is morph.mp4.",
    )


def _write_video(path: Path, frames: list[np.ndarray], fps: int) -> str:
    """H.264 MP4 through imageio-ffmpeg; says why when it cannot."""
    from .sheets import write_mp4

    if not write_mp4(path, frames, fps):
        return "not written: imageio-ffmpeg is not installed (pip install imageio-ffmpeg); the frames are in frames/"
    return path.name
