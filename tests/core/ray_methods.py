"""Methods for the Ray executor's tests; imported by the Ray workers too (the tests put this
folder on their PYTHONPATH), so they live in a module of their own."""

from __future__ import annotations

import json
import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from texmorph import MethodSpec, Resources
from texmorph_methods.image_pair import CrossFade


@dataclass(frozen=True)
class KillConfig:
    marker_dir: str = ""  # a pair's first attempt leaves a marker here and SIGKILLs its own worker
    space: str = "srgb"  # as crossfade's config


class KillOnce(CrossFade):
    """The cross-fade, except that the first attempt at each pair kills its worker process
    (SIGKILL, mid-task: after prepare, before any frame); the retried attempt runs normally."""

    def prepare(self, inputs, workdir, progress):
        super().prepare(inputs, workdir, progress)
        marker = Path(self.config.marker_dir) / f"{inputs.pair_id}.killed"
        if not marker.exists():
            marker.write_text(str(os.getpid()))
            os.kill(os.getpid(), signal.SIGKILL)


KILL_ONCE = MethodSpec(
    id="kill-once",
    name="Kill once",
    version="1",
    description="crossfade, killed once per pair",
    track="image-pair",
    implementation=f"{__name__}:KillOnce",
    inputs=("endpoints",),
    config=KillConfig,
)


@dataclass(frozen=True)
class GateConfig:
    marker_dir: str = ""  # each attempt at a pair writes <pair>.<node>.<pid>.started here when it reaches the gate
    hold_at: int = 2  # the frame (counted over the pair's cameras and times) the gate is at
    timeout_s: float = 300.0  # an attempt never released fails after this long
    space: str = "srgb"  # as crossfade's config


class Gated(CrossFade):
    """The cross-fade, except that every attempt at a pair, ``hold_at`` frames into it, says
    where it runs (``$TEXMORPH_TEST_NODE``, pid) and waits until the file ``release-<pair>``
    exists: a test kills a node while an attempt of its choice is mid-pair."""

    def prepare(self, inputs, workdir, progress):
        super().prepare(inputs, workdir, progress)
        self.pair_id, self.rendered = inputs.pair_id, 0

    def render(self, camera, t):
        if self.rendered == self.config.hold_at:
            d = Path(self.config.marker_dir)
            (d / f"{self.pair_id}.{os.environ.get('TEXMORPH_TEST_NODE', 'local')}.{os.getpid()}.started").touch()
            deadline = time.monotonic() + self.config.timeout_s
            while not (d / f"release-{self.pair_id}").exists():
                if time.monotonic() > deadline:
                    raise RuntimeError(f"{self.pair_id} was not released within {self.config.timeout_s:g} s")
                time.sleep(0.05)
        self.rendered += 1
        return super().render(camera, t)


GATED = MethodSpec(
    id="gated",
    name="Gated",
    version="1",
    description="crossfade, held mid-pair until released",
    track="image-pair",
    implementation=f"{__name__}:Gated",
    inputs=("endpoints",),
    config=GateConfig,
)


@dataclass(frozen=True)
class ObjectConfig:
    cache_dir: str = ""  # prepare_object writes <object>.json here; prepare refuses a pair without them
    fail_on: str = ""  # pair id whose prepare raises while the file fail_while exists
    fail_while: str = ""
    log: str = ""  # prepare_object appends one line per call


class PerObject:
    """A multiview method with per-object work: ``prepare_object`` stores each object's mean
    colour; ``prepare`` reads both (and fails if they are missing); frames are a disc of the
    mean colour of A, then of B, growing with t."""

    def __init__(self, spec, config):
        self.spec, self.config = spec, config

    @staticmethod
    def _name(capture) -> str:
        """The object's content identity: a capture reaches a method as a copy in a folder of its own."""
        from texmorph.hashing import capture_sha256

        return capture_sha256(capture)[:16]

    def prepare_object(self, capture, background, progress):
        imgs = capture.load_images()
        w = imgs[..., 3:]
        colour = (imgs[..., :3] * w).sum((0, 1, 2)) / max(float(w.sum()), 1e-6)
        Path(self.config.cache_dir, f"{self._name(capture)}.json").write_text(json.dumps(colour.tolist()))
        with open(self.config.log, "a") as f:
            f.write(f"{self._name(capture)} {os.getpid()}\n")

    def prepare(self, inputs, workdir, progress):
        if inputs.pair_id == self.config.fail_on and Path(self.config.fail_while).exists():
            raise RuntimeError(f"cannot morph {inputs.pair_id}")
        self.colours = []
        for cap in (inputs.source, inputs.target):
            path = Path(self.config.cache_dir, f"{self._name(cap)}.json")
            if not path.is_file():
                raise RuntimeError(f"{path.name} was not prepared before the pair")
            self.colours.append(np.array(json.loads(path.read_text()), np.float32))

    def render(self, camera, t):
        yy, xx = np.mgrid[0 : camera.height, 0 : camera.width] / camera.height
        alpha = (np.hypot(xx - 0.5, yy - 0.5) < 0.2 + 0.1 * t).astype(np.float32)
        rgb = (1 - t) * self.colours[0] + t * self.colours[1]
        return np.dstack([np.broadcast_to(rgb, alpha.shape + (3,)), alpha[..., None]]).astype(np.float32)


PER_OBJECT = MethodSpec(
    id="per-object",
    name="Per object",
    version="1",
    description="per-object preparation",
    track="multiview",
    implementation=f"{__name__}:PerObject",
    config=ObjectConfig,
)

NEEDS_GPU = MethodSpec(
    id="needs-gpu",
    name="Needs a GPU",
    version="1",
    description="declares one GPU",
    track="multiview",
    implementation=f"{__name__}:PerObject",
    config=ObjectConfig,
    resources=Resources(cpus=1, gpus=1),
)
