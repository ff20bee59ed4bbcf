"""Helpers shared by the tests (a uniquely named module: tests/ has several conftest.py)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

SHARED = Path(__file__).resolve().parents[1].parent / "shared"
#: the external method of the README and docs/external_methods.md
EXAMPLE_TOML = Path(__file__).resolve().parents[1] / "docs" / "examples" / "my-morph" / "my-morph.toml"


def shared_assets() -> Path:
    p = SHARED / "assets"
    if not p.is_dir():
        pytest.skip(f"../shared/assets not found at {p} (the shared test material sits beside the checkout)")
    return p


def draw_object(kind: str, size: int, shift: float = 0.0, colour=(0.8, 0.3, 0.2)) -> np.ndarray:
    """[size, size, 4] straight-alpha RGBA: a textured disc or square, anti-aliased edge."""
    yy, xx = (np.mgrid[0:size, 0:size] + 0.5) / size
    cx = 0.5 + shift
    if kind == "disc":
        d = 0.32 - np.hypot(xx - cx, yy - 0.5)
    else:
        d = 0.28 - np.maximum(abs(xx - cx), abs(yy - 0.5))
    alpha = np.clip(d * size + 0.5, 0, 1)
    stripes = 0.5 + 0.5 * np.sin(xx * 40 + yy * 13)
    rgb = np.stack(
        [colour[0] * (0.6 + 0.4 * stripes), colour[1] + 0.3 * stripes * (yy > 0.5), np.full_like(xx, colour[2])], -1
    )
    return np.concatenate([np.clip(rgb, 0, 1), alpha[..., None]], -1).astype(np.float32)


def write_tiny_split(root: Path, split_id: str = "tiny", size: int = 32, K: int = 5) -> Path:
    from texmorph.imageio import write_rgba
    from texmorph.splits import hash_split_folder
    from texmorph.types import Camera

    times = [k / (K - 1) for k in range(K)]
    pairs = [
        ("disc-square", "disc", "square", (0.8, 0.3, 0.2), (0.2, 0.4, 0.9)),
        ("square-disc", "square", "disc", (0.3, 0.7, 0.3), (0.9, 0.8, 0.1)),
    ]
    manifest = {
        "format": "texmorph-split",
        "format_version": 2,
        "id": split_id,
        "version": "1",
        "times": times,
        "resolution": [size, size],
        "background": [1.0, 1.0, 1.0],
        "pairs": [],
    }
    for pid, ka, kb, ca, cb in pairs:
        manifest["pairs"].append({"id": pid, "category": [ka, kb], "group": "shapes", "kind": "synthetic"})
        for side, kind, col in (("source", ka, ca), ("target", kb, cb)):
            frames = []
            for i, az in enumerate((0, 90, 180, 270)):
                cam = Camera.look_at(
                    (3 * np.cos(np.radians(az)), 3 * np.sin(np.radians(az)), 1.0), width=size, height=size, fov_x_deg=40
                )
                write_rgba(root / pid / side / "images" / f"{i:03d}.png", draw_object(kind, size, 0.05 * i, col))
                frames.append({"file_path": f"images/{i:03d}.png", **cam.to_json()})
            (root / pid / side / "transforms_train.json").write_text(json.dumps({"frames": frames}))
        cams = {}
        for j, az in enumerate((45, 225)):
            cid = f"ring-{j:02d}"
            cams[cid] = Camera.look_at(
                (3 * np.cos(np.radians(az)), 3 * np.sin(np.radians(az)), 1.0), width=size, height=size, fov_x_deg=40
            ).to_json()
            write_rgba(root / pid / "eval" / "source" / f"{cid}.png", draw_object(ka, size, 0.03 * j, ca))
            write_rgba(root / pid / "eval" / "target" / f"{cid}.png", draw_object(kb, size, -0.03 * j, cb))
        (root / pid / "eval" / "cameras.json").write_text(json.dumps({"camera_convention": "opengl", "cameras": cams}))
    (root / "split.json").write_text(json.dumps(manifest))
    manifest["sha256"] = hash_split_folder(root)
    (root / "split.json").write_text(json.dumps(manifest, indent=2))
    return root


def texmorph_cli(*args: str, env: dict | None = None, cwd: Path | None = None):
    """Run the real `texmorph` CLI in a subprocess; returns CompletedProcess."""
    import subprocess
    import sys

    e = dict(os.environ)
    e.update(env or {})
    return subprocess.run(
        [sys.executable, "-m", "texmorph", *args], capture_output=True, text=True, env=e, cwd=cwd, timeout=900
    )


@pytest.fixture(autouse=True)
def one_torch_thread():
    """One intra-op torch thread for a test folder's tests (import it into its conftest.py):
    CI shares its two cores with the rest of the suite, and OpenMP worker threads waiting for
    a busy core make small tensor ops many times slower."""
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
