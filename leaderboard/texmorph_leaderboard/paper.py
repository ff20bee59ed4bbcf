"""Paper artefacts: ``texmorph leaderboard RUNS... --paper OUT [--strips PAIR,...]``.

Writes, from the same results the tables read:

- ``OUT/table2.tex``: the paper's Table 2, the methods (every row that is not an ablation)
  with MSE-SSIM, ΔE and EI, then the columns that keep them honest;
- ``OUT/table3.tex``: the paper's Table 3, each ablated method with its ablations (methods
  whose record says ``ablation_of``), when the results hold any;
- ``OUT/tables.tex``: a standalone document that inputs both (``pdflatex tables.tex``);
- ``OUT/strip-<split>-<pair>.png`` and ``.pdf`` for each pair asked for: one row per
  method, the frames over t at one evaluation camera, GT A and GB framing them.

Each table is a booktabs ``tabular`` block (docs/leaderboard.md, "LaTeX").
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from texmorph.errors import TexmorphError
from texmorph.imageops import over_background

from .tables import table
from .tables.columns import metric_columns
from .tables.model import check_highlight, sort_rows
from .tables.rows import table_rows, with_study

__all__ = ["write_paper", "strip_rows", "TABLE2_METRICS", "TABLE3_METRICS"]

#: Table 2: the paper's three, then the honesty columns (3D consistency among them; ghosting and ΔE max
#: are also the default order, tables.DEFAULT_SORT), then the geometry a 3D method exports and cost.
TABLE2_METRICS = (
    "mse_ssim",
    "delta_e",
    "ei",
    "mse_ssim_paper",
    "delta_e_max",
    "ghosting",
    "tsed",
    "coverage",
    "endpoint_psnr",
    "chamfer_t0",
    "chamfer_t1",
    "seconds",
)
#: Table 3: the paper's ablation columns (EI, MSE-SSIM), the paper-scale reading, ΔE and ghosting, then the
#: geometry where the ablated terms act: CD at both ends, and the distortion and tears between them.
TABLE3_METRICS = (
    "ei",
    "mse_ssim",
    "mse_ssim_paper",
    "delta_e",
    "ghosting",
    "endpoint_psnr",
    "chamfer_t0",
    "chamfer_t1",
    "arap_energy",
    "edge_stretch_p95",
    "flip_rate",
    "tear_rate",
)


def _ablation_of(res: Mapping[str, Any]) -> str:
    return str((res.get("method") or {}).get("ablation_of") or "")


def _tables(
    results: Sequence[Mapping[str, Any]],
    out: Path,
    table2: Sequence[str],
    table3: Sequence[str],
    highlight: Sequence[str],
) -> list[str]:
    """Write Table 2 (the rows that are not ablations) and, when the results hold ablations, Table 3 (each
    ablated method with its ablations); returns the names of the tables written."""
    main = [r for r in results if not _ablation_of(r)]
    if not main:
        raise TexmorphError("no non-ablation method in the results: Table 2 would be empty")
    written = []
    bases = {_ablation_of(r) for r in results if _ablation_of(r)}
    ablated = [r for r in results if _ablation_of(r) or str(r["method"]["id"]) in bases]
    for name, rows, metrics in (("table2", main, table2), ("table3", ablated, table3)):
        if not rows:
            continue
        ids = {str(r["method"]["id"]) for r in rows}
        text = table(rows, "latex", metrics=list(metrics), highlight=[h for h in highlight if h in ids])
        (out / f"{name}.tex").write_text(text, encoding="utf-8")
        written.append(name)
    return written


_CAPTIONS = {
    "table2": "Methods on the benchmark (texmorph, generated).",
    "table3": "Ablations (texmorph, generated).",
}


def _standalone(out: Path, inputs: Sequence[str]) -> Path:
    """``tables.tex``: a document that inputs the tables written (``pdflatex tables.tex``)."""
    doc = [
        "\\documentclass{article}",
        "\\usepackage{booktabs}",
        "\\usepackage[table]{xcolor}",
        "\\usepackage[margin=12mm,landscape]{geometry}",
        "\\begin{document}",
        "\\small",
    ]
    for name in inputs:
        doc += [
            "\\begin{table}[h]",
            "\\centering",
            f"\\caption{{{_CAPTIONS[name]}}}",
            f"\\input{{{name}.tex}}",
            "\\end{table}",
        ]
    doc.append("\\end{document}")
    (out / "tables.tex").write_text("\n".join(doc) + "\n", encoding="utf-8")
    return out / "tables.tex"


def write_paper(
    results: Sequence[Mapping[str, Any]],
    out: str | Path,
    strips: Sequence[str] = (),
    camera: str | None = None,
    table2: Sequence[str] | None = None,
    table3: Sequence[str] | None = None,
    splits: Sequence[str | Path] = (),
    highlight: Sequence[str] = (),
    study: Mapping[str, Any] | None = None,
) -> list[Path]:
    """Write the paper artefacts for ``results`` into ``out``; returns the files written.

    Strips need the split's ground truth: found in ``splits`` (folders or ids), else the data
    folder (never built here); their rows are the table's rows, in the table's order, labelled as
    the table labels them. ``highlight``: method ids shaded as ours; ``study``: user-study scores
    (texmorph study-score), whose "User" columns join both tables, as the paper's Table 3 has one."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    results, user = with_study(results, study)
    highlight = check_highlight(highlight, (str(r["method"]["id"]) for r in results))
    metrics2 = list(table2 or TABLE2_METRICS)
    names = _tables(results, out, metrics2 + user, list(table3 or TABLE3_METRICS) + user, highlight)
    written = [out / f"{name}.tex" for name in names] + [_standalone(out, names)]
    given = {}
    if strips:
        from texmorph.splits import load_split

        for sp in splits:
            loaded = load_split(str(sp), build=False)
            given[loaded.id] = loaded
    for pid in strips:
        written += _strips(results, pid, out, camera, given, metrics2)
    return written


