"""`texmorph export`: everything a third-party method needs, without texmorph installed.

A built split folder already has the public layout (formats.md), so exporting copies
it, adding a README that explains the layout and the predictions to send back. With a
track, only what a method of that track may see is written (docs/formats.md, "What a
method may see"): the folder to hand to a method that runs elsewhere.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from .errors import TexmorphError
from .types import Split
from .validate import frame_name

__all__ = ["export_split"]

README = """TexMorph split {id!r} (version {version}, sha256 {sha256}){what}

Layout (see the texmorph docs, formats.md):
  split.json                        times, resolution, background, pairs
  <pair>/source/, <pair>/target/    input views of A and B (NeRF-synthetic layout), nothing else
  <pair>/eval/cameras.json          evaluation cameras (OpenGL camera-to-world)
  <pair>/eval/source|target/<camera>.png
                                    ground-truth renders of A and B at each evaluation camera;
                                    image-pair (2D) methods may use them, multiview (3D) methods must not.
  <pair>/truth/source|target/       ground truth of A and B (mesh, texture, part labels, depth and
                                    normals at the input views, truth.json): for scoring, never a
                                    method's input.

Submit a folder PRED with
  PRED/predictions.json             {{"format": "texmorph-predictions", "format_version": 1,
                                      "split": "{id}", "times": {times}, "track": "multiview" | "image-pair",
                                      "method": {{"id": ..., "name": ..., "version": ...}}}}
  PRED/<pair>/<camera>/<k>.png      k = {first} .. {last}: 8-bit sRGB RGBA (straight alpha), {w}x{h}
and score it with `texmorph score PRED --split {id}`.
"""


#: what each track's export holds of a pair (relative paths or folders)
_TRACK_PARTS = {
    "multiview": ("source", "target", "eval/cameras.json"),
    "image-pair": ("eval/cameras.json", "eval/source", "eval/target"),
}


def _track_ignore(split_root: Path, track: str):
    """A ``copytree`` ignore that keeps, of each pair folder, only what ``track`` may see."""
    keep = _TRACK_PARTS[track]

    def ignore(folder: str, names: list[str]) -> list[str]:
        rel = Path(folder).relative_to(split_root).parts
        out = [n for n in names if n.startswith(".")]
        if len(rel) == 1:  # a pair folder
            out += [n for n in names if not any(k == n or k.startswith(n + "/") for k in keep)]
        elif len(rel) == 2 and rel[1] == "eval":
            out += [n for n in names if f"eval/{n}" not in keep]
        return out

    return ignore


def export_split(split: Split, out: str | Path, track: str | None = None) -> Path:
    """Copy ``split`` to ``out`` (which must not exist or be empty); atomic. With ``track``
    ("multiview" or "image-pair"), only the inputs a method of that track may see."""
    if track is not None and track not in _TRACK_PARTS:
        raise TexmorphError(f"export: track must be one of {sorted(_TRACK_PARTS)}, got {track!r}")
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise TexmorphError(f"{out} exists and is not an empty folder; export into a new folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.partial"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        root = Path(split.root).resolve()
        shutil.copytree(root, tmp, ignore=_track_ignore(root, track) if track else shutil.ignore_patterns(".*"))
        if track:  # the hashes name files this folder does not have
            (tmp / "files.sha256").unlink(missing_ok=True)
        (tmp / "README.txt").write_text(
            README.format(
                what=f": the inputs of the {track} track only (no ground truth)" if track else "",
                id=split.id,
                version=split.version,
                sha256=split.sha256,
                times=list(split.times),
                first=frame_name(0)[:-4],
                last=frame_name(split.K - 1)[:-4],
                w=split.resolution[0],
                h=split.resolution[1],
            )
        )
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
