"""Build a split folder from a :class:`~texmorph_datasets.recipes.SplitRecipe`: the pipeline
recipe -> cameras -> jobs -> render -> assemble, which built-in and custom splits share.

:func:`render_stage` is its first half: the recipe's render settings and cameras, one job
per object keyed into the object cache (:mod:`texmorph_datasets.objects`), and the renders
of the objects not yet cached, on the backend :mod:`texmorph_datasets.render_exec` picks
(render worker processes, or Ray tasks under ``build --executor ray``). Each object
(procedural or scanned) is loaded into Mitsuba once and rendered from all its views. The
second half is :func:`texmorph_datasets.assembly.write_split`, which links the pairs'
folders from the cache (hard links where possible) and writes ``split.json``. A custom
split (:mod:`texmorph_datasets.custom`) picks the pairs it can build between the two. The
output is a pure function of the recipe, the Mitsuba variant and the Mitsuba version (all
recorded in ``split.json``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Sequence

from texmorph.errors import TexmorphError, WorkerError

from .assembly import Renders, write_split
from .objects import cache_dir_for, make_jobs
from .recipes import PairRecipe, SplitRecipe
from .render_exec import render_objects

__all__ = [
    "build_synthetic_split",
    "render_settings_for",
    "split_cameras",
    "objects_of",
    "render_stage",
    "render_failure",
]

Progress = Callable[[float, float, str], None]


def render_settings_for(recipe: SplitRecipe, variant: str | None = None):
    """The recipe's RenderSettings with the Mitsuba variant resolved (without importing Mitsuba)."""
    from .render import STUDIO, RenderSettings, choose_variant

    return RenderSettings(
        spp=recipe.spp,
        seed=recipe.seed,
        max_depth=recipe.max_depth,
        lighting=STUDIO,
        variant=variant or choose_variant().variant,
    )


def split_cameras(recipe: SplitRecipe) -> tuple[list, list]:
    """(input cameras, evaluation cameras) of a recipe: every object is rendered from both."""
    from .cameras import input_and_eval_cameras

    return input_and_eval_cameras(
        recipe.n_input,
        recipe.n_eval,
        recipe.resolution,
        recipe.radius,
        recipe.fov_x_deg,
        recipe.eval_elevation_deg,
        companion_deg=recipe.eval_companion_deg,
    )


def objects_of(pairs: Sequence[PairRecipe]) -> list[Any]:
    """The pairs' objects, each once, in order of first use."""
    return list(dict.fromkeys(o for p in pairs for o in (p.source, p.target)))


def render_stage(recipe: SplitRecipe, objects: Sequence[Any], out: Path, progress: Progress) -> Renders:
    """Recipe -> cameras -> jobs -> render: every object of ``objects`` in the object cache of
    a split built into ``out``; an object that failed has its exception in the results."""
    settings = render_settings_for(recipe)
    inputs, evals = split_cameras(recipe)
    views = len(inputs) + len(evals)
    cache = cache_dir_for(out)
    jobs = make_jobs(objects, recipe, settings, inputs, evals, cache)
    if jobs:
        progress(
            0, float(len(jobs) * views), f"{len(jobs)} objects x {views} views ({settings.variant}); cache {cache}"
        )
    results = render_objects(jobs, progress, views)
    return Renders(settings, tuple(inputs), tuple(evals), {j.obj.id: j for j in jobs}, results)


def render_failure(failed: dict[str, Exception]) -> Exception:
    """The error of a build whose objects failed: bad input (exit 2) only when every failure was
    the input's fault, else an internal :class:`WorkerError` (exit 3) naming them all. A Ray task
    that did not come back (:class:`~texmorph.executor.TaskLost`) is a lost worker, not bad input."""
    from texmorph.executor import TaskLost

    text = "objects failed to render: " + "; ".join(f"{k}: {type(v).__name__}: {v}" for k, v in failed.items())
    bad_input = all(isinstance(v, TexmorphError) and not isinstance(v, TaskLost) for v in failed.values())
    return TexmorphError(text) if bad_input else WorkerError(text)


def build_synthetic_split(recipe: SplitRecipe, out: Path, progress: Progress) -> None:
    """Build a recipe's split into ``out`` (rendering through the object cache)."""
    out = Path(out)
    objects = objects_of(recipe.pairs)
    renders = render_stage(recipe, objects, out, progress)
    if renders.failed:
        raise render_failure(renders.failed)
    write_split(recipe, out, renders)
    total = float(len(objects) * renders.views)
    progress(total, total, "done")
