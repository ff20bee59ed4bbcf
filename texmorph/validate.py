"""Validation of a predictions folder against a split (formats.md, "Predictions").

Every problem is collected, not only the first, so that a submitter fixes them all in
one go. ``validate_predictions`` never writes anything.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

from .errors import ID_PATTERN, TexmorphError
from .imageio import inspect_png
from .types import Split

__all__ = [
    "validate_predictions",
    "ValidationReport",
    "SubmissionError",
    "PREDICTIONS_FORMAT_VERSION",
    "frame_name",
    "MAX_GEOMETRY_BYTES",
    "MAX_MANIFEST_BYTES",
]

PREDICTIONS_FORMAT_VERSION = 1
MAX_MANIFEST_BYTES = 1 << 20  # predictions.json
MAX_GEOMETRY_BYTES = 256 << 20  # one geometry/<k>.ply or correspondence.npz
OPTIONAL_PAIR_ENTRIES = ("geometry", "correspondence.npz", "gaussians")
IGNORED_TOP_LEVEL = ("predictions.json", "results.json", "README.md", "README.txt", "sheets")
MAX_LISTED = 20  # per kind of problem, before "... and N more"
MAX_SECONDS_PER_PAIR = 30 * 24 * 3600.0  # a reported time beyond this is a typo or a game, not a measurement
#: The method card's free-text fields in predictions.json and their length limits (characters).
METHOD_TEXT_FIELDS = {
    "name": 200,
    "version": 100,
    "description": 4000,
    "paper": 500,
    "code": 500,
    "url": 500,
    "license": 200,
}


def frame_name(k: int) -> str:
    return f"{k:03d}.png"


def _check_gaussians(f: Path, root: Path, K: int, rep: "ValidationReport") -> None:
    """``gaussians/<k>.ply``: a frame number of the split, a 3DGS PLY whose size is what its header
    says, at most MAX_GAUSSIANS_BYTES (the viewers read these files)."""
    from .splats import MAX_GAUSSIANS_BYTES, inspect_gaussians_ply

    rel = f.relative_to(root)
    if f.parent.name != "gaussians" or f.name not in {frame_name(k).replace(".png", ".ply") for k in range(K)}:
        rep.errors.append(
            f"{rel}: unexpected file; Gaussians are gaussians/000.ply .. "
            f"{frame_name(K - 1).replace('.png', '.ply')} for K = {K}"
        )
    elif f.stat().st_size > MAX_GAUSSIANS_BYTES:
        rep.errors.append(f"{rel} is {f.stat().st_size} bytes; limit {MAX_GAUSSIANS_BYTES} for a gaussians/<k>.ply")
    else:
        try:
            inspect_gaussians_ply(f)
        except (TexmorphError, OSError) as e:
            rep.errors.append(f"{rel}: {e}")


def max_frame_bytes(width: int, height: int) -> int:
    """A generous bound on an honest 8-bit RGBA PNG (uncompressed size plus slack)."""
    return 4 * width * height + height * 64 + (1 << 16)


class SubmissionError(TexmorphError):
    """A predictions folder with problems; ``report`` lists every one of them."""

    def __init__(self, report: "ValidationReport"):
        self.report = report
        super().__init__(report.format())


@dataclass
class ValidationReport:
    root: Path
    split_id: str
    errors: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    manifest: dict[str, Any] = field(default_factory=dict)
    rgb_frames: int = 0  # frames given as RGB (need the declared background)

    @property
    def ok(self) -> bool:
        return not self.errors

    def format(self) -> str:
        lines = [
            f"Predictions {self.root} against split {self.split_id!r}: "
            f"{len(self.errors)} problem(s), {len(self.warnings)} warning(s)."
        ]
        lines += [f"  error: {e}" for e in _clip(self.errors)]
        lines += [f"  warning: {w}" for w in _clip(self.warnings)]
        return "\n".join(lines)


def _clip(items: list[str]) -> list[str]:
    return (
        items
        if len(items) <= 3 * MAX_LISTED
        else items[: 3 * MAX_LISTED] + [f"... and {len(items) - 3 * MAX_LISTED} more"]
    )


def _check_manifest(root: Path, split: Split, rep: ValidationReport) -> None:
    """``predictions.json``: read within its limits, then its header, its method record and its costs."""
    m = _read_manifest(root / "predictions.json", rep)
    if m is None:
        return
    rep.manifest = m
    _check_header(m, split, rep)
    _check_method(m, rep)
    _check_background(m, rep)
    _check_seconds(m, split, rep)


def _read_manifest(path: Path, rep: ValidationReport) -> dict[str, Any] | None:
    """The manifest as a JSON object (no NaN, no number beyond a double, no integer of more than 18 digits),
    or None with the reason in ``rep``."""
    if not path.is_file():
        rep.errors.append("predictions.json is missing (see docs/formats.md, 'Predictions')")
        return None
    if path.stat().st_size > MAX_MANIFEST_BYTES:
        rep.errors.append(f"predictions.json is {path.stat().st_size} bytes; the limit is {MAX_MANIFEST_BYTES}")
        return None
    try:
        m = json.loads(path.read_text(), parse_constant=_no_constant, parse_int=_bounded_int, parse_float=_finite_float)
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        rep.errors.append(f"predictions.json is not valid JSON: {e}")
        return None
    except ValueError as e:  # NaN / Infinity / 1e999, or an integer too long to be a count or a time
        rep.errors.append(f"predictions.json: {e}")
        return None
    if not isinstance(m, dict):
        rep.errors.append("predictions.json must hold a JSON object")
        return None
    return m


def _check_header(m: dict[str, Any], split: Split, rep: ValidationReport) -> None:
    """Format, version, split, times and track: what the frames are of."""
    if m.get("format") != "texmorph-predictions":
        rep.errors.append(f"predictions.json: 'format' must be 'texmorph-predictions', got {m.get('format')!r}")
    fv = m.get("format_version")
    if fv != PREDICTIONS_FORMAT_VERSION:
        rep.errors.append(
            f"predictions.json: format_version {fv!r} is not supported (expected {PREDICTIONS_FORMAT_VERSION})"
        )
    if m.get("split") != split.id:
        rep.errors.append(f"predictions.json: split is {m.get('split')!r}, but scoring against {split.id!r}")
    times = m.get("times")
    if (
        not isinstance(times, list)
        or len(times) != split.K
        or not all(isinstance(t, (int, float)) and math.isclose(t, s, abs_tol=1e-6) for t, s in zip(times, split.times))
    ):
        rep.errors.append(f"predictions.json: times must equal the split's {list(split.times)}, got {times!r}")
    if m.get("track") not in ("multiview", "image-pair"):
        rep.errors.append(f"predictions.json: track must be 'multiview' or 'image-pair', got {m.get('track')!r}")


def _check_method(m: dict[str, Any], rep: ValidationReport) -> None:
    """The method record: its id, its text fields within their limits, the inputs it declares (within its track)."""
    method = m.get("method")
    if not isinstance(method, dict) or not isinstance(method.get("id"), str) or not ID_PATTERN.match(method["id"]):
        rep.errors.append(
            "predictions.json: method.id must be an id matching [a-z0-9][a-z0-9_-]*, got "
            f"{(method or {}).get('id') if isinstance(method, dict) else method!r}"
        )
    for key, limit in METHOD_TEXT_FIELDS.items():
        v = method.get(key) if isinstance(method, dict) else None
        if v is not None and (not isinstance(v, str) or len(v) > limit):
            rep.errors.append(
                f"predictions.json: method.{key} must be text of at most {limit} characters, got "
                + (f"{len(v)} characters" if isinstance(v, str) else f"{type(v).__name__} {v!r:.40}")
            )
    inputs = method.get("inputs") if isinstance(method, dict) else None
    if inputs is not None:
        from .method import INPUTS

        if not isinstance(inputs, list) or not all(isinstance(i, str) and i in INPUTS for i in inputs):
            rep.errors.append(
                f"predictions.json: method.inputs must be a list of the inputs the method used, "
                f"from {list(INPUTS)}; got {inputs!r}"
            )
        elif "endpoints" in inputs and m.get("track") != "image-pair":
            rep.errors.append(
                "predictions.json: method.inputs names 'endpoints' (the ground-truth renders at the "
                f"evaluation cameras), which only the image-pair track may use; track is "
                f"{m.get('track')!r}"
            )


def _check_background(m: dict[str, Any], rep: ValidationReport) -> None:
    """The colour RGB frames were composited over, if declared: three numbers in [0, 1]."""
    bg = m.get("background")
    if bg is not None and not (
        isinstance(bg, list) and len(bg) == 3 and all(isinstance(b, (int, float)) and 0 <= b <= 1 for b in bg)
    ):
        rep.errors.append(f"predictions.json: background must be three numbers in [0, 1], got {bg!r}")


def _check_seconds(m: dict[str, Any], split: Split, rep: ValidationReport) -> None:
    """``seconds_per_pair``: pairs of the split, each a finite time within 30 days."""
    spp = m.get("seconds_per_pair", {})
    if not isinstance(spp, dict):
        rep.errors.append(f"predictions.json: seconds_per_pair must map pair ids to seconds, got {type(spp).__name__}")
        return
    known = {p.id for p in split.pairs}
    bad = {
        k: v
        for k, v in spp.items()
        if isinstance(v, bool)
        or not isinstance(v, (int, float))
        or not math.isfinite(v)
        or not 0 <= v <= MAX_SECONDS_PER_PAIR
    }
    if bad:
        rep.errors.append(
            "predictions.json: seconds_per_pair must map pair ids to finite seconds in "
            f"[0, {MAX_SECONDS_PER_PAIR:g}] (30 days), got " + ", ".join(_clip([f"{k}: {v!r}" for k, v in bad.items()]))
        )
    unknown = sorted(set(spp) - known)
    if unknown:
        rep.errors.append(
            f"predictions.json: seconds_per_pair names pairs that are not in split {split.id!r}: "
            + ", ".join(_clip(unknown))
            + f" (pairs: {', '.join(_clip(sorted(known)))})"
        )


def _no_constant(name: str):
    raise ValueError(f"{name} is not a number a submission may report (use a finite value or leave the key out)")


def _finite_float(text: str) -> float:
    v = float(text)
    if not math.isfinite(v):
        raise ValueError(f"the number {text[:20]} is beyond the range of a double (it reads as {v}); no field takes it")
    return v


def _bounded_int(text: str) -> int:
    if len(text.lstrip("-")) > 18:
        raise ValueError(f"the integer {text[:20]}... has {len(text.lstrip('-'))} digits; no field takes more than 18")
    return int(text)


def _inside(root: Path, p: Path) -> bool:
    try:
        p.resolve().relative_to(root)
        return True
    except ValueError:
        return False


def validate_predictions(
    root: str | Path, split: Split, pairs: Iterable[str] | None = None, check_manifest: bool = True
) -> ValidationReport:
    """Check every file a submission must have, and nothing it must not.

    ``pairs`` limits the check to some pairs (``texmorph eval`` scores the pairs that
    ran); by default every pair of the split is required.
    """
    root = Path(root)
    rep = ValidationReport(root, split.id)
    if not root.is_dir():
        rep.errors.append(f"{root} is not a folder")
        return rep
    real_root = root.resolve()
    if check_manifest:
        _check_manifest(root, split, rep)
    _check_top_level(root, real_root, split, rep)
    empty_frames = 0
    for pid in list(pairs) if pairs is not None else [p.id for p in split.pairs]:
        empty_frames += _check_pair(root, real_root, split, pid, rep)
    if rep.rgb_frames and check_manifest and rep.manifest and rep.manifest.get("background") is None:
        rep.errors.append(
            f"{rep.rgb_frames} frame(s) are RGB without alpha, but predictions.json declares no "
            "'background' colour to recover alpha from"
        )
    if empty_frames:
        rep.warnings.append(f"{empty_frames} frame(s) are entirely transparent (valid, but they score as empty)")
    return rep


def _check_top_level(root: Path, real_root: Path, split: Split, rep: ValidationReport) -> None:
    """The folder's entries: pair folders of the split (and the files it may hold beside them), no link out."""
    known = {p.id for p in split.pairs}
    for entry in sorted(root.iterdir()):
        name = entry.name
        if name in IGNORED_TOP_LEVEL or name.startswith("."):
            continue
        if not ID_PATTERN.match(name):
            rep.errors.append(f"unexpected entry {name!r}: pair folders must be pair ids matching [a-z0-9][a-z0-9_-]*")
        elif name not in known:
            rep.errors.append(f"unknown pair {name!r}: split {split.id!r} has pairs {sorted(known)}")
        elif not entry.is_dir():
            rep.errors.append(f"{name} must be a folder")
        if entry.is_symlink() and not _inside(real_root, entry):
            rep.errors.append(f"{name} is a link that points outside the predictions folder")


