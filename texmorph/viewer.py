"""The interactive 3D view of a morph: its Gaussians (and its mesh) at the K times, in one web page
that needs no server and downloads nothing (docs/viewer.md).

A method that writes ``gaussians/<k>.ply`` (3DGS PLY per t) or ``geometry/<k>.ply`` (a mesh
or points per t) can be looked at in 3D: :func:`scene_from_folder` reads them, reduces them to
what a page loads in seconds (the most visible Gaussians; meshes by vertex clustering), and
:func:`encode_scene` packs them into a compact binary (17 bytes per Gaussian: position as
three 16-bit integers in the scene's box, colour and opacity as bytes, log scales and the
quaternion as bytes). ``static/viewer.js`` is the renderer: WebGL 2, the Gaussians splatted
as screen-space ellipses sorted back to front, the mesh drawn flat, a time slider (one stop
per recorded t), play/pause and an orbit camera (drag to turn, wheel to zoom, +Z up).

Used by ``texmorph view`` (:func:`write_viewer_page`: one self-contained HTML file),
``texmorph morph`` (``viewer.html`` beside ``morph.mp4``) and ``texmorph site`` (pair pages
load the same renderer and a data file: :func:`write_viewer_data`). The scene and its binary are
:mod:`texmorph.viewscene`'s (its names are importable from here too); this module writes the page, opens it
and serves it.
"""

from __future__ import annotations

import base64
import html
import json
from pathlib import Path
from typing import Any, TypeGuard

from .errors import TexmorphError
from .viewscene import (
    BYTES_PER_GAUSSIAN,
    MAGIC,
    ViewerScene,
    budget_gaussians,
    decode_header,
    encode_scene,
    has_3d_output,
    scene_from_folder,
)

__all__ = [
    "ViewerScene",
    "scene_from_folder",
    "encode_scene",
    "decode_header",
    "write_viewer_page",
    "write_viewer_data",
    "has_3d_output",
    "budget_gaussians",
    "size_text",
    "MAGIC",
    "BYTES_PER_GAUSSIAN",
    "STATIC_DIR",
]

#: the viewer's script and style (inlined into a page; the site copies them)
STATIC_DIR = Path(__file__).resolve().parent / "static"


def size_text(n: int) -> str:
    """A size in bytes as a page states it (kB below 0.1 MB)."""
    return f"{n / 1e6:.1f} MB" if n >= 100_000 else f"{max(1, round(n / 1e3))} kB"


def _static(name: str) -> str:
    return (STATIC_DIR / name).read_text(encoding="utf-8")


def _script_safe(text: str) -> str:
    """Text that cannot close the <script> element it is inlined into."""
    return text.replace("</", "<\\/")


