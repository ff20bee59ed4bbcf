"""Pictures of morphs: one contact sheet per pair (rows: cameras; columns: GA, F[0..K-1], GB), and,
when the method submitted meshes (``geometry/<k>.ply``), a last row showing them at the
first camera, drawn flat by the mesh renderer."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .imageio import atomic_write_bytes, read_rgba, to_uint8
from .imageops import over_background
from .types import Split
from .validate import frame_name

__all__ = [
    "morph_sheet",
    "write_sheets",
    "split_sheet",
    "save_png",
    "orbit_frames",
    "write_animations",
    "write_mp4",
    "sheets_dir",
]


def sheets_dir(results: Path, pred: Path) -> Path:
    """Where `score` puts the pictures of the results file ``results`` (scores of the folder
    ``pred``): ``sheets/`` beside a ``results.json`` (as `eval` lays out a run), ``<stem>-sheets/``
    beside any other results file, and never inside ``pred``, where they would travel in its
    bundle: for ``PRED/results.json``, ``PRED-sheets/`` beside ``PRED``."""
    results, pred = Path(results).resolve(), Path(pred).resolve()
    if results.parent == pred or pred in results.parents:
        return pred.parent / f"{pred.name}-sheets"
    return results.parent / (
        "sheets" if results.name == "results.json" else results.name.removesuffix(".json") + "-sheets"
    )


def morph_sheet(
    pred_dir: Path, split: Split, pair_id: str, max_cameras: int = 3, pad: int = 2, labels: bool = True
) -> np.ndarray:
    """uint8 ``[rows * (H + pad) + label, (K + 2) * (W + pad), 3]``, composited over the background.

    The first and last columns are the ground truth (GA, GB), framed in grey. ``labels=False``
    leaves out the band of column titles (label = 0), for a page that sets them as text.
    """
    pair = split.pair(pair_id)
    W, H = split.resolution
    bg = np.asarray(split.background)
    cams = list(pair.cameras)[:max_cameras]
    cols = split.K + 2
    label_h = 12 if labels else 0
    geometry = (
        _geometry_row(pred_dir / pair_id / "geometry", split, pair.cameras[cams[0]].with_id(cams[0])) if cams else None
    )
    rows = len(cams) + (geometry is not None)
    sheet = np.full((label_h + rows * (H + pad), cols * (W + pad), 3), 0.85)

    def put(img: np.ndarray, r: int, c: int) -> None:
        rgb = over_background(img, bg)
        y, x = label_h + r * (H + pad), c * (W + pad)
        sheet[y : y + H, x : x + W] = rgb

    for r, cid in enumerate(cams):
        if cid in pair.gt_source:  # phone pairs lack ground truth at some cameras: left grey
            put(read_rgba(pair.gt_source[cid]), r, 0)
        for k in range(split.K):
            put(read_rgba(pred_dir / pair_id / cid / frame_name(k), split.background), r, k + 1)
        if cid in pair.gt_target:
            put(read_rgba(pair.gt_target[cid]), r, cols - 1)
    if geometry is not None:  # the submitted geometry at the first camera, one column per t
        for k, img in geometry.items():
            put(img, len(cams), k + 1)
    out = to_uint8(sheet)
    if not labels:
        return out
    try:
        from PIL import Image, ImageDraw

        im = Image.fromarray(out)
        draw = ImageDraw.Draw(im)
        for c, text in enumerate(["GT A"] + [f"t={t:.2g}" for t in split.times] + ["GT B"]):
            draw.text((c * (W + pad) + 2, 0), text, fill=(40, 40, 40))
        out = np.asarray(im)
    except (ImportError, OSError):  # labels are a nicety; the pictures are the content
        pass
    return out


def _geometry_row(folder: Path, split: Split, camera) -> dict[int, np.ndarray] | None:
    """The submitted ``geometry/<k>.ply`` meshes drawn by the mesh renderer (texmorph.raster:
    flat colours) at ``camera``, by frame index; None when there are none or no mesh
    renderer here (a contact sheet is a picture: it never fails a run)."""
    if not folder.is_dir():
        return None
    from .errors import TexmorphError

    out: dict[int, np.ndarray] = {}
    for k in range(split.K):
        path = folder / f"{k:03d}.ply"
        if not path.is_file():
            continue
        try:
            from .raster import render_mesh

            out[k] = render_mesh(path, camera)
        except TexmorphError:  # a point cloud (not a mesh), or no OpenGL here
            continue
    return out or None


def write_sheets(pred_dir: Path, split: Split, pairs: list[str], out_dir: Path) -> list[Path]:
    """Write ``out_dir/<pair>.png`` for each pair; returns the paths."""
    import io

    from PIL import Image

    paths = []
    for pid in pairs:
        buf = io.BytesIO()
        Image.fromarray(morph_sheet(pred_dir, split, pid)).save(buf, format="PNG")
        path = Path(out_dir) / f"{pid}.png"
        atomic_write_bytes(path, buf.getvalue())
        paths.append(path)
    return paths


def orbit_frames(pred_dir: Path, split: Split, pair_id: str, steps: int | None = None) -> list[np.ndarray]:
    """uint8 frames ``[H, W, 3]`` (composited) of an orbit-and-morph from the submitted frames.

    Step i shows evaluation camera ``i mod C`` (the ring, in order) at the grid time nearest
    to ``i / (steps - 1)``: the camera circles the object while t goes from 0 to 1. The
    default ``steps = C (K - 1) + 1`` makes one circle per grid step of t and shows every
    frame of the submission at least once.
    """
    pair = split.pair(pair_id)
    cams = list(pair.cameras)
    n = steps or len(cams) * (split.K - 1) + 1
    bg = np.asarray(split.background)
    cache: dict[tuple[str, int], np.ndarray] = {}
    out = []
    for i in range(n):
        cid = cams[i % len(cams)]
        k = int(round(i / max(n - 1, 1) * (split.K - 1)))
        if (cid, k) not in cache:
            img = read_rgba(pred_dir / pair_id / cid / frame_name(k), split.background)
            cache[cid, k] = to_uint8(over_background(img, bg))
        out.append(cache[cid, k])
    return out


def write_animations(pred_dir: Path, split: Split, pairs: list[str], out_dir: Path, fps: int = 8) -> list[Path]:
    """Write ``out_dir/<pair>.webp`` (animated WebP, Pillow) and ``out_dir/<pair>.mp4`` (H.264
    through imageio-ffmpeg, when installed) of :func:`orbit_frames`; returns the paths written."""
    import io

    from PIL import Image

    written = []
    for pid in pairs:
        frames = orbit_frames(Path(pred_dir), split, pid)
        buf = io.BytesIO()
        ims = [Image.fromarray(f) for f in frames]
        ims[0].save(
            buf,
            format="WEBP",
            save_all=True,
            append_images=ims[1:],
            duration=int(1000 / fps),
            loop=0,
            quality=80,
            method=4,
        )
        path = Path(out_dir) / f"{pid}.webp"
        atomic_write_bytes(path, buf.getvalue())
        written.append(path)
        mp4 = Path(out_dir) / f"{pid}.mp4"
        if write_mp4(mp4, frames, fps):
            written.append(mp4)
    return written


def write_mp4(path: Path, frames: list[np.ndarray], fps: int) -> bool:
    """H.264 MP4 of uint8 ``[H, W, 3]`` frames through imageio-ffmpeg, written under a
    temporary name and renamed; False (nothing written) when imageio-ffmpeg is missing."""
    try:
        import imageio_ffmpeg
    except ImportError:
        return False
    path = Path(path)
    tmp = path.with_name(f".{path.name}.partial.mp4")
    h, w = frames[0].shape[:2]
    writer = imageio_ffmpeg.write_frames(
        str(tmp), (w, h), fps=fps, codec="libx264", pix_fmt_out="yuv420p", macro_block_size=1, quality=8
    )
    writer.send(None)
    for f in frames:
        writer.send(np.ascontiguousarray(f))
    writer.close()
    tmp.replace(path)
    return True


def save_png(path: Path, img: np.ndarray) -> None:
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    atomic_write_bytes(Path(path), buf.getvalue())


def split_sheet(split: Split, per_row: int = 4, camera_index: int = 0, pad: int = 4) -> np.ndarray:
    """uint8 contact sheet of a split: per pair, source and target at one evaluation camera,
    labelled with the pair id and categories; ``per_row`` pairs per row."""
    from PIL import Image, ImageDraw

    W, H = split.resolution
    bg = np.asarray(split.background)
    label_h = 12
    tile_w, tile_h = 2 * W + pad, H + label_h
    n = len(split.pairs)
    rows = max(1, -(-n // per_row))
    cols = min(per_row, max(1, n))
    sheet = np.full((rows * (tile_h + pad) + pad, cols * (tile_w + pad) + pad, 3), 0.85)
    for i, pair in enumerate(split.pairs):
        r, c = divmod(i, per_row)
        y, x = pad + r * (tile_h + pad) + label_h, pad + c * (tile_w + pad)
        for j, gts in enumerate((pair.gt_source, pair.gt_target)):
            if not gts:
                continue
            img = read_rgba(list(gts.values())[min(camera_index, len(gts) - 1)])
            sheet[y : y + H, x + j * (W + pad) : x + j * (W + pad) + W] = over_background(img, bg)
    im = Image.fromarray(to_uint8(sheet))
    draw = ImageDraw.Draw(im)
    for i, pair in enumerate(split.pairs):
        r, c = divmod(i, per_row)
        cat = f" ({pair.category[0]}->{pair.category[1]})" if pair.category[0] else ""
        draw.text(
            (pad + c * (tile_w + pad) + 1, pad + r * (tile_h + pad)), (pair.id + cat)[: tile_w // 6], fill=(30, 30, 30)
        )
    return np.asarray(im)
