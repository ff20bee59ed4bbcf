"""The phone-capture loader's cost per stage on the two real captures of ../shared/assets.

    .venv/bin/python benchmarks/bench_phone.py [--out DIR] [--only axe|skull] [--from-split PATH]

Runs ``load_photo_capture`` on the MicroPasts axe (48 turntable photos, its hand-made masks)
and the plaster skull (66 hand-held photos, computed masks), then prints, from each
capture's metadata, the seconds of every stage: structure from motion per ladder step
(extraction, matching, mapping; whether the step reused the features), the masks (GrabCut
per view, then the consistency rounds) and undistortion with writing. ``--from-split``
prints the same table from a built split's phone captures instead of running the loader
(e.g. ``full`` v4's ``phone-axe-skull``). The machine is shared: compare stages within one
run, not with figures from another day.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ASSETS = ROOT.parent / "shared" / "assets"
CAPTURES = {"axe": ("micropasts_socketed_axe", True), "skull": ("alansartlog_skull", False)}


def table(name: str, meta: dict, wall: float | None) -> list[str]:
    reg = meta.get("registration", {})
    stages = meta.get("stage_seconds", {})
    rows = [
        f"### {name}: {reg.get('num_registered')} of {reg.get('num_images')} photos registered "
        f"(chosen step: {reg.get('chosen_step', 'given')}), masks {meta.get('masks', '?').split(' (')[0]}",
        "",
        "| stage | seconds |",
        "|---|---|",
    ]
    for step in reg.get("ladder", []):
        parts = ", ".join(f"{k[:-2]} {step[k]:.1f}" for k in ("extract_s", "match_s", "map_s") if k in step)
        reuse = " (features reused)" if step.get("reused_features") else ""
        rows.append(
            f"| SfM, {step['step']}: {step['registered']} registered{reuse} | {step['seconds']:.1f} ({parts}) |"
        )
    for k in ("grabcut", "mask_hull", "undistort"):
        if k in stages:
            label = dict(
                grabcut="masks: GrabCut per view",
                mask_hull="masks: consistency rounds",
                undistort="undistortion and writing",
            )[k]
            rows.append(f"| {label} | {stages[k]:.1f} |")
    if wall is not None:
        rows.append(f"| **whole loader** | **{wall:.1f}** |")
    return rows


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", help="where the captures are written (default: a temporary folder)")
    p.add_argument("--only", choices=sorted(CAPTURES))
    p.add_argument("--from-split", help="a built split folder: print its phone captures' stages instead")
    args = p.parse_args()
    if args.from_split:
        for role in ("source", "target"):
            for tj in sorted(Path(args.from_split).glob(f"*/{role}/transforms_train.json")):
                meta = json.loads(tj.read_text()).get("texmorph", {})
                if meta.get("source") == "phone":
                    print("\n".join(table(f"{tj.parent.parent.name} {role}", meta, None)) + "\n")
        return 0
    if not ASSETS.is_dir():
        print(f"bench_phone: {ASSETS} is not here (the captures live in ../shared/assets)", file=sys.stderr)
        return 2
    from texmorph_datasets.phone import load_photo_capture

    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="bench_phone_"))
    for name, (folder, has_masks) in CAPTURES.items():
        if args.only and name != args.only:
            continue
        src = ASSETS / folder
        t = time.perf_counter()
        cap = load_photo_capture(src / "images", out / name, masks=src / "masks" if has_masks else None)
        wall = time.perf_counter() - t
        print("\n".join(table(name, dict(cap.meta), wall)) + "\n", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