def write_viewer_page(data: bytes, path: str | Path, title: str, note: str = "") -> Path:
    """One self-contained HTML file (renderer, styles and data inlined): opens from the file system."""
    path = Path(path)
    b64 = base64.b64encode(data).decode("ascii")
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)} - texmorph view</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<style>{_static("viewer.css")}
body {{ font: 15px/1.45 system-ui, sans-serif; margin: 0 auto; max-width: 1100px; padding: 1em 2em; color: #222; }}
</style></head>
<body><h1>{html.escape(title)}</h1>
<p class="tmv-note">{html.escape(note)} Drag to turn, wheel to zoom, space to play or pause, arrows to step t.
Page data {size_text(len(b64))} (made by <code>texmorph view</code>).</p>
<div id="viewer" class="tmv-host" data-key="scene"></div>
<script>{_script_safe(_static("viewer.js"))}</script>
<script>TexmorphViewer.mount(document.getElementById("viewer"), "{b64}");</script>
</body></html>
"""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(page, encoding="utf-8")
    return path


def write_viewer_data(data: bytes, path: str | Path, key: str) -> int:
    """``path`` (a .js file) that registers the scene as ``TEXMORPH_SCENES[key]`` when a page loads it
    with a script element (a page opened from the file system may not fetch files; it may load
    scripts). Returns the file's size in bytes."""
    if not key.replace("-", "").replace("_", "").replace(".", "").isalnum():
        raise TexmorphError(f"viewer data key {key!r} must be letters, digits, '-', '_' or '.'")
    path = Path(path)
    text = (
        f'(window.TEXMORPH_SCENES = window.TEXMORPH_SCENES || {{}})["{key}"] = '
        f'"{base64.b64encode(data).decode("ascii")}";\n'
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="ascii")
    return len(text)


#: Page data a `texmorph view` or `texmorph morph` page holds at most by default (the Gaussians are reduced to fit).
PAGE_MB = 32.0


def open_view(folder: Path, pair: str | None = None, out: Path | None = None, max_gaussians: int | None = None) -> Path:
    """``texmorph view``: the viewer page of a `texmorph morph` folder (``morph.json``) or of one pair
    of a run (a run folder ``OUT/<method>/<split>`` or its predictions folder); returns the page. At most
    ``max_gaussians`` per t (default: what fits PAGE_MB of page data over the recorded times)."""
    from .errors import check_id

    folder = Path(folder)
    if not folder.is_dir():
        raise TexmorphError(
            f"{folder}: no such folder (expected a run folder, a predictions folder or a `texmorph morph` folder)"
        )
    if max_gaussians is not None and max_gaussians < 100:
        raise TexmorphError(f"--max-gaussians must be at least 100, got {max_gaussians}")
    if (folder / "morph.json").is_file():
        doc = _json(folder / "morph.json")
        times = doc.get("times")
        if not _times_ok(times):
            raise TexmorphError(f"{folder / 'morph.json'}: 'times' is not a list of times in [0, 1]")
        name = str((doc.get("method") or {}).get("name") or (doc.get("method") or {}).get("id") or "morph")
        inputs = doc.get("inputs") or {}
        title = f"{inputs.get('source', 'A')} → {inputs.get('target', 'B')} ({name})"
        scene = scene_from_folder(
            folder, times, max_gaussians=max_gaussians or budget_gaussians(PAGE_MB, len(times)), title=title
        )
        return write_viewer_page(encode_scene(scene), out or folder / "viewer.html", title)
    pred = next((p for p in (folder / "predictions", folder) if (p / "predictions.json").is_file()), None)
    if pred is None:
        raise TexmorphError(
            f"{folder}: neither a `texmorph morph` folder (morph.json) nor a run or predictions "
            "folder (predictions.json)"
        )
    doc = _json(pred / "predictions.json")
    times = doc.get("times")
    if not _times_ok(times):
        raise TexmorphError(f"{pred / 'predictions.json'}: 'times' is not a list of times in [0, 1]")
    with3d = sorted(p.name for p in pred.iterdir() if p.is_dir() and not p.name.startswith(".") and has_3d_output(p))
    if pair is not None:
        check_id("pair", pair)
        if pair not in with3d:
            raise TexmorphError(
                f"pair {pair!r} has no gaussians/ or geometry/ in {pred}; pairs with 3D output: "
                f"{', '.join(with3d) or '(none: this method wrote no 3D output)'}"
            )
    elif not with3d:
        raise TexmorphError(
            f"{pred}: no pair has gaussians/<k>.ply or geometry/<k>.ply; the method wrote no 3D "
            "output (image-pair methods have none)"
        )
    pid = pair or with3d[0]
    method = m if isinstance(m := doc.get("method"), dict) else {}
    name = str(method.get("name") or method.get("id") or "method")
    bg = b if isinstance(b := doc.get("background"), list) and len(b) == 3 else (1.0, 1.0, 1.0)
    title = f"{pid}: {name}"
    scene = scene_from_folder(
        pred / pid,
        times,
        max_gaussians=max_gaussians or budget_gaussians(PAGE_MB, len(times)),
        title=title,
        background=bg,
    )
    note = f"Pair {pid} of split {doc.get('split', '?')}, {len(times)} recorded times."
    if len(with3d) > 1 and pair is None:
        note += f" Other pairs: {', '.join(with3d[1:])} (--pair)."
    return write_viewer_page(encode_scene(scene), out or folder / f"viewer-{pid}.html", title, note)


def _json(path: Path) -> dict[str, Any]:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as e:
        raise TexmorphError(f"{path}: not readable JSON ({e})") from e
    if not isinstance(doc, dict):
        raise TexmorphError(f"{path}: expected a JSON object")
    return doc


def _times_ok(times: Any) -> TypeGuard[list[float]]:
    return (
        isinstance(times, list)
        and 2 <= len(times) <= 1000
        and all(isinstance(t, (int, float)) and not isinstance(t, bool) and 0.0 <= t <= 1.0 for t in times)
    )


def serve(page: Path, port: int) -> None:
    """Serve ``page``'s folder on 127.0.0.1:``port`` until Ctrl-C (the page needs no server; this is for
    looking at it from another machine through an SSH tunnel)."""
    import functools
    import http.server

    if not 1 <= port <= 65535:
        raise TexmorphError(f"--serve needs a port in 1..65535, got {port}")
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(Path(page).parent))
    with http.server.ThreadingHTTPServer(("127.0.0.1", port), handler) as httpd:
        httpd.serve_forever()
