"""Build a synthetic split folder from a :class:`~texmorph_datasets.recipes.SplitRecipe`.

Each object is generated and loaded into Mitsuba once and rendered from all its views
(input views, then evaluation views) in one go; an object used by several pairs is
rendered once and its files copied. The output is a pure function of the recipe, the
Mitsuba variant and the Mitsuba version (all recorded in ``split.json``).
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Callable

from .capture_io import DEPTH_UNIT, write_capture, write_json
from .recipes import LICENCE, ObjectRecipe, SplitRecipe

__all__ = ["build_synthetic_split", "render_settings_for"]


def render_settings_for(recipe: SplitRecipe):
    """The recipe's RenderSettings with the Mitsuba variant resolved (and activated)."""
    from .render import STUDIO, RenderSettings, activate

    return RenderSettings(spp=recipe.spp, seed=recipe.seed, max_depth=recipe.max_depth, lighting=STUDIO,
                          variant=activate(""))


def build_synthetic_split(recipe: SplitRecipe, out: Path, progress: Callable[[float, float, str], None]) -> None:
    from importlib.metadata import version

    from texmorph.imageio import write_rgba

    from .cameras import input_and_eval_cameras, min_separation_deg
    from .render import ObjectRenderer
    from .shapes import make

    out = Path(out)
    settings = render_settings_for(recipe)
    inputs, evals = input_and_eval_cameras(recipe.n_input, recipe.n_eval, recipe.resolution, recipe.radius,
                                           recipe.fov_x_deg, recipe.eval_elevation_deg)
    import numpy as np

    separation = min_separation_deg(np.array([c.position for c in inputs]), np.array([c.position for c in evals]))
    objects: list[ObjectRecipe] = list(dict.fromkeys(o for p in recipe.pairs for o in (p.source, p.target)))
    views = len(inputs) + len(evals)
    total = float(len(objects) * views)
    done = 0
    progress(0, total, f"rendering {len(objects)} objects x {views} views ({settings.variant})")

    written: dict[ObjectRecipe, tuple[Path, Path]] = {}  # object -> (capture dir, eval image dir)
    objects_meta: dict[str, dict] = {}
    for pair in recipe.pairs:
        proot = out / pair.id
        for role, obj in (("source", pair.source), ("target", pair.target)):
            cap_dir, eval_dir = proot / role, proot / "eval" / role
            if obj in written:
                src_cap, src_eval = written[obj]
                shutil.copytree(src_cap, cap_dir)
                shutil.copytree(src_eval, eval_dir)
                continue
            shape = make(obj.category, obj.seed)
            renderer = ObjectRenderer(shape.mesh, settings)
            results = []
            for k, cam in enumerate(inputs + evals):
                results.append(renderer.render(cam, index=k))
                done += 1
                progress(done, total, f"{obj.id} view {k + 1}/{views}")
            meta = {"object": obj.id, "category": obj.category, "seed": obj.seed, "kind": "synthetic",
                    "generator": shape.generator, "generator_version": shape.generator_version,
                    "licence": LICENCE, "split": recipe.id}
            n_in = len(inputs)
            write_capture(cap_dir, inputs, [r.rgba for r in results[:n_in]], meta,
                          depths=[r.depth for r in results[:n_in]] if recipe.write_depth else None, shape=shape)
            for cam, r in zip(evals, results[n_in:]):
                write_rgba(eval_dir / f"{cam.id}.png", r.rgba)
            written[obj] = (cap_dir, eval_dir)
            objects_meta[obj.id] = {**{k: v for k, v in meta.items() if k != "split"},
                                    "faces": int(len(shape.mesh.faces)), "parts": list(shape.labels)}
        write_json(proot / "eval" / "cameras.json", {
            "camera_convention": "opengl",
            "cameras": {c.id: c.to_json() for c in evals},
        })

    write_json(out / "split.json", {
        "format": "texmorph-split",
        "format_version": 1,
        "id": recipe.id,
        "times": list(recipe.times),
        "resolution": list(recipe.resolution),
        "background": [1.0, 1.0, 1.0],
        "pairs": [{"id": p.id, "category": [p.source.category, p.target.category], "group": p.group,
                   "kind": p.kind, "source_object": p.source.id, "target_object": p.target.id}
                  for p in recipe.pairs],
        "objects": objects_meta,
        "render": {
            **settings.to_json(),
            "renderer": "mitsuba",
            "mitsuba": version("mitsuba"),
            "integrator": "aov(depth, sh_normal) around path(hide_emitters=True)",
            "film": "hdrfilm, box filter; RGB un-premultiplied and sRGB-encoded, straight alpha",
            "depth": f"z-depth along the camera's -Z axis, 16-bit PNG, value * {DEPTH_UNIT} (0 = background)"
                     if recipe.write_depth else "not written",
            "cameras": {"radius": recipe.radius, "fov_x_deg": recipe.fov_x_deg, "n_input": recipe.n_input,
                        "input_layout": "fibonacci-sphere", "n_eval": recipe.n_eval, "eval_layout": "ring",
                        "eval_elevation_deg": recipe.eval_elevation_deg,
                        "min_eval_input_separation_deg": round(separation, 3)},
        },
        "licence": LICENCE,
    })
    progress(total, total, "done")
