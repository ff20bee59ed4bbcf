"""Finding and reading ``results.json`` files (layout: docs/formats.md, "Results")."""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

from texmorph.errors import TexmorphError

__all__ = ["collect", "collect_many", "LeaderboardWarning", "RESULTS_FORMAT", "RESULTS_FORMAT_VERSION", "RESULTS_NAME"]

RESULTS_NAME = "results.json"
RESULTS_FORMAT = "texmorph-results"
#: The newest results format_version this package reads.
RESULTS_FORMAT_VERSION = 1
#: Keys a texmorph results file must have for a table row.
_REQUIRED = ("split", "method", "track", "metrics", "aggregate", "per_pair")


class LeaderboardWarning(UserWarning):
    """A results file was skipped, or rows cannot be compared honestly."""


def collect(root: str | Path) -> list[dict[str, Any]]:
    """Read every ``results.json`` below ``root`` (recursively, in path order).

    Files whose ``"format"`` is not ``"texmorph-results"`` are skipped with a
    :class:`LeaderboardWarning`; unreadable JSON, a newer ``format_version`` or a missing
    required key raise :class:`~texmorph.errors.TexmorphError` naming the file. Each
    returned dict is the file's content plus ``"_path"`` (where it was read from).
    ``root`` may also be a single results file.

        >>> collect("runs/")  # doctest: +SKIP
        [{'format': 'texmorph-results', 'method': {'id': 'crossfade', ...}, ..., '_path': '...'}]
    """
    root = Path(root)
    if root.is_file():
        paths = [root]
    elif root.is_dir():
        paths = sorted(root.rglob(RESULTS_NAME))
    else:
        raise TexmorphError(f"results directory {str(root)!r} does not exist")
    out = []
    for path in paths:
        res = _read(path)
        if res is not None:
            out.append(res)
    return out


def collect_many(roots: "str | Path | list[str | Path] | tuple[str | Path, ...]") -> list[dict[str, Any]]:
    """:func:`collect` over several folders and results files; a file reached through two of
    them counts once (compared by resolved path)."""
    roots = [roots] if isinstance(roots, (str, Path)) else list(roots)
    seen: set[str] = set()
    out = []
    for root in roots:
        for res in collect(root):
            key = str(Path(res["_path"]).resolve())
            if key not in seen:
                seen.add(key)
                out.append(res)
    return out


def _read(path: Path) -> dict[str, Any] | None:
    try:
        text = path.read_text(encoding="utf-8")
        data = json.loads(text)
    except (OSError, UnicodeDecodeError) as e:
        raise TexmorphError(f"cannot read results file {str(path)!r}: {type(e).__name__}: {e}") from e
    except json.JSONDecodeError as e:
        raise TexmorphError(f"results file {str(path)!r} is not valid JSON: {e}") from e
    fmt = data.get("format") if isinstance(data, dict) else None
    if fmt != RESULTS_FORMAT:
        warnings.warn(f"skipping {str(path)!r}: its format is {fmt!r}, expected {RESULTS_FORMAT!r}",
                      LeaderboardWarning, stacklevel=3)
        return None
    version = data.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool):
        raise TexmorphError(f"results file {str(path)!r}: format_version must be an integer, got {version!r}")
    if version > RESULTS_FORMAT_VERSION:
        raise TexmorphError(
            f"results file {str(path)!r} has format_version {version}, newer than this texmorph reads "
            f"({RESULTS_FORMAT_VERSION}); upgrade texmorph")
    missing = [k for k in _REQUIRED if k not in data]
    if missing:
        raise TexmorphError(f"results file {str(path)!r} lacks {missing}; required: {list(_REQUIRED)}")
    for key, typ in (("split", dict), ("method", dict), ("metrics", dict), ("aggregate", dict),
                     ("per_pair", dict)):
        if not isinstance(data[key], typ):
            raise TexmorphError(
                f"results file {str(path)!r}: {key!r} must be a JSON object, got {type(data[key]).__name__}")
    for key in ("split", "method"):
        if not isinstance(data[key].get("id"), str):
            raise TexmorphError(f"results file {str(path)!r}: {key}.id must be a string, "
                                f"got {data[key].get('id')!r}")
    data["_path"] = str(path)
    return data
