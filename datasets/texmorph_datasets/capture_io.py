"""Write captures in the NeRF-synthetic layout (what nerfstudio, instant-ngp and gsplat read).

    root/transforms_train.json   camera_angle_x, fl_x fl_y cx cy w h, frames[file_path,
                                 transform_matrix (OpenGL c2w)], "texmorph" metadata
    root/images/000.png          straight-alpha sRGB RGBA (texmorph.imageio.write_rgba)
    root/depth/000.png           optional: 16-bit z-depth, metres = value * depth_unit_scale_factor
    root/mesh.obj, mesh.mtl, texture.png   ground-truth mesh in the normalised frame
    root/parts.json              {"labels": [...], "face_labels": [int per face]}

Files are written with fixed formatting so that the same inputs give identical bytes.
"""

from __future__ import annotations

import io
import json
import math
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from texmorph.errors import TexmorphError
from texmorph.imageio import atomic_write_bytes, write_rgba
from texmorph.types import Camera

__all__ = ["write_capture", "write_obj", "write_depth_png", "write_normal_png", "write_exr", "write_json", "DEPTH_UNIT"]

#: depth PNG value * DEPTH_UNIT = z-depth (0.1 mm steps; up to 6.5 units from the camera)
DEPTH_UNIT = 1e-4


def write_json(path: Path, obj: Any) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())


def write_depth_png(path: Path, depth: np.ndarray) -> None:
    """z-depth ``[H, W]`` -> 16-bit grayscale PNG in units of :data:`DEPTH_UNIT` (0 = background)."""
    from PIL import Image

    q = np.clip(np.rint(np.asarray(depth, dtype=np.float64) / DEPTH_UNIT), 0, 65535).astype(np.uint16)
    buf = io.BytesIO()
    Image.fromarray(q).save(buf, format="PNG", compress_level=6)
    atomic_write_bytes(path, buf.getvalue())


def write_normal_png(path: Path, normals: np.ndarray) -> None:
    """World-space unit normals ``[H, W, 3]`` -> 8-bit RGB PNG, ``rgb = (n + 1) / 2``; background
    (normal 0) is written as black (0, 0, 0), which no unit normal maps to."""
    from PIL import Image

    n = np.asarray(normals, dtype=np.float64)
    fg = np.linalg.norm(n, axis=-1) > 0.5
    q = np.where(fg[..., None], np.clip(np.rint((n + 1.0) * 127.5), 1, 255), 0).astype(np.uint8)
    buf = io.BytesIO()
    Image.fromarray(q, mode="RGB").save(buf, format="PNG", compress_level=6)
    atomic_write_bytes(path, buf.getvalue())


