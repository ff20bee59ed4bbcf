"""Interp3D (Liu et al. 2026, TRELLIS-based) on every pair of an exported texmorph split:
one GLB per texmorph time, for the ``mesh-sequence`` adapter. Imports nothing from texmorph;
runs in the Interp3D/TRELLIS environment. Not run by texmorph's authors (no GPU, no model
downloads where texmorph is developed).

Set up once (a CUDA GPU; TRELLIS downloads microsoft/TRELLIS-image-large on first use):

    git clone --recurse-submodules https://github.com/xiaolul2/Interp3D ~/src/Interp3D
    # then the environment exactly as TRELLIS's README says (its setup.sh), e.g. in conda env "trellis"

Run, then score (the meshes are in TRELLIS's canonical frame, so mesh-sequence places them
from the input views' silhouettes with align=views):

    texmorph export --split mini --out /data/mini-export
    conda run -n trellis python docs/external/interp3d_meshes.py --split /data/mini-export \\
        --interp3d ~/src/Interp3D --out /data/interp3d-mini
    texmorph eval --method mesh-sequence --split mini --set root=/data/interp3d-mini \\
        --set align=views --set inputs_used=source_views,target_views --out runs/interp3d

What it does per pair: Interp3D morphs between two images, so it takes one input view of A
and one of B: the input view whose camera direction is nearest to a three-quarter front
view (azimuth -45 degrees from +X, elevation 20 degrees; texmorph's animals face +X), the
RGBA PNG as stored (TRELLIS crops to the alpha). Its upstream ``example_interp.py`` reads
``args.model_path``, which its own parser never defines, so this script calls the pipeline
the way that example does instead: ``TrellisImageTo3DPipeline.from_pretrained(
"microsoft/TRELLIS-image-large")``, then ``run_interpolation_morphing(image1, image2,
seed=1, num_search_iterations=K)``, whose outputs sit at ``alpha = linspace(0, 1, K)``, which
are texmorph's times t_k = k / (K - 1) exactly. Each output's Gaussians and mesh become a
textured GLB with TRELLIS's ``postprocessing_utils.to_glb`` (simplify 0.95, 1024 texture),
written as ``OUT/<pair>/<k:03d>.glb``. A pair whose GLBs all exist is skipped (resumable).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np


def front_view(capture: Path) -> Path:
    """The input image of a NeRF-layout capture whose camera looks most like the 3/4 front view."""
    doc = json.loads((capture / "transforms_train.json").read_text())
    az, el = math.radians(-45.0), math.radians(20.0)
    want = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    best, best_cos = None, -2.0
    for f in doc["frames"]:
        pos = np.asarray(f["transform_matrix"], dtype=float)[:3, 3]
        c = float(pos @ want / max(np.linalg.norm(pos), 1e-12))
        if c > best_cos:
            best, best_cos = f, c
    path = capture / best["file_path"]
    return path if path.suffix else path.with_suffix(".png")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--split", required=True, help="a folder written by `texmorph export`")
    ap.add_argument("--interp3d", required=True, help="the Interp3D checkout (its trellis package)")
    ap.add_argument("--out", required=True, help="where <pair>/<k>.glb go (mesh-sequence's root)")
    ap.add_argument("--pairs", help="comma-separated pair ids (default: all)")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    sys.path.insert(0, str(Path(args.interp3d).expanduser()))
    from PIL import Image
    from trellis.pipelines import TrellisImageTo3DPipeline
    from trellis.utils import postprocessing_utils

    split = Path(args.split)
    manifest = json.loads((split / "split.json").read_text())
    K = len(manifest["times"])
    wanted = args.pairs.split(",") if args.pairs else [p["id"] for p in manifest["pairs"]]
    pipeline = TrellisImageTo3DPipeline.from_pretrained("microsoft/TRELLIS-image-large")
    pipeline.cuda()
    for pid in wanted:
        dest = Path(args.out) / pid
        if all((dest / f"{k:03d}.glb").is_file() for k in range(K)):
            print(f"{pid}: done already", flush=True)
            continue
        dest.mkdir(parents=True, exist_ok=True)
        a, b = front_view(split / pid / "source"), front_view(split / pid / "target")
        print(f"{pid}: {a.name} -> {b.name}, {K} steps", flush=True)
        outputs, _ = pipeline.run_interpolation_morphing(
            Image.open(a), Image.open(b), seed=args.seed, num_search_iterations=K
        )
        if len(outputs) != K:
            raise SystemExit(f"{pid}: Interp3D returned {len(outputs)} steps, expected {K}")
        for k, o in enumerate(outputs):
            glb = postprocessing_utils.to_glb(o["gaussian"][0], o["mesh"][0], simplify=0.95, texture_size=1024)
            glb.export(str(dest / f"{k:03d}.glb"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
