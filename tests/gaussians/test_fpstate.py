"""The floating-point state of a fit: the same bits whatever ran before it in the process."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import torch

from texmorph_gaussians.fpstate import flushes_denormals, pinned_float_state, worker_states

#: a child process: write the tiny capture, set up the floating-point state of ``SETUP``, fit it with
#: two threads and print the sha256 of the Gaussians' bytes (the fit pinned, and optionally not)
CHILD = textwrap.dedent("""
    import hashlib, json, sys
    import torch
    sys.path.insert(0, {tests!r})
    from gaussians.helpers import write_tiny_capture
    from gaussians.test_fpstate import CONFIG
    from texmorph.types import Capture
    from texmorph_gaussians.fitting import fit

    torch.set_num_threads(2)
    cap = Capture.load(write_tiny_capture(__import__("pathlib").Path({root!r})))

    def digest(g):
        return hashlib.sha256(b"".join(t.contiguous().numpy().tobytes() for t in g.tensors())).hexdigest()

    setup = {setup!r}
    if setup == "flush, then workers":  # every thread torch makes from now on flushes
        torch.set_flush_denormal(True)
    torch.ones(1 << 20).mul_(2)  # a parallel operator: torch's OpenMP workers exist now
    if setup == "workers, then flush":  # SemMorph3D's training: it turns flushing on in the main thread
        torch.set_flush_denormal(True)
    out = {{"pinned": digest(fit(cap, CONFIG, progress=False))}}
    if {unpinned!r}:
        out["unpinned"] = digest(fit.__wrapped__(cap, CONFIG, progress=False))
    print(json.dumps(out))
""")


def _config():
    from texmorph_gaussians.fitting import DensifyConfig, FitConfig, InitConfig, OptimConfig

    return FitConfig(
        name="fpstate",
        resolution=32,
        iterations=60,
        sh_degree=1,
        sh_increase_every=20,
        max_scale=0.1,
        init=InitConfig(points=300, hull_grid=32),
        optim=OptimConfig(lr_means=3e-3, lr_means_final=1e-4),
        densify=DensifyConfig(densify_from=10, densify_until=50, densify_every=10, max_gaussians=600),
    )


CONFIG = _config()


def _fit_in_child(tmp_path: Path, setup: str, unpinned: bool = False) -> dict[str, str]:
    tests = str(Path(__file__).resolve().parents[1])
    code = CHILD.format(
        tests=tests, root=str(tmp_path / setup.replace(" ", "_").replace(",", "")), setup=setup, unpinned=unpinned
    )
    # passive OpenMP workers: two threads spinning on a shared 2-core machine take ten times longer
    res = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        timeout=600,
        env=dict(os.environ, OMP_WAIT_POLICY="PASSIVE"),
    )
    assert res.returncode == 0, res.stderr[-3000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


def test_a_fit_is_the_same_bits_whatever_the_process_flushes(tmp_path):
    fresh = _fit_in_child(tmp_path, "fresh")
    after_training = _fit_in_child(tmp_path, "workers, then flush", unpinned=True)
    flushing_workers = _fit_in_child(tmp_path, "flush, then workers")
    # the test can fail: unpinned, this fit comes out different once denormals are flushed
    assert after_training["unpinned"] != fresh["pinned"], (
        "this fit makes no denormals, so it cannot tell a pinned fit from an unpinned one: make it one that does"
    )
    assert after_training["pinned"] == fresh["pinned"]
    assert flushing_workers["pinned"] == fresh["pinned"]


def test_pinned_float_state_sets_and_restores_every_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        assert not flushes_denormals()
        workers = worker_states()
        if workers is None:
            pytest.skip("torch's OpenMP runtime is not reachable here (not Linux, or another back end)")
        assert workers == [False, False]
        with pinned_float_state(flush_denormal=True):
            assert flushes_denormals() and worker_states() == [True, True]
            with pinned_float_state(flush_denormal=False):  # nested: the inner state, then the outer again
                assert not flushes_denormals() and worker_states() == [False, False]
            assert flushes_denormals() and worker_states() == [True, True]
        assert not flushes_denormals() and worker_states() == [False, False]
        torch.set_flush_denormal(True)  # a caller that flushes gets its state back, whatever the block did
        with pinned_float_state(flush_denormal=False):
            assert not flushes_denormals()
        assert flushes_denormals() and worker_states() == [True, False]  # the worker kept its own
    finally:
        torch.set_flush_denormal(False)
        with pinned_float_state(False):
            pass
        torch.set_num_threads(n)
