"""What a method can reach of a pair's ground truth: a helper for tests/core/test_ground_truth_access.py,
imported in-process by its snooping method and run as a program by its external one (so it
depends on the standard library only)."""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

#: names that only ground truth has (mesh and texture files, part labels, the truth manifest)
TRUTH_NAMES = ("mesh.obj", "mesh.mtl", "mesh.ply", "mesh.glb", "texture.png", "parts.json", "truth.json")
#: folders that only ground truth has (depth and normal maps at the input views, linear EXR)
TRUTH_FOLDERS = ("depth", "normal", "exr")


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def reachable_truth(starts: list[str], stop: str, truth_hashes: set[str]) -> list[str]:
    """Every file found below each start (a file's folder) and below each folder above it, up
    to ``stop``, that is ground truth by name or by content (its sha256 among ``truth_hashes``)."""
    stop_p = Path(stop).resolve()
    seen: set[Path] = set()
    found: list[str] = []
    for start in starts:
        folder = Path(start).resolve()
        folder = folder if folder.is_dir() else folder.parent
        while True:
            for f in folder.rglob("*"):
                if f in seen or not f.is_file():
                    continue
                seen.add(f)
                rel = f.relative_to(folder).parts
                if f.name in TRUTH_NAMES or any(p in TRUTH_FOLDERS for p in rel[:-1]) or _sha(f) in truth_hashes:
                    found.append(str(f))
            if folder == stop_p or stop_p not in folder.parents:
                break
            folder = folder.parent
    return sorted(found)


def main(task_path: str) -> None:
    """The external program: snoop from the task's input folder, write a blank frame for every
    camera and time, and the report beside the task (``snoop.json``)."""
    import os
    import struct
    import zlib

    task = json.loads(Path(task_path).read_text())
    hashes = set(json.loads(Path(os.environ["SNOOP_HASHES"]).read_text()))
    found = reachable_truth([task["input"], task_path, os.getcwd()], os.environ["SNOOP_STOP"], hashes)
    with open(os.environ["SNOOP_REPORT"], "a") as fh:
        fh.write(json.dumps({"pair": task["pair"], "found": found, "input": task["input"]}) + "\n")
    w, h = task["resolution"]
    raw = b"".join(b"\x00" + b"\x80\x80\x80\xff" * w for _ in range(h))

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    png = (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 6, 0, 0, 0))
        + chunk(b"IDAT", zlib.compress(raw))
        + chunk(b"IEND", b"")
    )
    for cam in task["cameras"]:
        for k in range(len(task["times"])):
            out = Path(task["output"]) / cam / f"{k:03d}.png"
            out.parent.mkdir(parents=True, exist_ok=True)
            out.write_bytes(png)


if __name__ == "__main__":
    main(sys.argv[1])
