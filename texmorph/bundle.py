"""Submission bundles: one ``.tar.gz`` with the predictions, a manifest of hashes, the method
card and (when present) the results (docs/formats.md, "Submission bundles").

``texmorph pack PRED --out SUBMISSION.tar.gz`` writes one; ``texmorph score
SUBMISSION.tar.gz --split ID`` reads one. Reading is hostile-input code: a bundle comes from
someone else. Every member is checked before anything is extracted: only regular files and
folders, relative names that stay inside the bundle (no ``..``, no absolute paths, no
backslashes or NUL), no duplicates, no member below a name that is a file, at most
:data:`MAX_MEMBERS` members, at most :data:`MAX_FILE_BYTES` per file and :data:`MAX_TOTAL_BYTES`
in all (the declared sizes, read from the tar headers while streaming, so a decompression bomb
stops at the limit; :func:`split_limits` narrows both to what one split can need); then the
extracted files must match the manifest's sizes and sha256 exactly, and the frames go
through the same validator as a folder (which reads each PNG's dimensions from its header
before decoding it).
"""

from __future__ import annotations

import io
import json
import os
import tarfile
import time
from pathlib import Path, PurePosixPath
from typing import Any

from .errors import TexmorphError
from .hashing import file_sha256 as _sha256  # the split manifest's file hash

__all__ = [
    "pack",
    "extract",
    "read_manifest",
    "split_limits",
    "is_bundle",
    "inputs_in_words",
    "BUNDLE_FORMAT",
    "BUNDLE_FORMAT_VERSION",
    "MAX_MEMBERS",
    "MAX_FILE_BYTES",
    "MAX_TOTAL_BYTES",
    "GEOMETRY_BYTES_PER_PAIR",
]

BUNDLE_FORMAT = "texmorph-bundle"
BUNDLE_FORMAT_VERSION = 1
MANIFEST = "manifest.json"
PREDICTIONS = "predictions"
#: Limits on what a bundle may hold (checked before extraction).
MAX_MEMBERS = 200_000  # full: 47 pairs x 8 cameras x 11 frames = 4136 frames, plus geometry
MAX_FILE_BYTES = 256 << 20  # the geometry limit of the validator
MAX_TOTAL_BYTES = 8 << 30
MAX_MANIFEST_BYTES = 64 << 20
#: What one pair's optional outputs (geometry/<k>.ply, correspondence.npz, gaussians/<k>.ply) may add up to in a
#: bundle checked against a split (SemMorph3D writes about 2 MB per mesh, 11 of them per pair).
GEOMETRY_BYTES_PER_PAIR = 128 << 20
#: The top-level files (predictions.json, results.json, a README) of a bundle checked against a split.
TOP_LEVEL_BYTES = 64 << 20

_CARD_KEYS = ("id", "name", "version", "description", "url", "code", "paper", "license", "config", "inputs")
#: How the card says what a method declares it used (texmorph.method.INPUTS).
_INPUT_WORDS = {
    "source_views": "the input views of A",
    "target_views": "the input views of B",
    "source_mesh": "the ground-truth mesh of A",
    "target_mesh": "the ground-truth mesh of B",
    "endpoints": "the ground-truth endpoint images at each evaluation camera",
}
_TRACK_INPUTS = {
    "multiview": "the input views of A and B and the evaluation cameras",
    "image-pair": "the ground-truth endpoint images at each evaluation camera",
}


def inputs_in_words(inputs: Any, track: Any) -> str:
    """What a submission declared it used (``method.inputs``), in words; when it declared
    nothing, says so and what its track gives a method."""
    if isinstance(inputs, (list, tuple)) and inputs:
        words = ", ".join(_INPUT_WORDS.get(str(i), str(i)) for i in inputs)
        return f"{words} (declared: {', '.join(map(str, inputs))})"
    given = _TRACK_INPUTS.get(track) if isinstance(track, str) else None
    return f"not declared (the {track} track gives {given})" if given else "not declared"


def split_limits(split: Any) -> dict[str, int]:
    """``max_members`` and ``max_total_bytes`` for :func:`extract`: what a submission to
    ``split`` can need (every frame at the largest 8-bit RGBA PNG of its resolution, the
    geometry allowance per pair, the top-level files; never above the general limits), so
    that a bundle of zeros is refused from its tar headers long before the general limits."""
    from .validate import max_frame_bytes

    W, H = split.resolution
    frames = sum(len(p.cameras) for p in split.pairs) * split.K
    pairs = len(split.pairs)
    # per pair: its folder, geometry/ and gaussians/, a folder per camera; K geometry and K Gaussian files
    # and correspondence.npz
    folders = pairs * (3 + max((len(p.cameras) for p in split.pairs), default=0))
    total = frames * max_frame_bytes(W, H) + pairs * GEOMETRY_BYTES_PER_PAIR + TOP_LEVEL_BYTES
    return {
        "max_members": min(MAX_MEMBERS, frames + pairs * (2 * split.K + 1) + folders + 16),
        "max_total_bytes": min(MAX_TOTAL_BYTES, total),
    }


