"""Runs as the site and the study read them: results collected below the folders given (bundles
extracted into the output folder and re-scored), each run's predictions and sheets located,
its split loaded when it is here; and :func:`inside`, the one way either names a file it writes.

The output folder is written only through :func:`inside` (every name checked, links never
followed out); bundles are extracted only below ``DIR/_submissions/``, a folder marked as the
site's own (``.texmorph-site``) when it is made.
"""

from __future__ import annotations

import re
import warnings
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

from texmorph.errors import TexmorphError

from .results import LeaderboardWarning, collect_with_bundles

__all__ = ["inside", "locate_run", "collect_runs", "load_split_or_none", "SUBMISSIONS", "MARKER", "ProgressFn"]

ProgressFn = Callable[[str], None]
#: The folder of DIR where bundles are extracted, and the marker that says the site made it.
SUBMISSIONS = "_submissions"
MARKER = ".texmorph-site"
#: A name the site may give a file or folder it writes.
_SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")


def inside(out: Path, rel: str | Path) -> Path:
    """``out / rel`` after checking that it stays in ``out``: every part a plain name, no link on
    the way (an existing link could point anywhere); raises TexmorphError otherwise."""
    parts = Path(rel).parts
    if not parts or any(not _SAFE_NAME.fullmatch(p) for p in parts):
        raise TexmorphError(f"refusing to write {str(rel)!r} into the site: not a plain relative name")
    path = out
    for p in parts:
        path = path / p
        if path.is_symlink():
            raise TexmorphError(f"refusing to write through {path}: it is a link (the site writes only inside {out})")
    return path


def locate_run(res: Mapping[str, Any]) -> tuple[Path | None, Path | None]:
    """(predictions folder, sheets folder) of a results file, as `eval` and `score` lay them out
    (a bundle's: its extracted predictions, no sheets)."""
    if res.get("_pred"):
        return Path(res["_pred"]), None
    path = Path(res["_path"])
    for pred in (path.parent / "predictions", path.parent):
        if (pred / "predictions.json").is_file():
            break
    else:
        pred = None
    candidates = [path.parent / "sheets", path.parent / (path.name.removesuffix(".json") + "-sheets")]
    if pred is not None:
        from texmorph.sheets import sheets_dir

        candidates.insert(0, sheets_dir(path, pred))
    sheets = next((c for c in candidates if c.is_dir()), None)
    return pred, sheets


def _submissions(out: Path) -> Path:
    """``out/_submissions``, made and marked as the site's own, or refused when something else is there."""
    subs = out / SUBMISSIONS
    if subs.is_symlink() or (subs.exists() and not subs.is_dir()):
        raise TexmorphError(
            f"{subs} is a link or a file; the site extracts bundles into a folder of its own there. "
            "Choose another --out"
        )
    if subs.is_dir() and not (subs / MARKER).is_file():
        raise TexmorphError(
            f"{subs} exists but was not made by `texmorph site` (no {MARKER} in it), and the site "
            "replaces what is in it; choose another --out, or remove that folder"
        )
    subs.mkdir(parents=True, exist_ok=True)
    (subs / MARKER).write_text(
        "made by `texmorph site`: bundles are extracted here, one folder per bundle "
        "named by its sha256; the site replaces them on every run\n"
    )
    return subs


def collect_runs(
    roots: Sequence[str | Path],
    out: Path,
    given: dict[str, Any],
    data_dir: str | Path | None,
    progress: ProgressFn | None,
) -> tuple[list[dict[str, Any]], list[str]]:
    """The results below ``roots``, and why each refused bundle was; a bundle is extracted
    under ``out/_submissions/<content hash>`` and re-scored from its frames."""
    from texmorph.bundle import is_bundle

    work = _submissions(out) if any(is_bundle(r) for r in roots) else out / SUBMISSIONS
    results, refused = collect_with_bundles(roots, work, splits=given, data_dir=data_dir, progress=progress)
    if not results:
        raise TexmorphError(
            f"no texmorph results found under {', '.join(repr(str(r)) for r in roots)}"
            + "".join(f"\n  {why}" for why in refused)
        )
    return results, refused


def load_split_or_none(split_id: str, data_dir: Path | None, given: Mapping[str, Any]) -> Any:
    """The split ``split_id``: one of ``given`` (by id), else the data folder's if it is built there, else None."""
    from texmorph.splits import data_dir as default_data_dir
    from texmorph.splits import load_split

    if split_id in given:
        return given[split_id]
    try:
        return load_split(split_id, default_data_dir(data_dir), build=False)
    except TexmorphError:  # not built here, or unknown: pictures from sheets only, no curves
        return None
    except (OSError, ValueError) as e:  # built, but its files cannot be read: said, and treated as absent
        warnings.warn(
            f"split {split_id!r} in the data folder cannot be read ({type(e).__name__}: {e}); its pages have "
            "the runs' own pictures only, and no curves",
            LeaderboardWarning,
            stacklevel=2,
        )
        return None
