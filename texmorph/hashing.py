"""Content hashes, one implementation each: a file, a folder's files, a capture.

Splits, predictions, score-cache keys, run records, the Ray driver's object identity and
the fit cache all hash through these, so that one folder hashed twice gives one answer.

>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp()); _ = (d / "a.txt").write_bytes(b"abc")
>>> folder_digests(d)["a.txt"][:16]
'ba7816bf8f01cfea'
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Any, Callable

__all__ = ["file_sha256", "folder_digests", "capture_sha256"]


def file_sha256(path: str | Path) -> str:
    """sha256 (hex) of a file's bytes, read in 1 MiB chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def folder_digests(root: str | Path, skip: Callable[[tuple[str, ...]], bool] | None = None) -> dict[str, str]:
    """``{relative posix path: sha256}`` of every file below ``root``, in the order of
    ``sorted(root.rglob("*"))``, except those whose relative path parts ``skip`` is true for."""
    root = Path(root)
    out = {}
    for p in sorted(root.rglob("*")):
        if not p.is_file():
            continue
        parts = p.relative_to(root).parts
        if skip is not None and skip(parts):
            continue
        out["/".join(parts)] = file_sha256(p)
    return out


def capture_sha256(capture: Any) -> str:
    """Content identity of a capture: its ``transforms_*.json`` and images (relative path and
    sha256 of each, sorted). The same object in two folders has one identity."""
    root = Path(capture.root)
    files = sorted({*(p for p in root.glob("transforms_*.json")), *(Path(p) for p in capture.image_paths)})
    h = hashlib.sha256()
    for f in files:
        h.update(f"{f.relative_to(root).as_posix()} {file_sha256(f)}\n".encode())
    return h.hexdigest()
