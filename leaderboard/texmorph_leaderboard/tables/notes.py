"""The notes under a table: what its marks, columns and brackets mean, only those it shows."""

from __future__ import annotations

from texmorph.report import COVERAGE_MIN, ENDPOINT_MARGIN_MIN_DB, ENDPOINT_PSNR_MIN_DB, GROUND_TRUTH_COPY_DB

from .columns import is_reference
from .model import Table
from .rows import COPY_MARK, FLAG_MARK, INTERMEDIATE_MARK, MESH_MARK

__all__ = ["table_notes"]


def table_notes(table: Table, missing: str) -> list[str]:
    """Notes under ``table`` (``missing``: how its format shows a value not reported); the flag and pair
    notes only when some row carries them."""
    rows, columns = table.rows, table.columns
    lines = [
        f"Bold: best per column within a split (ties all bold); {missing} = not reported.",
        "Track: 2D = image-pair (the method sees only the two endpoint images), 3D = multiview.",
    ]
    if any(c.id == "seconds" for c in columns):
        lines.append(
            "Time: the method's wall seconds per pair, mean over the pairs it completed (with the work a "
            "resumed pair took on an earlier attempt, as its method reports it; without the shared object fits "
            "an earlier run cached)."
        )
    if table.with_ci:
        lines.append(
            "±: the 95 % confidence interval of the mean over pairs × seeds (percentile bootstrap, pairs "
            "drawn with replacement, then each drawn pair's seeds; 10 000 resamples), shown as the larger "
            "distance from the mean to either end of it. Pairs × seeds: the scored pairs and the seeds "
            "per pair. Minima (Cov. min, Ends margin) and figures of the pair (s_AB) have no interval."
        )
    if any(c.higher_is_better is None and is_reference(c.id) for c in columns):
        lines.append(
            "s_AB: SSIM(GA, GB), how alike the two endpoints look: a figure of the pairs, the same for every "
            "method on them, not a score (no arrow, no bold); it sets the floor of MSE-SSIM (paper)."
        )
    if any(r.uses_meshes for r in rows):
        lines.append(
            f"{MESH_MARK} given the ground-truth meshes of A and B, not only images (declared by the "
            "method's inputs): a different task from the image-only rows."
        )
    if any(r.flagged for r in rows):
        lines.append(
            f"{FLAG_MARK} endpoints not reproduced (PSNR below {ENDPOINT_PSNR_MIN_DB:g} dB, or an end "
            f"frame within {ENDPOINT_MARGIN_MIN_DB:g} dB of the other object): its other scores are not "
            "comparable."
        )
    if any(r.copies_ground_truth for r in rows):
        lines.append(
            f"{COPY_MARK} a multiview row whose end frames reproduce the held-out evaluation images (endpoint "
            f"PSNR of {GROUND_TRUTH_COPY_DB:g} dB or more at some pair): no method renders those from its "
            "input views, so the frames were not made from the inputs alone; its scores are not comparable."
        )
    if any(r.intermediate_flagged for r in rows):
        lines.append(
            f"{INTERMEDIATE_MARK} intermediate frames empty or out of proportion (an intermediate frame "
            f"covers less than {COVERAGE_MIN:g} or more than {1 / COVERAGE_MIN:g} times the area the "
            "endpoints interpolate to): its other scores are not comparable."
        )
    if any(c.is_user for c in columns):
        lines.append(
            "User: the Bradley-Terry score of the method in a two-alternative user study, per criterion "
            "(the scores of a study's methods sum to 1; texmorph study-score gives their 95% intervals)."
        )
    if any(r.partial for r in rows):
        lines.append("(k/n pairs): the method failed on n - k of the n pairs (errors in its results file).")
    if any(r.pairs_skipped for r in rows):
        lines.append(
            "(s skipped): pairs the method does not take by its track (e.g. image-pair methods on phone "
            "pairs); not failures, not in the means."
        )
    if any(cell.fewer for row_cells in table.cells for cell in row_cells):
        lines.append(
            "[k] after a value: it is over k of the row's pairs only (the other pairs do not provide it, "
            "e.g. no geometry or no part labels)."
        )
    return lines
