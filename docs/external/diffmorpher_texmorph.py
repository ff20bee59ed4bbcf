"""Run DiffMorpher on one texmorph task (see diffmorpher.toml). Runs in DiffMorpher's own
environment; imports nothing from texmorph.

For each camera of the task: both endpoint images composited over the split's background
(DiffMorpher takes RGB), resized to 512x512, morphed with DiffMorpher's defaults otherwise
(LoRA interpolation, AdaIN, self-attention lambda 0.6), with
``num_frames`` = the number of task times (DiffMorpher's frames are evenly spaced from A
to B, as texmorph's times are; the script refuses other times). Reschedule sampling, which
DiffMorpher's README turns on, is off here: it moves frame k away from alpha = k / (K - 1),
and texmorph scores frame k as t_k. Frames are resized back
to the task's resolution; alpha is 1 where a pixel differs from the background by more
than 8/255 (the rule texmorph applies to RGB frames, docs/formats.md).
"""

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np
import torch
from PIL import Image

sys.path.insert(0, os.path.expanduser(os.environ.get("DIFFMORPHER_DIR", "~/src/DiffMorpher")))
from model import DiffMorpherPipeline  # noqa: E402  (DiffMorpher's own module)


def over(path: Path, bg: np.ndarray) -> Image.Image:
    rgba = np.asarray(Image.open(path).convert("RGBA"), dtype=np.float64) / 255
    rgb = rgba[..., :3] * rgba[..., 3:] + bg * (1 - rgba[..., 3:])
    return Image.fromarray(np.clip(np.rint(rgb * 255), 0, 255).astype(np.uint8)).resize((512, 512), Image.LANCZOS)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", required=True)
    ap.add_argument("--model_path", default="stabilityai/stable-diffusion-2-1-base")
    args = ap.parse_args()
    task = json.loads(Path(args.task).read_text())
    times = np.asarray(task["times"])
    if len(times) < 2 or not np.allclose(times, np.linspace(0, 1, len(times))):
        print(f"DiffMorpher makes evenly spaced frames from t = 0 to 1; got times {task['times']}", file=sys.stderr)
        return 2
    inp, out, bg = Path(task["input"]), Path(task["output"]), np.asarray(task["background"])
    W, H = task["resolution"]
    pipe = DiffMorpherPipeline.from_pretrained(args.model_path, torch_dtype=torch.float32).to("cuda")
    for cam in task["cameras"]:
        work = Path(task["output"]).parent / f"dm-{cam}"
        work.mkdir(exist_ok=True)
        a, b = work / "a.png", work / "b.png"
        over(inp / "eval" / "source" / f"{cam}.png", bg).save(a)
        over(inp / "eval" / "target" / f"{cam}.png", bg).save(b)
        frames = pipe(
            img_path_0=str(a),
            img_path_1=str(b),
            prompt_0="",
            prompt_1="",
            save_lora_dir=str(work / "lora"),
            load_lora_path_0="",
            load_lora_path_1="",
            use_adain=True,
            use_reschedule=False,
            lamd=0.6,
            output_path=str(work),
            num_frames=len(times),
            fix_lora=None,
            save_intermediates=False,
            use_lora=True,
        )
        (out / cam).mkdir(parents=True, exist_ok=True)
        for k, frame in enumerate(frames):
            rgb = np.asarray(frame.convert("RGB").resize((W, H), Image.LANCZOS), dtype=np.float64) / 255
            alpha = (np.abs(rgb - bg).max(-1, keepdims=True) > 8 / 255).astype(np.float64)
            img = np.concatenate([rgb, alpha], -1)
            rgba8 = np.clip(np.rint(img * 255), 0, 255).astype(np.uint8)
            Image.fromarray(rgba8, "RGBA").save(out / cam / f"{k:03d}.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
