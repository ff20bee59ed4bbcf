"""`texmorph new-method NAME`: a runnable skeleton of a method, which passes `texmorph test-method`
as written.

A plugin package (the default: ``pyproject.toml`` with the entry point, ``spec.py``, ``method.py``,
a test) or, with ``external=True``, an external method (``NAME.toml``, the program ``morph.py``,
a test). On the ``multiview`` track the skeleton shows, at any camera, the input view of A and of
B nearest to it, blended over t; on the ``image-pair`` track it cross-fades the two endpoint
images of each evaluation camera. Replace the body of ``render`` (or of ``morph.py``'s
``frame``) with your method.
"""

from __future__ import annotations

from pathlib import Path

from .errors import TexmorphError, check_id
from .method import TRACKS

__all__ = ["write_skeleton"]


def write_skeleton(name: str, out: str | Path, track: str = "multiview", external: bool = False) -> list[Path]:
    """Write the skeleton of method ``name`` into the new folder ``out``; returns the files written."""
    check_id("method", name)
    if track not in TRACKS:
        raise TexmorphError(f"track must be one of {list(TRACKS)}, got {track!r}")
    out = Path(out)
    if out.exists() and any(out.iterdir()):
        raise TexmorphError(f"{out} exists and is not empty; give another --out (new-method writes a new folder)")
    pkg = "texmorph_" + name.replace("-", "_")
    cls = "".join(p.capitalize() for p in name.replace("_", "-").split("-") if p) or "Method"
    if not cls[0].isalpha():
        cls = "M" + cls
    fill = {
        "NAME": name,
        "PKG": pkg,
        "CLASS": cls,
        "TRACK": track,
        "INPUTS": '("endpoints",)' if track == "image-pair" else '("source_views", "target_views")',
        "WHAT": _WHAT[track],
    }
    if external:
        files = {f"{name}.toml": _TOML, "morph.py": _PROGRAM[track], f"test_{pkg}.py": _EXTERNAL_TEST}
    else:
        files = {
            "pyproject.toml": _PYPROJECT,
            "README.md": _README,
            f"src/{pkg}/__init__.py": _INIT,
            f"src/{pkg}/spec.py": _SPEC,
            f"src/{pkg}/method.py": _METHOD[track],
            f"tests/test_{pkg}.py": _TEST,
        }
    written = []
    for rel, template in files.items():
        text = template
        for k, v in fill.items():
            text = text.replace(f"@{k}@", v)
        path = out / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        written.append(path)
    return written


_WHAT = {
    "multiview": "at any camera, the input views of A and B nearest to it, blended over t",
    "image-pair": "a premultiplied cross-fade of the two endpoint images of each evaluation camera",
}

_PYPROJECT = """[build-system]
requires = ["setuptools>=68"]
build-backend = "setuptools.build_meta"

[project]
name = "@PKG@"
version = "0.1.0"
description = "texmorph method @NAME@: @WHAT@"
requires-python = ">=3.10"
dependencies = ["texmorph", "numpy", "pillow"]

# the one line that makes texmorph find the method (`texmorph ls methods`)
[project.entry-points."texmorph.methods"]
@NAME@ = "@PKG@.spec:spec"

[tool.setuptools.packages.find]
where = ["src"]
"""

_README = """# @NAME@: a texmorph method

    pip install -e .                       # registers the method with texmorph (entry point)
    texmorph test-method @NAME@            # the conformance checklist, on the `test` split
    texmorph eval --method @NAME@ --split test
    python -m pytest tests                 # the same checklist as a test

Today it does @WHAT@. Replace `render` in src/@PKG@/method.py with your method; options go into
the config dataclass in src/@PKG@/spec.py (`--set KEY=VALUE`). Walk-through: texmorph's
docs/methods.md.
"""

_INIT = '''"""The texmorph method @NAME@ (its spec is in spec.py, its implementation in method.py)."""
'''

_SPEC = '''"""The cheap part of @NAME@: `texmorph ls methods` imports it, so it imports only texmorph."""

from dataclasses import dataclass

from texmorph import MethodSpec


@dataclass(frozen=True)
class @CLASS@Config:
    blend: bool = True  # cross-fade over t; False: cut from A to B at t = 0.5


spec = MethodSpec(
    id="@NAME@",
    name="@NAME@",
    version="0.1",
    description="@WHAT@",
    track="@TRACK@",
    implementation="@PKG@.method:@CLASS@",  # imported only when the method runs
    inputs=@INPUTS@,
    outputs=("rgba",),
    config=@CLASS@Config,
    license="Apache-2.0",
)
'''

