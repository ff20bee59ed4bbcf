"""An external morphing program: it imports nothing from texmorph (docs/external_methods.md).

texmorph runs it once per pair as `python morph.py --task TASK --ease EASE`. It reads the task
(task.json: times, cameras, folders, config), the two endpoint images of each evaluation camera
(input/eval/source|target/<camera>.png), and writes output/<camera>/<k>.png for every time t_k:
8-bit RGBA, straight alpha, the split's resolution.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from PIL import Image


def weight(t: float, ease: str) -> float:
    """How much of B the frame at t shows."""
    return t * t * (3 - 2 * t) if ease == "smoothstep" else t


def blend(a: np.ndarray, b: np.ndarray, w: float) -> np.ndarray:
    """Premultiplied cross-fade of two straight-alpha RGBA images in [0, 1]."""
    alpha = (1 - w) * a[..., 3:] + w * b[..., 3:]
    prem = (1 - w) * a[..., :3] * a[..., 3:] + w * b[..., :3] * b[..., 3:]
    rgb = np.divide(prem, alpha, out=np.zeros_like(prem), where=alpha > 0)
    return np.concatenate([rgb, alpha], -1)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", required=True, help="task.json written by texmorph")
    ap.add_argument("--ease", default="linear", choices=["linear", "smoothstep"])
    args = ap.parse_args()
    task = json.loads(Path(args.task).read_text())
    inp, out = Path(task["input"]), Path(task["output"])
    print(
        f"my-morph: pair {task['pair']}, {len(task['cameras'])} camera(s), {len(task['times'])} times, ease {args.ease}"
    )
    for cam in task["cameras"]:
        a, b = (
            np.asarray(Image.open(inp / "eval" / side / f"{cam}.png").convert("RGBA"), dtype=np.float64) / 255
            for side in ("source", "target")
        )
        (out / cam).mkdir(parents=True, exist_ok=True)
        for k, t in enumerate(task["times"]):
            frame = np.clip(np.rint(blend(a, b, weight(t, args.ease)) * 255), 0, 255).astype(np.uint8)
            Image.fromarray(frame, "RGBA").save(out / cam / f"{k:03d}.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
