"""Split folders: built from a :class:`~texmorph.splitspec.SplitSpec`, hashed, verified, and found
by id (registered splits, built on first use, and custom ones) or by path.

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
from pathlib import Path
from typing import Any, Callable, Mapping

from .errors import TexmorphError, UnknownIdError, check_id
from .hashing import folder_digests
from .home import data_dir
from .registry import registry
from .splitspec import SplitSpec
from .types import Split

__all__ = [
    "SplitSpec",
    "data_dir",
    "split_dir",
    "build_split",
    "load_split",
    "hash_split_folder",
    "verify_split",
    "verified_digests",
    "check_unchanged",
    "damaged_files",
    "write_files_manifest",
    "repair_command",
    "FILES_MANIFEST",
    "build_custom_split",
    "custom_split_dir",
    "custom_splits",
    "pending_build",
]

#: not hashed: the manifest itself, the per-file manifest and the README that `texmorph export` adds
HASH_EXCLUDE = ("split.json", "files.sha256", "README.txt")
#: per-file manifest of a built split, `sha256sum` format (``<hex>  <relative path>``):
#: names the damaged files when a split no longer matches its sha256
FILES_MANIFEST = "files.sha256"


def split_dir(spec: SplitSpec, data: Path) -> Path:
    return data / "splits" / f"{spec.id}-v{spec.version}"


def _file_digests(root: Path) -> dict[str, str]:
    """``{relative path: sha256}`` of the hashed files of ``root``, in hashing order."""
    return folder_digests(root, skip=lambda parts: "/".join(parts) in HASH_EXCLUDE or parts[-1].startswith("."))


def hash_split_folder(root: Path, digests: Mapping[str, str] | None = None) -> str:
    """sha256 over every file (relative path + content hash) and split.json minus its sha256.

    ``digests``: the files' hashes as :func:`_file_digests` gives them, when already computed."""
    root = Path(root)
    h = hashlib.sha256()
    for rel, digest in (_file_digests(root) if digests is None else digests).items():
        h.update(f"{rel}\0{digest}\n".encode())
    manifest = json.loads((root / "split.json").read_text())
    manifest.pop("sha256", None)
    h.update(json.dumps(manifest, sort_keys=True, separators=(",", ":")).encode())
    return h.hexdigest()


def write_files_manifest(root: Path, digests: Mapping[str, str] | None = None) -> Path:
    """Write ``files.sha256`` (one ``<sha256>  <path>`` line per hashed file) into ``root``."""
    root = Path(root)
    lines = [f"{d}  {rel}" for rel, d in (_file_digests(root) if digests is None else digests).items()]
    path = root / FILES_MANIFEST
    path.write_text("\n".join(lines) + "\n")
    return path


def damaged_files(root: Path, digests: Mapping[str, str] | None = None) -> dict[str, list[str]]:
    """Files of ``root`` that differ from its ``files.sha256``: ``{"missing": [...], "changed":
    [...], "extra": [...]}`` (empty lists when it matches). Sizes are not recorded, so every
    file is hashed (``mini`` 0.1 s, ``full`` about 2 s on 2 cores), unless ``digests`` gives them."""
    root = Path(root)
    want: dict[str, str] = {}
    for line in (root / FILES_MANIFEST).read_text().splitlines():
        if line.strip():
            digest, rel = line.split("  ", 1)
            want[rel] = digest
    have = _file_digests(root) if digests is None else digests
    return {
        "missing": sorted(set(want) - set(have)),
        "changed": sorted(r for r in set(want) & set(have) if have[r] != want[r]),
        "extra": sorted(set(have) - set(want)),
    }