def strip_rows(results: Sequence[Mapping[str, Any]], metrics: Sequence[str]) -> list[tuple[Mapping[str, Any], Any]]:
    """(results, table row) in the order the table of ``metrics`` shows them, one per row (a rerun's
    older results left out as the table leaves them out); the row's ``name`` is its label."""
    ids = list(metrics)
    by_source = {str(r.get("_path", "")): r for r in results}
    return [
        (by_source[row.source], row)
        for row in sort_rows(table_rows(results, ids), metric_columns(results, ids))
        if row.source in by_source
    ]


def _predictions(r: Mapping[str, Any], pair_id: str) -> Path | None:
    """The predictions folder of a results document that holds the frames of ``pair_id``, if any is here."""
    path = Path(r["_path"])
    candidates = ([Path(r["_pred"])] if r.get("_pred") else []) + [path.parent / "predictions", path.parent]
    return next((p for p in candidates if (p / pair_id).is_dir()), None)


def _strip_split(split_id: str, pair_id: str, given: Mapping[str, Any]) -> Any:
    """The split a strip's ground truth comes from: one of ``given``, else the data folder's (never built)."""
    from texmorph.splits import load_split

    if split_id in given:
        return given[split_id]
    try:
        return load_split(split_id, build=False)
    except TexmorphError as e:  # unknown here, or not built
        raise TexmorphError(f"--strips {pair_id}: split {split_id!r} is not built here ({e})") from e


def _strip_row(pred: Path, split: Any, pair_id: str, camera: str | None) -> list[np.ndarray]:
    """One method's row of a strip: GT A, its frames at the camera, GT B (each over the background)."""
    from texmorph.imageio import read_rgba
    from texmorph.validate import frame_name

    pair = split.pair(pair_id)
    cam = camera or next(iter(pair.cameras))
    if cam not in pair.cameras:
        raise TexmorphError(f"--camera {cam!r}: pair {pair_id} has cameras {list(pair.cameras)}")
    bg = np.asarray(split.background)

    def comp(img: np.ndarray) -> np.ndarray:
        return np.clip(over_background(img, bg), 0, 1)

    blank = np.full((split.resolution[1], split.resolution[0], 3), 0.85)
    ga = comp(read_rgba(pair.gt_source[cam])) if cam in pair.gt_source else blank
    gb = comp(read_rgba(pair.gt_target[cam])) if cam in pair.gt_target else blank
    frames = [comp(read_rgba(pred / pair_id / cam / frame_name(k), split.background)) for k in range(split.K)]
    return [ga] + frames + [gb]


def _draw_strip(
    rows: Sequence[Sequence[np.ndarray]], names: Sequence[str], times: Sequence[float], stem: Path
) -> list[Path]:
    """The strip as PNG and PDF: the frames in a grid, the times above, each row's name on its left."""
    from PIL import Image, ImageDraw, ImageFont

    h, w = rows[0][0].shape[:2]
    font = ImageFont.load_default(size=max(11, min(18, h // 5)))
    measure = ImageDraw.Draw(Image.new("RGB", (8, 8)))
    label_w = 12 + max(int(measure.textlength(n, font=font)) for n in names)
    head_h, pad = 6 + int(font.size * 1.3), 2
    sheet = np.ones((head_h + len(rows) * (h + pad), label_w + len(rows[0]) * (w + pad), 3))
    for i, row in enumerate(rows):
        for j, img in enumerate(row):
            y, x = head_h + i * (h + pad), label_w + j * (w + pad)
            sheet[y : y + h, x : x + w] = img
    im = Image.fromarray((sheet * 255 + 0.5).astype(np.uint8))
    draw = ImageDraw.Draw(im)
    heads = ["GT A"] + [f"t={t:.2g}" for t in times] + ["GT B"]
    for j, text in enumerate(heads):
        draw.text((label_w + j * (w + pad) + w / 2, head_h / 2), text, fill=(30, 30, 30), font=font, anchor="mm")
    for i, name in enumerate(names):
        draw.text((6, head_h + i * (h + pad) + h / 2), name, fill=(30, 30, 30), font=font, anchor="lm")
    im.save(stem.with_suffix(".png"))
    im.save(stem.with_suffix(".pdf"), resolution=150)
    return [stem.with_suffix(".png"), stem.with_suffix(".pdf")]


def _strips(
    results: Sequence[Mapping[str, Any]],
    pair_id: str,
    out: Path,
    camera: str | None,
    given: Mapping[str, Any],
    metrics: Sequence[str],
) -> list[Path]:
    """One strip per split holding ``pair_id``: the rows in the order of the tables (their labels, configs
    told apart), GT A, the frames at one camera, GT B."""
    written = []
    by_split: dict[str, list[Mapping[str, Any]]] = {}
    for r in results:
        if pair_id in (r.get("per_pair") or {}):
            by_split.setdefault(str(r["split"]["id"]), []).append(r)
    if not by_split:
        raise TexmorphError(f"--strips: no results hold pair {pair_id!r}")
    for split_id, rs in sorted(by_split.items()):
        rows, names, split = [], [], None
        for r, trow in strip_rows(rs, metrics):
            pred = _predictions(r, pair_id)
            if pred is None:
                continue
            if split is None:
                split = _strip_split(split_id, pair_id, given)
            rows.append(_strip_row(pred, split, pair_id, camera))
            names.append(trow.name + (" " + trow.marks if trow.marks else ""))
        if rows:
            written += _draw_strip(rows, names, split.times, out / f"strip-{split_id}-{pair_id}")
    return written