def write_exr(path: Path, linear_rgba: np.ndarray) -> None:
    """Linear, premultiplied RGBA ``[H, W, 4]`` -> half-float OpenEXR (zip) through OpenImageIO."""
    import os
    import tempfile

    try:
        import OpenImageIO as oiio
    except ImportError as e:
        raise TexmorphError("EXR output needs OpenImageIO (pip install OpenImageIO); set exr to false") from e
    img = np.ascontiguousarray(linear_rgba, dtype=np.float32)
    h, w, c = img.shape
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".exr", dir=path.parent)
    os.close(fd)
    try:
        spec = oiio.ImageSpec(w, h, c, "half")
        spec.channelnames = ("R", "G", "B", "A")
        spec.alpha_channel = 3
        spec.attribute("compression", "zip")
        out = oiio.ImageOutput.create(tmp)
        if out is None or not out.open(tmp, spec):
            raise TexmorphError(f"cannot write {path}: {oiio.geterror()}")
        out.write_image(img)
        out.close()
        from texmorph.imageio import follow_umask

        follow_umask(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def write_obj(root: Path, mesh: Any, name: str = "mesh") -> None:
    """``name.obj`` + ``name.mtl`` + ``texture.png`` for a trimesh mesh with TextureVisuals."""
    v = np.asarray(mesh.vertices, dtype=np.float64)
    f = np.asarray(mesh.faces, dtype=np.int64) + 1
    uv = np.asarray(mesh.visual.uv, dtype=np.float64)
    lines = [
        "# texmorph_datasets mesh (normalised: centred, inside the unit sphere, +Z up)",
        f"mtllib {name}.mtl",
        "o object",
    ]
    lines += [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v]
    lines += [f"vt {a:.6f} {b:.6f}" for a, b in uv]
    lines += ["usemtl material0"]
    lines += [f"f {a}/{a} {b}/{b} {c}/{c}" for a, b, c in f]
    atomic_write_bytes(root / f"{name}.obj", ("\n".join(lines) + "\n").encode())
    mtl = (
        "newmtl material0\nKa 1.000000 1.000000 1.000000\nKd 1.000000 1.000000 1.000000\n"
        "Ks 0.000000 0.000000 0.000000\nd 1.000000\nillum 1\nmap_Kd texture.png\n"
    )
    atomic_write_bytes(root / f"{name}.mtl", mtl.encode())
    buf = io.BytesIO()
    mesh.visual.material.image.convert("RGB").save(buf, format="PNG", compress_level=6)
    atomic_write_bytes(root / "texture.png", buf.getvalue())


def write_capture(
    root: Path,
    cameras: Sequence[Camera],
    images: Sequence[np.ndarray],
    meta: dict[str, Any],
    depths: Sequence[np.ndarray] | None = None,
    shape: Any = None,
    normals: Sequence[np.ndarray] | None = None,
    linear: Sequence[np.ndarray] | None = None,
    mesh: Any = None,
) -> None:
    """Write one capture folder. ``images[i]`` ``[H, W, 4]`` is the view from ``cameras[i]``;
    ``shape`` (a :class:`~texmorph_datasets.shapes.TexturedShape`) adds the GT mesh and parts,
    ``mesh`` (a textured trimesh mesh) the GT mesh only; ``normals`` adds normal maps and
    ``linear`` linear EXR images."""
    root = Path(root)
    if len(cameras) != len(images) or (depths is not None and len(depths) != len(cameras)):
        raise TexmorphError(
            f"write_capture: {len(cameras)} cameras, {len(images)} images, "
            f"{len(depths) if depths is not None else 0} depths"
        )
    if not cameras:
        raise TexmorphError("write_capture: a capture needs at least one view")
    c0 = cameras[0]
    for c in cameras:
        if (c.width, c.height, c.fx, c.fy, c.cx, c.cy) != (c0.width, c0.height, c0.fx, c0.fy, c0.cx, c0.cy):
            raise TexmorphError("write_capture: all views of a capture must share intrinsics")
    frames = []
    for k, (cam, img) in enumerate(zip(cameras, images)):
        if img.shape != (cam.height, cam.width, 4):
            raise TexmorphError(f"view {k}: image shape {list(img.shape)} != [{cam.height}, {cam.width}, 4]")
        frame: dict[str, Any] = {"file_path": f"images/{k:03d}.png", "transform_matrix": cam.c2w.tolist()}
        write_rgba(root / frame["file_path"], img)
        if depths is not None:
            frame["depth_file_path"] = f"depth/{k:03d}.png"
            write_depth_png(root / frame["depth_file_path"], depths[k])
        if normals is not None:
            frame["normal_file_path"] = f"normal/{k:03d}.png"
            write_normal_png(root / frame["normal_file_path"], normals[k])
        if linear is not None:
            frame["exr_file_path"] = f"exr/{k:03d}.exr"
            write_exr(root / frame["exr_file_path"], linear[k])
        frames.append(frame)
    doc: dict[str, Any] = {
        "camera_angle_x": 2.0 * math.atan(0.5 * c0.width / c0.fx),
        "fl_x": c0.fx,
        "fl_y": c0.fy,
        "cx": c0.cx,
        "cy": c0.cy,
        "w": c0.width,
        "h": c0.height,
        "camera_model": "OPENCV",
        "k1": 0.0,
        "k2": 0.0,
        "p1": 0.0,
        "p2": 0.0,
        "frames": frames,
        "texmorph": meta,
    }
    if depths is not None:
        doc["depth_unit_scale_factor"] = DEPTH_UNIT
    write_json(root / "transforms_train.json", doc)
    if shape is None and mesh is not None:
        write_obj(root, mesh)
    if shape is not None:
        write_obj(root, shape.mesh)
        parts = json.dumps(shape.parts_json(), separators=(",", ":"))  # compact: one int per face
        atomic_write_bytes(root / "parts.json", (parts + "\n").encode())