def _finish(tmp: Path, dest: Path, expected_id: str, version: str) -> None:
    """Record version and sha256 in the builder's split.json, check it loads, move it into place."""
    manifest_path = tmp / "split.json"
    if not manifest_path.is_file():
        raise TexmorphError("the split builder wrote no split.json")
    manifest = json.loads(manifest_path.read_text())
    if manifest.get("id") != expected_id:
        raise TexmorphError(f"the split builder wrote id {manifest.get('id')!r}, expected {expected_id!r}")
    manifest["version"] = version
    manifest.pop("sha256", None)
    manifest_path.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    digests = _file_digests(tmp)  # every file hashed once, for the sha256 and for files.sha256
    manifest["sha256"] = hash_split_folder(tmp, digests)
    manifest_path.write_text(json.dumps(manifest, indent=2, sort_keys=True) + "\n")
    write_files_manifest(tmp, digests)
    Split.load(tmp)  # refuse to install a split we cannot read back
    if dest.exists():
        shutil.rmtree(dest)
    os.replace(tmp, dest)


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_stale_partials(dest: Path) -> list[Path]:
    """Remove the partial build folders ``.<name>.<pid>.*`` of ``dest`` whose build process is
    gone (a build killed with SIGKILL leaves one); returns what was removed."""
    removed = []
    for p in Path(dest).parent.glob(f".{Path(dest).name}.*"):
        parts = p.name.split(".")
        pid = parts[2] if len(parts) > 3 else ""
        if p.is_dir() and pid.isdigit() and not _pid_alive(int(pid)):
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


def _build_into(dest: Path, expected_id: str, version: str, run: Callable[[Path], None]) -> Path:
    dest.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_partials(dest)
    tmp = Path(tempfile.mkdtemp(prefix=f".{dest.name}.{os.getpid()}.", dir=dest.parent))
    try:
        from .imageio import follow_umask

        follow_umask(tmp, folder=True)
        run(tmp)
        _finish(tmp, dest, expected_id, version)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return dest


def build_split(
    spec: SplitSpec, data: Path, progress: Callable[[float, float, str], None] | None = None, force: bool = False
) -> Path:
    """Build ``spec`` under ``data`` unless already built; returns the split folder."""
    from .loading import import_object

    dest = split_dir(spec, data)
    if (dest / "split.json").is_file() and not force:
        return dest
    builder = import_object(spec.build, what=f"split builder {spec.id!r}")
    return _build_into(dest, spec.id, spec.version, lambda tmp: builder(tmp, progress or (lambda *a: None)))


def custom_split_dir(name: str, data: Path) -> Path:
    return data / "splits" / "custom" / check_id("split", name)


def build_custom_split(
    pairs_file: str | Path,
    name: str,
    data: Path,
    progress: Callable[[float, float, str], None] | None = None,
    overrides: dict[str, Any] | None = None,
) -> Path:
    """``texmorph build --pairs FILE --name NAME``: the user's own pairs, through the builder
    registered under the ``texmorph.builders`` entry-point group as ``pairs``.

    The builder's signature: ``build(pairs_file, name, out, progress, overrides) -> None``
    (it writes a split folder into ``out``, like a split spec's builder).
    """
    if name in registry.splits.all():
        raise TexmorphError(f"split id {name!r} is a built-in split; choose another --name")
    pairs_file = Path(pairs_file)
    if not pairs_file.is_file():
        raise TexmorphError(f"pairs file {pairs_file} does not exist")
    builder = registry.builder("pairs")
    dest = custom_split_dir(name, data)
    return _build_into(
        dest,
        name,
        "custom",
        lambda tmp: builder(pairs_file, name, tmp, progress or (lambda *a: None), dict(overrides or {})),
    )


def repair_command(root: Path) -> str:
    """The command that rebuilds the split in ``root`` (its files re-rendered where damaged)."""
    try:
        manifest = json.loads((Path(root) / "split.json").read_text())
    except (OSError, ValueError):
        manifest = {}
    sid = manifest.get("id", "ID")
    if manifest.get("version") == "custom":
        return f"texmorph build --pairs <your pairs file> --name {sid} --force"
    return f"texmorph build --split {sid} --force"


def verify_split(root: Path) -> str:
    """Recompute the split's sha256; raise, naming the damaged files (from ``files.sha256``)
    and the command that repairs them, if it differs from the one recorded. Returns the sha256."""
    return verified_digests(root)[0]


def verified_digests(root: Path) -> tuple[str, dict[str, str]]:
    """:func:`verify_split`, also returning the verified ``{relative path: sha256}`` of every
    hashed file, for :func:`check_unchanged` later."""
    root = Path(root)
    try:
        manifest = json.loads((root / "split.json").read_text())
    except (OSError, ValueError) as e:
        raise TexmorphError(
            f"split folder {root}: split.json cannot be read ({type(e).__name__}: {e}); "
            f"rebuild it with `{repair_command(root)}`"
        ) from None
    digests = _file_digests(root)
    actual = hash_split_folder(root, digests)
    if manifest.get("sha256") == actual:
        return actual, digests
    detail = ""
    if (root / FILES_MANIFEST).is_file():
        bad = damaged_files(root, digests)
        parts = [f"{k} {len(v)}: {', '.join(v[:5])}{' ...' if len(v) > 5 else ''}" for k, v in bad.items() if v]
        detail = ("; " + "; ".join(parts)) if parts else "; every file matches files.sha256, so split.json changed"
    raise TexmorphError(
        f"split folder {root} does not match its recorded sha256 ({str(manifest.get('sha256'))[:12]} recorded, "
        f"{actual[:12]} found): it was modified{detail}. Scores on it would not be the benchmark's; rebuild it "
        f"with `{repair_command(root)}` (damaged cached renders are rendered again)"
    )