def is_bundle(path: str | os.PathLike) -> bool:
    """Whether ``path`` names a bundle file (``.tar.gz`` / ``.tgz``) rather than a folder."""
    p = Path(path)
    return p.is_file() and (p.name.endswith(".tar.gz") or p.name.endswith(".tgz"))


def pack(pred: str | os.PathLike, out: str | os.PathLike, inputs_used: str = "") -> Path:
    """Write ``pred`` (a predictions folder) as a bundle at ``out``; returns ``out``.

    The method card comes from ``predictions.json`` (``method``, ``track``, ``hardware``,
    ``seconds_per_pair``; ``inputs_used`` in words from the declared ``method.inputs`` unless
    given); ``results.json`` is included when the folder has one. Links and anything that is
    not a regular file are refused, as the reader would refuse them.
    """
    pred, out = Path(pred), Path(out)
    if not (pred / "predictions.json").is_file():
        raise TexmorphError(f"{pred}: not a predictions folder (no predictions.json; see docs/formats.md)")
    if not (out.name.endswith(".tar.gz") or out.name.endswith(".tgz")):
        raise TexmorphError(f"--out must end in .tar.gz or .tgz, got {out.name!r}")
    try:
        m = json.loads((pred / "predictions.json").read_text())
    except (json.JSONDecodeError, UnicodeDecodeError, ValueError) as e:
        raise TexmorphError(f"{pred / 'predictions.json'} is not valid JSON: {e}") from e
    files: dict[str, dict[str, Any]] = {}
    for f in sorted(pred.rglob("*")):
        rel = f.relative_to(pred).as_posix()
        if any(part.startswith(".") for part in f.relative_to(pred).parts):
            continue  # hidden files (partial writes, editor files) are not part of a submission
        if f.is_symlink() or not (f.is_file() or f.is_dir()):
            raise TexmorphError(f"{f}: links and special files cannot be packed (copy the file in instead)")
        if f.is_file():
            files[f"{PREDICTIONS}/{rel}"] = {"size": f.stat().st_size, "sha256": _sha256(f)}
    method = m.get("method") if isinstance(m.get("method"), dict) else {}
    secs = m.get("seconds_per_pair") if isinstance(m.get("seconds_per_pair"), dict) else {}
    card = {
        **{k: method.get(k) for k in _CARD_KEYS if k in method},
        "track": m.get("track"),
        "split": m.get("split"),
        "hardware": m.get("hardware", ""),
        "inputs_used": inputs_used or inputs_in_words(method.get("inputs"), m.get("track")),
        "seconds_per_pair": secs,
    }
    manifest = {
        "format": BUNDLE_FORMAT,
        "format_version": BUNDLE_FORMAT_VERSION,
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "card": card,
        "files": files,
        "results": f"{PREDICTIONS}/results.json" if f"{PREDICTIONS}/results.json" in files else None,
    }
    from . import __version__

    manifest["texmorph_version"] = __version__
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(f".{out.name}.partial")
    try:
        with tarfile.open(tmp, "w:gz", format=tarfile.PAX_FORMAT) as tar:
            data = json.dumps(manifest, indent=1, sort_keys=True).encode()
            info = tarfile.TarInfo(MANIFEST)
            info.size, info.mtime, info.mode = len(data), int(time.time()), 0o644
            tar.addfile(info, io.BytesIO(data))
            for name in files:
                src = pred / name[len(PREDICTIONS) + 1 :]
                info = tar.gettarinfo(str(src), arcname=name)
                info.uid = info.gid = 0
                info.uname = info.gname = ""
                with open(src, "rb") as fh:
                    tar.addfile(info, fh)
        os.replace(tmp, out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return out


def read_manifest(bundle: str | os.PathLike) -> dict[str, Any]:
    """The manifest of ``bundle``, read from its first member (where `pack` writes it) without
    reading further: what a reader needs (the split it was made for) before extracting it
    with :func:`split_limits`. Raises :class:`TexmorphError` naming the bundle."""
    bundle = Path(bundle)
    try:
        with tarfile.open(bundle, "r:*") as tar:
            info = tar.next()
            if info is None or info.name != MANIFEST or not info.isreg():
                raise TexmorphError(
                    f"{bundle}: the first member must be {MANIFEST} (as `texmorph pack` writes it), "
                    f"got {info.name if info is not None else 'an empty archive'!r}"
                )
            if info.size > MAX_MANIFEST_BYTES:
                raise TexmorphError(f"{bundle}: {MANIFEST} is {info.size} bytes (limit {MAX_MANIFEST_BYTES})")
            member = tar.extractfile(info)
            if member is None:
                raise TexmorphError(f"{bundle}: {MANIFEST} is not a regular file")
            data = member.read()
    except (tarfile.TarError, OSError, EOFError, zlib_error()) as e:
        raise TexmorphError(f"{bundle}: not a readable .tar.gz bundle ({type(e).__name__}: {e})") from e
    try:
        manifest = json.loads(data)
    except (ValueError, UnicodeDecodeError) as e:
        raise TexmorphError(f"{bundle}: {MANIFEST} is not valid JSON: {e}") from e
    if not isinstance(manifest, dict) or manifest.get("format") != BUNDLE_FORMAT:
        raise TexmorphError(f"{bundle}: {MANIFEST} is not a texmorph bundle manifest (format {BUNDLE_FORMAT!r})")
    return manifest


def _check_name(name: str) -> str | None:
    """Why a member name is not acceptable, or None."""
    if not name or "\x00" in name or "\\" in name:
        return "empty, NUL or backslash in the name"
    if name.startswith("/") or (len(name) > 1 and name[1] == ":"):
        return "an absolute path"
    parts = PurePosixPath(name).parts
    if any(p in ("..",) for p in parts):
        return "a path that leaves the bundle (..)"
    if parts and parts[0] not in (MANIFEST, PREDICTIONS):
        return f"outside {MANIFEST} and {PREDICTIONS}/"
    return None


def extract(
    bundle: str | os.PathLike,
    dest: str | os.PathLike,
    max_members: int = MAX_MEMBERS,
    max_file_bytes: int = MAX_FILE_BYTES,
    max_total_bytes: int = MAX_TOTAL_BYTES,
) -> tuple[Path, dict]:
    """Check ``bundle`` and extract its predictions under ``dest`` (which must not exist or be
    empty); returns ``(predictions folder, manifest)``. Raises :class:`TexmorphError` listing
    every problem found; nothing is left under ``dest`` when it raises."""
    bundle, dest = Path(bundle), Path(dest)
    if dest.exists() and any(dest.iterdir()):
        raise TexmorphError(f"{dest} exists and is not empty; extract a bundle into a new folder")
    problems: list[str] = []
    try:
        tar = tarfile.open(bundle, "r:*")
    except (tarfile.TarError, OSError, EOFError) as e:
        raise TexmorphError(f"{bundle}: not a readable .tar.gz bundle ({type(e).__name__}: {e})") from e
    with tar:
        members = _scan_members(tar, max_members, max_file_bytes, max_total_bytes, problems)
        by_name = {str(PurePosixPath(m.name.rstrip("/"))): m for m in members}
        _check_layout(by_name, problems)
        manifest = _read_manifest(tar, by_name, problems)
        listed = _check_listing(manifest, by_name, problems) if isinstance(manifest, dict) and manifest else None
        if problems:
            raise TexmorphError(
                f"{bundle}: refused, {len(problems)} problem(s):\n  "
                + "\n  ".join(problems[:50])
                + (f"\n  ... and {len(problems) - 50} more" if len(problems) > 50 else "")
            )
        _extract_checked(tar, bundle, dest, members, listed or {})
    return dest / PREDICTIONS, manifest


def _scan_members(
    tar: tarfile.TarFile, max_members: int, max_file_bytes: int, max_total_bytes: int, problems: list[str]
) -> list[tarfile.TarInfo]:
    """The archive's members that may be extracted (plain files and folders with safe, distinct names),
    read header by header so that the limits stop a bomb early; what is wrong goes to ``problems``."""
    members: list[tarfile.TarInfo] = []
    seen: set[str] = set()
    total = 0
    try:
        for info in tar:  # streamed: headers are read one by one, so the limits stop a bomb early
            if len(members) >= max_members:
                problems.append(f"more than {max_members} members (limit {max_members})")
                break
            name = info.name.rstrip("/")
            why = _check_name(info.name)
            if why:
                problems.append(f"member {info.name!r}: {why}")
                continue
            norm = str(PurePosixPath(name))
            if norm in seen:
                problems.append(f"member {info.name!r}: duplicate name")
                continue
            seen.add(norm)
            if info.issym() or info.islnk():
                problems.append(f"member {info.name!r}: a link (to {info.linkname!r}); bundles hold files only")
                continue
            if not (info.isreg() or info.isdir()):
                problems.append(f"member {info.name!r}: a device, FIFO or other special file")
                continue
            if info.isreg():
                if info.size > max_file_bytes:
                    problems.append(
                        f"member {info.name!r}: {info.size} bytes, over the {max_file_bytes}-byte limit per file"
                    )
                    break  # reading on would decompress it: stop here
                total += info.size
                if total > max_total_bytes:
                    problems.append(f"the members add up to more than {max_total_bytes} bytes (limit)")
                    break
            members.append(info)
    except (tarfile.TarError, OSError, EOFError, zlib_error()) as e:
        problems.append(f"the archive is damaged ({type(e).__name__}: {e})")
    return members


def _check_layout(by_name: dict[str, tarfile.TarInfo], problems: list[str]) -> None:
    """The predictions are a folder, and no member lies below a member that is a file."""
    files = {n for n, m in by_name.items() if m.isreg()}
    if PREDICTIONS in files:
        problems.append(f"member {PREDICTIONS!r} is a file; it must be the folder that holds the predictions")
    below: dict[str, list[str]] = {}
    for n in sorted(by_name):
        under = next((str(p) for p in PurePosixPath(n).parents if str(p) in files), None)
        if under is not None:
            below.setdefault(under, []).append(n)
    for under, names in below.items():
        problems.append(
            f"{len(names)} member(s) lie below {under!r}, which is a file, not a folder (e.g. {names[0]!r})"
        )


def _read_manifest(tar: tarfile.TarFile, by_name: dict[str, tarfile.TarInfo], problems: list[str]) -> Any:
    """The bundle's manifest (read only when nothing else is wrong, and within its size limit), or {}."""
    man_info = by_name.get(MANIFEST)
    manifest: Any = {}
    if man_info is None or not man_info.isreg():
        problems.append(f"no {MANIFEST} (a bundle is written by `texmorph pack`)")
    elif man_info.size > MAX_MANIFEST_BYTES:
        problems.append(f"{MANIFEST} is {man_info.size} bytes (limit {MAX_MANIFEST_BYTES})")
    elif not problems:
        try:
            member = tar.extractfile(man_info)
            if member is None:
                raise ValueError(f"{MANIFEST} is not a regular file")
            manifest = json.loads(member.read())
        except (ValueError, UnicodeDecodeError) as e:
            problems.append(f"{MANIFEST} is not valid JSON: {e}")
    if man_info is not None and not problems and not isinstance(manifest, dict):
        problems.append(f"{MANIFEST} must hold a JSON object")
    return manifest


def _check_listing(
    manifest: dict[str, Any], by_name: dict[str, tarfile.TarInfo], problems: list[str]
) -> dict[str, Any] | None:
    """The manifest's format and its ``files`` against the members (names and sizes; the sha256 are checked
    once extracted); returns ``files``, or None if it is not a mapping."""
    if manifest.get("format") != BUNDLE_FORMAT:
        problems.append(f"{MANIFEST}: format must be {BUNDLE_FORMAT!r}, got {manifest.get('format')!r}")
    elif manifest.get("format_version") != BUNDLE_FORMAT_VERSION:
        problems.append(
            f"{MANIFEST}: format_version {manifest.get('format_version')!r} is not supported "
            f"(expected {BUNDLE_FORMAT_VERSION})"
        )
    listed = manifest.get("files") if isinstance(manifest.get("files"), dict) else None
    if listed is None:
        problems.append(f"{MANIFEST}: 'files' must map names to size and sha256")
        return None
    present = {n for n, m in by_name.items() if m.isreg() and n != MANIFEST}
    for n in sorted(present - set(listed)):
        problems.append(f"member {n!r} is not in the manifest")
    for n in sorted(set(listed) - present):
        problems.append(f"the manifest lists {n!r}, which the bundle does not hold")
    for n in sorted(present & set(listed)):
        rec = listed[n]
        if not isinstance(rec, dict) or rec.get("size") != by_name[n].size:
            problems.append(
                f"member {n!r}: size {by_name[n].size}, the manifest says "
                f"{rec.get('size') if isinstance(rec, dict) else rec!r}"
            )
    return listed


def _extract_checked(
    tar: tarfile.TarFile, bundle: Path, dest: Path, members: list[tarfile.TarInfo], listed: dict[str, Any]
) -> None:
    """Extract the members but the manifest into ``dest`` and check every listed file's sha256; on any
    failure, nothing is left under ``dest``."""
    dest.mkdir(parents=True, exist_ok=True)
    try:
        tar.extractall(dest, members=[m for m in members if m.name.rstrip("/") != MANIFEST], filter="data")
        bad = []
        for n, rec in listed.items():
            got = _sha256(dest / n)
            if got != rec.get("sha256"):
                bad.append(f"{n}: sha256 {got[:16]}..., the manifest says {str(rec.get('sha256'))[:16]}...")
        if bad:
            raise TexmorphError(
                f"{bundle}: refused, {len(bad)} file(s) do not match the manifest:\n  " + "\n  ".join(bad[:50])
            )
    except BaseException:
        import shutil

        shutil.rmtree(dest, ignore_errors=True)
        raise


def zlib_error() -> type[BaseException]:
    import zlib

    return zlib.error