_BLEND = '''

def blend(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    """Premultiplied cross-fade of two straight-alpha RGBA images ``[H, W, 4]`` in [0, 1]."""
    alpha = (1 - t) * a[..., 3:] + t * b[..., 3:]
    prem = (1 - t) * a[..., 3:] * a[..., :3] + t * b[..., 3:] * b[..., :3]
    rgb = np.divide(prem, alpha, out=np.zeros_like(prem), where=alpha > 0)
    return np.concatenate([rgb, alpha], axis=-1)
'''

_METHOD = {
    "multiview": '''"""@NAME@: @WHAT@."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from PIL import Image

from texmorph import Camera, MethodInputs
'''
    + _BLEND
    + '''

class @CLASS@:
    def __init__(self, spec, config):
        self.spec, self.config = spec, config

    def prepare(self, inputs: MethodInputs, workdir: Path, progress) -> None:
        """Once per pair: the expensive part (here: load the input views of A and B)."""
        self.views = {}
        for side, capture in (("a", inputs.source), ("b", inputs.target)):
            progress(0, 2, f"loading {side}")
            dirs = np.stack([c.position / np.linalg.norm(c.position) for c in capture.cameras])
            self.views[side] = (dirs, capture.load_images())

    def _nearest(self, side: str, camera: Camera) -> np.ndarray:
        dirs, images = self.views[side]
        img = images[int(np.argmax(dirs @ (camera.position / np.linalg.norm(camera.position))))]
        if img.shape[:2] != (camera.height, camera.width):
            img = np.asarray(Image.fromarray(np.rint(img * 255).astype(np.uint8)).resize(
                (camera.width, camera.height), Image.BILINEAR), dtype=np.float32) / 255
        return img

    def render(self, camera: Camera, t: float) -> np.ndarray:
        """[camera.height, camera.width, 4] straight-alpha sRGB in [0, 1], at any camera and t."""
        a, b = self._nearest("a", camera), self._nearest("b", camera)
        if not self.config.blend:
            return a if t < 0.5 else b
        return blend(a, b, t)
''',
    "image-pair": '''"""@NAME@: @WHAT@."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from texmorph import Camera, MethodInputs, TexmorphError
from texmorph.imageio import read_rgba
'''
    + _BLEND
    + '''

class @CLASS@:
    def __init__(self, spec, config):
        self.spec, self.config = spec, config

    def prepare(self, inputs: MethodInputs, workdir: Path, progress) -> None:
        """Once per pair: read the endpoint images (A and B at each evaluation camera)."""
        self.inputs = inputs
        self.ends = {cid: (read_rgba(a), read_rgba(b)) for cid, (a, b) in inputs.endpoints.items()}

    def render(self, camera: Camera, t: float) -> np.ndarray:
        """[camera.height, camera.width, 4] straight-alpha sRGB in [0, 1] at an evaluation camera."""
        cid = self.inputs.camera_id(camera)  # camera.id, or the evaluation camera equal to it
        if cid not in self.ends:
            raise TexmorphError(f"{self.spec.id}: no endpoint images at camera {camera.id or '(no id)'!r}")
        a, b = self.ends[cid]
        if not self.config.blend:
            return a if t < 0.5 else b
        return blend(a, b, t)
''',
}

_TEST = '''"""@NAME@ passes texmorph's conformance checklist (what `texmorph test-method @NAME@` runs) on the
`test` split, which is built into $TEXMORPH_HOME on first use (a few seconds)."""

from texmorph.conformance import check_method
from texmorph.splits import load_split

from @PKG@.spec import spec


def test_passes_the_conformance_checklist():
    checks = check_method(spec, load_split("test"))
    assert [c for c in checks if c.status == "fail"] == [], checks
'''

_TOML = """# @NAME@: an external texmorph method (a program in its own environment; texmorph's
# docs/external_methods.md). Try it:
#   texmorph test-method @NAME@.toml
#   texmorph eval --method @NAME@.toml --split test
id = "@NAME@"
name = "@NAME@"
version = "0.1"
track = "@TRACK@"
description = "@WHAT@"
license = "Apache-2.0"

[config]                  # the method's options (science): `--set KEY=VALUE`, task.json, {config.KEY}
blend = true              # cross-fade over t; false: cut from A to B at t = 0.5

[env]                     # the program's virtualenv: texmorph creates it once (texmorph install-method)
requirements = ["numpy>=1.24", "pillow>=10"]

[run]
command = ["{python}", "{spec_dir}/morph.py", "--task", "{task}", "--blend", "{config.blend}"]
timeout_s = 600
"""

