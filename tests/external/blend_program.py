"""An external morphing program for the adapter's tests: it imports nothing from texmorph.

Reads the task texmorph wrote (task.json), cross-fades each camera's two endpoint images
with numpy and writes <output>/<camera>/<k>.png with Pillow. ``--mode crash`` exits with an
error, ``--mode hang`` never finishes, ``--mode lazy`` forgets the last frame.
"""

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from PIL import Image


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", required=True)
    ap.add_argument("--mode", default="ok", choices=["ok", "crash", "hang", "lazy"])
    args = ap.parse_args()
    task = json.loads(Path(args.task).read_text())
    print(f"blend_program: pair {task['pair']}, {len(task['cameras'])} camera(s), {len(task['times'])} times")
    if args.mode == "crash":
        print("blend_program: out of memory (pretend)", file=sys.stderr)
        return 3
    if args.mode == "hang":
        time.sleep(600)
    inp, out = Path(task["input"]), Path(task["output"])
    for cam in task["cameras"]:
        a = np.asarray(Image.open(inp / "eval" / "source" / f"{cam}.png").convert("RGBA"), dtype=np.float64) / 255
        b = np.asarray(Image.open(inp / "eval" / "target" / f"{cam}.png").convert("RGBA"), dtype=np.float64) / 255
        for k, t in enumerate(task["times"]):
            if args.mode == "lazy" and k == len(task["times"]) - 1:
                continue
            alpha = (1 - t) * a[..., 3:] + t * b[..., 3:]
            prem = (1 - t) * a[..., :3] * a[..., 3:] + t * b[..., :3] * b[..., 3:]
            rgb = np.divide(prem, alpha, out=np.zeros_like(prem), where=alpha > 0)
            img = np.clip(np.rint(np.concatenate([rgb, alpha], -1) * 255), 0, 255).astype(np.uint8)
            (out / cam).mkdir(parents=True, exist_ok=True)
            Image.fromarray(img, "RGBA").save(out / cam / f"{k:03d}.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
