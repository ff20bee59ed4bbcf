"""`texmorph export`: everything a third-party method needs, without texmorph installed.

A built split folder already has the public layout (formats.md), so exporting copies
it, adding a README that explains the layout and the predictions to send back.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

from .errors import TexmorphError
from .types import Split
from .validate import frame_name

__all__ = ["export_split"]

README = """TexMorph split {id!r} (version {version}, sha256 {sha256})

Layout (see the texmorph docs, formats.md):
  split.json                        times, resolution, background, pairs
  <pair>/source/, <pair>/target/    input views of A and B (NeRF-synthetic layout)
  <pair>/eval/cameras.json          evaluation cameras (OpenGL camera-to-world)
  <pair>/eval/source|target/<camera>.png
                                    ground-truth renders of A and B at each evaluation camera;
                                    image-pair (2D) methods may use them, multiview (3D) methods must not.

Submit a folder PRED with
  PRED/predictions.json             {{"format": "texmorph-predictions", "format_version": 1,
                                      "split": "{id}", "times": {times}, "track": "multiview" | "image-pair",
                                      "method": {{"id": ..., "name": ..., "version": ...}}}}
  PRED/<pair>/<camera>/<k>.png      k = {first} .. {last}: 8-bit sRGB RGBA (straight alpha), {w}x{h}
and score it with `texmorph score PRED --split {id}`.
"""


def export_split(split: Split, out: str | Path) -> Path:
    """Copy ``split`` to ``out`` (which must not exist or be empty); atomic."""
    out = Path(out)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise TexmorphError(f"{out} exists and is not an empty folder; export into a new folder")
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.partial"
    shutil.rmtree(tmp, ignore_errors=True)
    try:
        shutil.copytree(split.root, tmp, ignore=shutil.ignore_patterns(".*"))
        (tmp / "README.txt").write_text(README.format(
            id=split.id, version=split.version, sha256=split.sha256, times=list(split.times),
            first=frame_name(0)[:-4], last=frame_name(split.K - 1)[:-4], w=split.resolution[0],
            h=split.resolution[1]))
        if out.exists():
            out.rmdir()
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return out