_PROGRAM_HEAD = '''"""@NAME@: @WHAT@.

texmorph runs `python morph.py --task TASK --blend true|false` and reads back
output/<camera>/<k>.png (8-bit RGBA, straight alpha, the task's resolution) for every camera of
the task and k = 000 .. len(times) - 1. It imports nothing from texmorph.
"""

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from PIL import Image


def load(path: Path, size: tuple[int, int]) -> np.ndarray:
    """An RGBA PNG as float [H, W, 4] in [0, 1], resized to ``size`` (W, H) if it differs."""
    img = Image.open(path).convert("RGBA")
    if img.size != tuple(size):
        img = img.resize(tuple(size), Image.BILINEAR)
    return np.asarray(img, dtype=np.float64) / 255


def blend(a: np.ndarray, b: np.ndarray, t: float) -> np.ndarray:
    """Premultiplied cross-fade of two straight-alpha RGBA images."""
    alpha = (1 - t) * a[..., 3:] + t * b[..., 3:]
    prem = (1 - t) * a[..., 3:] * a[..., :3] + t * b[..., 3:] * b[..., :3]
    rgb = np.divide(prem, alpha, out=np.zeros_like(prem), where=alpha > 0)
    return np.concatenate([rgb, alpha], axis=-1)
'''

_PROGRAM_TAIL = """

def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", required=True, help="task.json written by texmorph")
    ap.add_argument("--blend", default="true", choices=["true", "false"])
    args = ap.parse_args()
    task = json.loads(Path(args.task).read_text())
    out = Path(task["output"])
    print(f"@NAME@: pair {task['pair']}, cameras {task['cameras']}, {len(task['times'])} times")
    ends = endpoints(task)
    for cam in task["cameras"]:
        a, b = ends[cam]
        (out / cam).mkdir(parents=True, exist_ok=True)
        for k, t in enumerate(task["times"]):
            f = blend(a, b, t) if args.blend == "true" else (a if t < 0.5 else b)
            frame = np.clip(np.rint(f * 255), 0, 255).astype(np.uint8)
            Image.fromarray(frame, "RGBA").save(out / cam / f"{k:03d}.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
"""

_PROGRAM = {
    "image-pair": _PROGRAM_HEAD
    + '''

def endpoints(task: dict) -> dict:
    """camera -> (A, B): the endpoint images the image-pair track gives (input/eval/source|target)."""
    inp = Path(task["input"]) / "eval"
    return {c: (load(inp / "source" / f"{c}.png", task["resolution"]), load(inp / "target" / f"{c}.png",
                                                                            task["resolution"]))
            for c in task["cameras"]}
'''
    + _PROGRAM_TAIL,
    "multiview": _PROGRAM_HEAD
    + '''

def nearest(capture: Path, position: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """The input view of a capture (NeRF layout: transforms_train.json, images/) whose camera
    direction is nearest to ``position``'s."""
    frames = json.loads((capture / "transforms_train.json").read_text())["frames"]
    dirs = np.array([np.array(f["transform_matrix"])[:3, 3] for f in frames])
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    best = frames[int(np.argmax(dirs @ (position / np.linalg.norm(position))))]
    return load(capture / best["file_path"], size)


def endpoints(task: dict) -> dict:
    """camera -> (A, B): here the nearest input views of A and B (input/source, input/target) to
    each camera of input/eval/cameras.json (OpenGL camera-to-world matrices)."""
    inp = Path(task["input"])
    cams = json.loads((inp / "eval" / "cameras.json").read_text())["cameras"]
    out = {}
    for c in task["cameras"]:
        pos = np.array(cams[c]["transform_matrix"])[:3, 3]
        out[c] = (nearest(inp / "source", pos, task["resolution"]), nearest(inp / "target", pos, task["resolution"]))
    return out
'''
    + _PROGRAM_TAIL,
}

_EXTERNAL_TEST = '''"""@NAME@ passes texmorph's conformance checklist (what `texmorph test-method @NAME@.toml` runs)
on the `test` split, built into $TEXMORPH_HOME on first use, like the program's environment."""

from pathlib import Path

from texmorph.conformance import check_method
from texmorph.external import load_method_file
from texmorph.splits import load_split


def test_passes_the_conformance_checklist():
    spec = load_method_file(Path(__file__).with_name("@NAME@.toml"))
    checks = check_method(spec, load_split("test"))
    assert [c for c in checks if c.status == "fail"] == [], checks
'''