def check_unchanged(root: Path, digests: Mapping[str, str], pairs: list[str] | tuple[str, ...]) -> None:
    """Raise, naming them, if the files of ``pairs`` that scoring reads (``<pair>/eval/`` and
    ``<pair>/truth/``: the ground truth) differ from ``digests`` (:func:`verified_digests` when
    the run started): a method's program that changed the ground truth while it ran must not
    be scored on its own answers."""
    root = Path(root)
    bad: list[str] = []
    for pid in pairs:
        for sub in ("eval", "truth"):
            prefix = f"{pid}/{sub}/"
            want = {r: d for r, d in digests.items() if r.startswith(prefix)}
            have = (
                {f"{prefix}{r}": d for r, d in folder_digests(root / pid / sub).items()}
                if (root / pid / sub).is_dir()
                else {}
            )
            bad += [f"{r} (missing)" for r in sorted(set(want) - set(have))]
            bad += [f"{r} (changed)" for r in sorted(r for r in set(want) & set(have) if want[r] != have[r])]
            bad += [f"{r} (new)" for r in sorted(set(have) - set(want))]
    if bad:
        raise TexmorphError(
            f"the ground truth of split folder {root} changed while the run was going ({len(bad)} file(s): "
            f"{', '.join(bad[:6])}{' ...' if len(bad) > 6 else ''}): nothing is scored on it. A method must not "
            f"write into the split; rebuild it with `{repair_command(root)}` and run again"
        )


def pending_build(name_or_path: str, data: Path) -> SplitSpec | None:
    """The registered split that :func:`load_split` would have to build first, else None."""
    if (Path(name_or_path) / "split.json").is_file():
        return None
    specs = registry.splits.all()
    if name_or_path not in specs or (split_dir(specs[name_or_path], data) / "split.json").is_file():
        return None
    return specs[name_or_path]


def load_split(
    name_or_path: str,
    data: Path | None = None,
    build: bool = True,
    progress: Callable[[float, float, str], None] | None = None,
) -> Split:
    """A split by path to a split folder, by registered id (built on first use), or by the
    name of a custom split built with `texmorph build --pairs`."""
    p = Path(name_or_path)
    if (p / "split.json").is_file():
        return Split.load(p)
    data = data or data_dir()
    specs = registry.splits.all()
    if name_or_path not in specs:
        if (custom_split_dir(name_or_path, data) / "split.json").is_file():
            return Split.load(custom_split_dir(name_or_path, data))
        if not any(b.id == name_or_path for b in registry.splits.broken):
            raise UnknownIdError("split", name_or_path, [*specs, *(c["id"] for c in custom_splits(data))])
    spec = registry.split(name_or_path)
    root = split_dir(spec, data)
    if not (root / "split.json").is_file():
        if not build:
            raise TexmorphError(f"split {spec.id!r} is not built; run `texmorph build --split {spec.id}`")
        build_split(spec, data, progress)
    return Split.load(root)


def custom_splits(data: Path) -> list[dict[str, Any]]:
    """Custom splits built with `texmorph build --pairs` (read from their manifests)."""
    out = []
    for m in sorted((data / "splits" / "custom").glob("*/split.json")):
        try:
            d = json.loads(m.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        pairs = d.get("pairs", [])
        out.append(
            {
                "id": d.get("id", m.parent.name),
                "version": d.get("version", "custom"),
                "pairs": len(pairs),
                "resolution": "x".join(map(str, d.get("resolution", []))),
                "K": len(d.get("times", [])),
                "groups": len({p.get("group", "") for p in pairs}),
                "categories": len({c for p in pairs for c in p.get("category", [])}),
                "description": d.get("description", f"custom split ({m.parent})"),
            }
        )
    return out