def _check_pair(root: Path, real_root: Path, split: Split, pid: str, rep: ValidationReport) -> int:
    """One pair's folder: its camera folders and optional entries, then every frame; returns how many of
    its frames are entirely transparent."""
    pair = split.pair(pid)
    pdir = root / pid
    if not pdir.is_dir():
        rep.errors.append(
            f"pair {pid}: folder missing (expected {pid}/<camera>/<k>.png for cameras {list(pair.cameras)})"
        )
        return 0
    for entry in sorted(pdir.iterdir()):
        if entry.name.startswith("."):
            continue
        if entry.name in OPTIONAL_PAIR_ENTRIES:
            files = [entry] if entry.is_file() else [f for f in entry.rglob("*") if f.is_file()]
            for f in files:
                if not _inside(real_root, f):
                    rep.errors.append(f"{f.relative_to(root)} points outside the predictions folder")
                elif f.stat().st_size > MAX_GEOMETRY_BYTES:
                    rep.errors.append(f"{f.relative_to(root)} is {f.stat().st_size} bytes; limit {MAX_GEOMETRY_BYTES}")
                elif entry.name == "gaussians":
                    _check_gaussians(f, root, split.K, rep)
            continue
        if entry.name not in pair.cameras:
            rep.errors.append(
                f"pair {pid}: unknown camera {entry.name!r}; cameras are {list(pair.cameras)}"
                f" (optional entries: {list(OPTIONAL_PAIR_ENTRIES)})"
            )
    empty_frames = 0
    for cid in pair.cameras:
        cdir = pdir / cid
        if not cdir.is_dir():
            rep.errors.append(f"pair {pid}, camera {cid}: folder missing")
            continue
        expected = {frame_name(k) for k in range(split.K)}
        for f in sorted(cdir.iterdir()):
            if f.name not in expected and not f.name.startswith("."):
                rep.errors.append(
                    f"{pid}/{cid}/{f.name}: unexpected file; frames are 000.png .. "
                    f"{frame_name(split.K - 1)} for K = {split.K}"
                )
        frames = (f"{pid}/{cid}/{frame_name(k)}" for k in range(split.K))
        empty_frames += sum(_check_frame(root, real_root, split, rel, k, rep) for k, rel in enumerate(frames))
    return empty_frames


