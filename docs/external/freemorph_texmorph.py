"""Run FreeMorph on one texmorph task (see freemorph.toml); imports nothing from texmorph.

FreeMorph's script reads a JSON-lines file of {"image_paths": [A, B], "prompts": [..],
"exp_id": ..} and writes, per line, ``./eval_results/freemorph/<exp_id>.png``: its 7 frames
(t = 0, 1/6, ..., 1) side by side at 768x768, with torchvision's 2-pixel grid padding.
This wrapper writes one line per camera (the endpoints composited over the split's
background, empty prompts), runs the script in its own folder, cuts the grid, and gives
each texmorph time the nearest of the 7 frames (FreeMorph cannot be asked for other
times; a difference from its paper's own evaluation, said in docs/external_methods.md).
Alpha is 1 where a pixel differs from the background by more than 8/255.
"""

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from PIL import Image

N, SIZE, PAD = 7, 768, 2  # frames per morph, FreeMorph's resolution, torchvision save_image padding


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", required=True)
    args = ap.parse_args()
    task = json.loads(Path(args.task).read_text())
    repo = Path(os.path.expanduser(os.environ.get("FREEMORPH_DIR", "~/src/FreeMorph")))
    inp, out, bg = Path(task["input"]), Path(task["output"]), np.asarray(task["background"])
    W, H = task["resolution"]
    work = out.parent / "freemorph"
    work.mkdir(exist_ok=True)
    lines = []
    for cam in task["cameras"]:
        paths = []
        for role in ("source", "target"):
            rgba = np.asarray(Image.open(inp / "eval" / role / f"{cam}.png").convert("RGBA"), dtype=np.float64) / 255
            rgb = rgba[..., :3] * rgba[..., 3:] + bg * (1 - rgba[..., 3:])
            p = work / f"{cam}-{role}.png"
            Image.fromarray(np.clip(np.rint(rgb * 255), 0, 255).astype(np.uint8)).save(p)
            paths.append(str(p))
        lines.append(json.dumps({"image_paths": paths, "prompts": ["", ""], "exp_id": cam}))
    (work / "cases.jsonl").write_text("\n".join(lines) + "\n")
    subprocess.run(
        [sys.executable, str(repo / "freemorph.py"), "--json_path", str(work / "cases.jsonl")],
        cwd=work,
        check=True,
        env={**os.environ, "PYTHONPATH": str(repo)},
    )
    grid_t = np.linspace(0, 1, N)
    for cam in task["cameras"]:
        grid = np.asarray(Image.open(work / "eval_results" / "freemorph" / f"{cam}.png").convert("RGB"))
        frames = [grid[PAD : PAD + SIZE, PAD + i * (SIZE + PAD) : PAD + i * (SIZE + PAD) + SIZE] for i in range(N)]
        (out / cam).mkdir(parents=True, exist_ok=True)
        for k, t in enumerate(task["times"]):
            f = frames[int(np.argmin(np.abs(grid_t - t)))]
            rgb = np.asarray(Image.fromarray(f).resize((W, H), Image.LANCZOS), dtype=np.float64) / 255
            alpha = (np.abs(rgb - bg).max(-1, keepdims=True) > 8 / 255).astype(np.float64)
            img = np.clip(np.rint(np.concatenate([rgb, alpha], -1) * 255), 0, 255).astype(np.uint8)
            Image.fromarray(img, "RGBA").save(out / cam / f"{k:03d}.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
