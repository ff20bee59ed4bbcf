"""Split specs (cheap records, registered under ``texmorph.datasets``), building and hashing.

A split spec names a builder ``"module:function"`` with the signature::

    build(out: pathlib.Path, progress: Callable[[float, float, str], None]) -> None

The builder writes the split folder (layout in docs/formats.md: ``split.json`` without
``sha256``, then ``<pair>/source``, ``<pair>/target``, ``<pair>/eval/...``) into ``out``,
a fresh temporary folder. :func:`build_split` then hashes every file, records the
sha256 in ``split.json`` and moves the folder into place atomically, so that a killed
build never leaves a half-built split that looks finished.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from .errors import TexmorphError, check_id
from .types import Split

__all__ = ["SplitSpec", "data_dir", "split_dir", "build_split", "load_split", "hash_split_folder",
           "verify_split"]

HASH_EXCLUDE = ("split.json",)


@dataclass(frozen=True)
class SplitSpec:
    id: str
    version: str  # bump when the recipe or rendering changes what is built
    description: str
    build: str  # "module:function"
    pairs: int = 0  # number of pairs (for listings)
    resolution: tuple[int, int] = (0, 0)
    K: int = 11
    groups: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        check_id("split", self.id)
        if ":" not in self.build:
            raise TexmorphError(f"split {self.id!r}: build must be 'module:function', got {self.build!r}")


def data_dir(override: str | os.PathLike | None = None) -> Path:
    """``--data-dir``, else ``$TEXMORPH_HOME``, else ``~/.cache/texmorph``."""
    if override:
        return Path(override).expanduser()
    env = os.environ.get("TEXMORPH_HOME")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "texmorph"


def split_dir(spec: SplitSpec, data: Path) -> Path:
    return data / "splits" / f"{spec.id}-v{spec.version}"


def _file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def hash_split_folder(root: Path) -> str:
    """sha256 over every file (relative path + content hash) and split.json minus its sha256."""
    root = Path(root)
    h = hashlib.sha256()
    for p in sorted(root.rglob("*")):
        rel = p.relative_to(root).as_posix()
        if p.is_file() and rel not in HASH_EXCLUDE and not p.name.startswith("."):
            h.update(f"{rel}\0{_file_sha256(p)}\n".encode())
    manifest = json.loads((root / "split.json").read_text())
    manifest.pop("sha256", None)
    h.update(json.dumps(manifest, sort_keys=True, separators=(",", ":")).encode())
    return h.hexdigest()


def build_split(spec: SplitSpec, data: Path, progress: Callable[[float, float, str], None] | None = None,
                force: bool = False) -> Path:
    """Build ``spec`` under ``data`` unless already built; returns the split folder."""
    from .registry import import_object

    dest = split_dir(spec, data)
    if (dest / "split.json").is_file() and not force:
        return dest
    dest.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.", dir=dest.parent))
    try:
        builder = import_object(spec.build, what=f"split builder {spec.id!r}")
        builder(tmp, progress or (lambda *a: None))
        manifest_path = tmp / "split.json"
        if not manifest_path.is_file():
            raise TexmorphError(f"split builder {spec.build} wrote no split.json")
        manifest = json.loads(manifest_path.read_text())
        if manifest.get("id") != spec.id:
            raise TexmorphError(f"split builder {spec.build} wrote id {manifest.get('id')!r}, expected {spec.id!r}")
        manifest["version"] = spec.version
        manifest_path.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
        manifest["sha256"] = hash_split_folder(tmp)
        manifest_path.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
        Split.load(tmp)  # refuse to install a split we cannot read back
        if dest.exists():
            shutil.rmtree(dest)
        os.replace(tmp, dest)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return dest


def verify_split(root: Path) -> str:
    """Recompute the split's sha256; raise if it differs from the one recorded."""
    manifest = json.loads((Path(root) / "split.json").read_text())
    actual = hash_split_folder(root)
    if manifest.get("sha256") != actual:
        raise TexmorphError(
            f"split folder {root} does not match its recorded sha256 "
            f"({manifest.get('sha256')!r} recorded, {actual!r} found): it was modified; rebuild it "
            "with `texmorph build --split ID --force`")
    return actual


def load_split(name_or_path: str, data: Path | None = None, build: bool = True,
               progress: Callable[[float, float, str], None] | None = None) -> Split:
    """A split by registered id (built on first use) or by path to a split folder."""
    p = Path(name_or_path)
    if (p / "split.json").is_file():
        return Split.load(p)
    from .registry import registry

    spec = registry.split(name_or_path)
    root = split_dir(spec, data or data_dir())
    if not (root / "split.json").is_file():
        if not build:
            raise TexmorphError(f"split {spec.id!r} is not built; run `texmorph build --split {spec.id}`")
        build_split(spec, data or data_dir(), progress)
    return Split.load(root)


def describe(spec: SplitSpec) -> dict[str, Any]:
    return {"id": spec.id, "version": spec.version, "pairs": spec.pairs, "resolution": list(spec.resolution),
            "K": spec.K, "description": spec.description}
