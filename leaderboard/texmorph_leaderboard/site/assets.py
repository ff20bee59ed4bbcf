"""What a pair page shows besides its tables, written into the site's ``assets/``: the endpoints, each
run's filmstrip and animation (copied from its sheets, else made from its frames), its 3D viewer data, and
the curves over t of the metrics that declare them, all methods on one plot (SVG)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any, Mapping

from texmorph.errors import TexmorphError

from ..runs import inside
from ..tables.columns import registered_metrics
from .tables import Run

__all__ = ["curves", "plot", "endpoints", "pictures", "viewer"]


def _series_specs() -> list[Any]:
    """The installed metrics that declare curves over t (``series``); none when the registry cannot load
    (:func:`~texmorph_leaderboard.tables.columns.registered_metrics` warns)."""
    return [s for s in registered_metrics().values() if getattr(s, "series", "")]


def curves(runs: list[Run], pair_id: str) -> dict[str, dict[str, Any]]:
    """{series name: {"xlabel", "ylabel", "ideal": (x, y) | None, "lines": {method name: (x, y)}}}."""
    import numpy as np

    from texmorph.scoring import load_view

    specs = _series_specs()
    fns = {}
    for s in specs:  # one function per family
        fns.setdefault(s.series, s)
    curves: dict[str, dict[str, Any]] = {}
    for run in runs:
        if run.pred is None or run.split is None or not (run.pred / pair_id).is_dir():
            continue
        pair = run.split.pair(pair_id)
        acc: dict[str, list] = {}
        meta: dict[str, dict] = {}
        bg = (
            json.loads((run.pred / "predictions.json").read_text()).get("background")
            if (run.pred / "predictions.json").is_file()
            else None
        )
        for cid in pair.cameras:
            view = load_view(run.pred, run.split, pair, cid, tuple(bg) if bg else None)
            for spec in fns.values():
                if not view.provides(spec.needs):
                    continue
                for name, ser in spec.load_series()(view).items():
                    acc.setdefault(name, []).append(
                        (
                            np.asarray(ser["x"]),
                            np.asarray(ser["y"]),
                            np.asarray(ser["ideal"]) if "ideal" in ser else None,
                        )
                    )
                    meta[name] = ser
            view.clear()
        for name, items in acc.items():
            x = items[0][0]
            y = np.mean([it[1] for it in items], axis=0)
            entry = curves.setdefault(
                name,
                {
                    "xlabel": meta[name].get("xlabel", "t"),
                    "ylabel": meta[name].get("ylabel", name),
                    "ideal": None,
                    "lines": {},
                },
            )
            if items[0][2] is not None and entry["ideal"] is None:
                entry["ideal"] = (x, np.mean([it[2] for it in items], axis=0))
            label = (
                run.row.name
                if sum(r.row.name == run.row.name for r in runs) == 1
                else f"{run.row.name} [{run.row.method_id}]"
            )
            entry["lines"][label] = (x, y)
    return curves


def plot(curve: Mapping[str, Any], path: Path) -> None:
    """One curve plot as SVG: no title (the page's caption is the title), the legend under the axes
    so that it never covers a line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(curve["lines"]) + (curve["ideal"] is not None)
    rows = -(-n // 2)
    height = 2.9 + 0.22 * rows
    fig, ax = plt.subplots(figsize=(4.6, height), dpi=100)
    if curve["ideal"] is not None:
        ax.plot(*curve["ideal"], color="black", linestyle="--", linewidth=1.2, label="ideal (mse_ssim)")
    for name, (x, y) in curve["lines"].items():
        ax.plot(x, y, marker="o", markersize=3, linewidth=1.4, label=name)
    ax.set_xlabel(curve["xlabel"])
    ax.set_ylabel(curve["ylabel"])
    ax.grid(alpha=0.3)
    fig.legend(*ax.get_legend_handles_labels(), loc="lower center", ncol=2, fontsize=7.5, frameon=False)
    fig.tight_layout(rect=(0, (0.17 * rows + 0.06) / height, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format="svg", metadata={"Date": None})
    plt.close(fig)


def _scale(width: int) -> int:
    """The integer enlargement of a frame of ``width`` pixels (pixels kept sharp): frames of at least
    128 px are shown at their size, smaller ones at 2 or 3 times."""
    return max(1, min(3, 128 // max(1, width)))


def endpoints(run: Run | None, pid: str, out: Path) -> list[dict[str, Any]]:
    """GT A and GT B at the pair's first evaluation camera (over the background), for the top of the page."""
    if run is None or run.split is None:
        return []
    from texmorph.imageio import read_rgba
    from texmorph.imageops import over_background
    from texmorph.sheets import save_png
    from texmorph.imageio import to_uint8

    pair = run.split.pair(pid)
    cam = next(iter(pair.cameras))
    dest = inside(out, f"assets/ends/{run.row.split}")
    dest.mkdir(parents=True, exist_ok=True)
    ends = []
    for side, gts, label in (("a", pair.gt_source, "A (t = 0)"), ("b", pair.gt_target, "B (t = 1)")):
        if cam not in gts:
            continue
        img = read_rgba(gts[cam])
        rel = f"assets/ends/{run.row.split}/{pid}-{side}.png"
        save_png(inside(out, rel), to_uint8(over_background(img, tuple(run.split.background))))
        h, w = img.shape[:2]
        k = _scale(w)
        ends.append({"src": rel, "label": label, "width": w * k, "height": h * k})
    return ends


def pictures(run: Run, pid: str, out: Path) -> dict[str, Any]:
    """Copy (or make) the filmstrip and the animation of one run's pair into the site. The filmstrip
    is made without its baked-in titles when the predictions and the split are here (the page sets
    them as text); the animation is shown at an integer scale of its size."""
    dest = inside(out, f"assets/{run.page.removesuffix('.html')}/{run.row.split}")
    dest.mkdir(parents=True, exist_ok=True)
    found: dict[str, Any] = {}
    src = run.sheets
    local = run.pred is not None and run.split is not None and (run.pred / pid).is_dir()
    for ext, key in ((".png", "sheet"), (".webp", "animation"), (".mp4", "video")):
        if key == "sheet" and local:
            continue  # made below, without baked labels
        if src is not None and (src / f"{pid}{ext}").is_file():
            shutil.copyfile(src / f"{pid}{ext}", dest / f"{pid}{ext}")
            found[key] = str((dest / f"{pid}{ext}").relative_to(out))
    if local:
        from texmorph.sheets import morph_sheet, save_png, write_animations

        pad = 2
        sheet = morph_sheet(run.pred, run.split, pid, pad=pad, labels=False)
        save_png(dest / f"{pid}.png", sheet)
        found["sheet"] = str((dest / f"{pid}.png").relative_to(out))
        W, H = run.split.resolution
        k = _scale(W)
        found["strip"] = {
            "width": sheet.shape[1] * k,
            "height": sheet.shape[0] * k,
            "cell": (W + pad) * k,
            "labels": ["GT A"] + [f"t = {t:.2g}" for t in run.split.times] + ["GT B"],
            "cameras": list(run.split.pair(pid).cameras)[:3],
            "row": (H + pad) * k,
        }
        if "animation" not in found:
            for p in write_animations(run.pred, run.split, [pid], dest):
                found["animation" if p.suffix == ".webp" else "video"] = str(p.relative_to(out))
        found["anim_size"] = {"width": W * k, "height": H * k, "scale": k, "native": f"{W}×{H}"}
    return found


def viewer(run: Run, pid: str, out: Path, megabytes: float) -> dict[str, Any]:
    """The 3D viewer's data for one run's pair (its Gaussians and geometry per t), when it wrote them."""
    from texmorph.viewer import budget_gaussians, encode_scene, has_3d_output, scene_from_folder, write_viewer_data

    if run.pred is None or not (run.pred / pid).is_dir() or not has_3d_output(run.pred / pid):
        return {}
    times = run.split.times if run.split is not None else None
    if times is None:
        try:
            times = json.loads((run.pred / "predictions.json").read_text())["times"]
        except (OSError, ValueError, KeyError, TypeError):
            return {}
    bg = tuple(run.split.background) if run.split is not None else (1.0, 1.0, 1.0)
    try:
        scene = scene_from_folder(
            run.pred / pid,
            times,
            max_gaussians=budget_gaussians(megabytes * 0.8, len(times)),
            max_faces=max(500, int(megabytes * 0.2e6 / (len(times) * 25))),
            background=bg,
            title=run.row.name,
        )
        data = encode_scene(scene)
    except TexmorphError as e:  # a submitted file the viewer cannot read: said on the page, not fatal
        return {"viewer_error": str(e)}
    stem = run.page.removesuffix(".html")
    rel = f"assets/{stem}/{run.row.split}/{pid}.view.js"
    size = write_viewer_data(data, inside(out, rel), f"{stem}-{pid}")
    from texmorph.viewer import size_text

    return {
        "viewer": {
            "src": rel,
            "key": f"{stem}-{pid}",
            "size": size_text(size),
            "times": len(times),
            "gaussians": scene.n_gaussians,
            "notes": "; ".join(scene.notes),
            "mesh": any(m is not None for m in scene.meshes),
        }
    }