def _check_frame(root: Path, real_root: Path, split: Split, rel: str, k: int, rep: ValidationReport) -> bool:
    """One frame: present, a regular file inside the folder, within the size limit, a PNG of the split's
    resolution (from its header, before decoding); returns whether it is entirely transparent."""
    W, H = split.resolution
    limit = max_frame_bytes(W, H)
    f = root / rel
    if not f.exists() and not f.is_symlink():
        rep.errors.append(f"{rel}: missing (t = {split.times[k]:g})")
        return False
    if not _inside(real_root, f):
        rep.errors.append(f"{rel}: points outside the predictions folder")
        return False
    if not f.is_file():
        rep.errors.append(f"{rel}: not a regular file")
        return False
    size = f.stat().st_size
    if size > limit:
        rep.errors.append(f"{rel}: {size} bytes, over the {limit}-byte limit for a {W}x{H} frame")
        return False
    problem, info = inspect_png(f, expected_size=(W, H))  # the size from the header, before decoding
    if problem:
        rep.errors.append(f"{rel}: {problem}")
        return False
    if info["mode"] == "RGB":
        rep.rgb_frames += 1
        return False
    return _fully_transparent(f)


def _fully_transparent(path: Path) -> bool:
    from PIL import Image

    with Image.open(path) as im:
        lo, hi = im.getchannel("A").getextrema()
    return hi == 0
