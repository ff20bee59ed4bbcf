"""The built-in split recipes: cheap to list, readable by Split.load, deterministic."""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from texmorph_datasets.recipes import MINI, MINI_RECIPE, TEST, TEST_RECIPE


def test_recipes_import_only_texmorph():
    code = (
        "import sys, texmorph_datasets.recipes as r\n"
        "heavy = [m for m in ('mitsuba', 'drjit', 'trimesh', 'PIL', 'scipy') if m in sys.modules]\n"
        "print('HEAVY', heavy, r.TEST.id, r.MINI.id)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "HEAVY [] test mini" in out


def test_recipes_look_at_the_shared_assets_when_full_is_first_used_not_at_import(tmp_path):
    """The records module probes no file system when imported: ``full``'s version and pairs come
    from what ../shared/assets holds when ``FULL`` is first asked for."""
    code = (
        "import pathlib, sys, texmorph_datasets.recipes as r\n"
        "root = pathlib.Path(sys.argv[1])\n"
        "for n in r.SCAN_ASSETS:\n"
        "    (root / n).mkdir(parents=True)\n"  # the scans arrive after the import
        "print(r.FULL.version, r.FULL.pairs, len(r.FULL_RECIPE.pairs), r.FULL is r.full_spec())\n"
    )
    env = {**os.environ, "TEXMORPH_SHARED_ASSETS": str(tmp_path)}
    out = subprocess.run(
        [sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, env=env, check=True
    ).stdout
    assert out.split() == ["5-nophone", "55", "55", "True"]


def test_specs_match_recipes():
    for spec, recipe in ((TEST, TEST_RECIPE), (MINI, MINI_RECIPE)):
        assert spec.pairs == len(recipe.pairs) and spec.K == len(recipe.times)
        assert spec.resolution == recipe.resolution
    assert MINI.K == 11 and MINI_RECIPE.n_input >= 24 and MINI_RECIPE.n_eval == 8
    assert TEST.K == 5 and TEST_RECIPE.times == (0.0, 0.25, 0.5, 0.75, 1.0)


@pytest.mark.parametrize("recipe", [TEST_RECIPE, MINI_RECIPE], ids=["test", "mini"])
def test_eval_cameras_never_input_views(recipe):
    from texmorph_datasets.cameras import input_and_eval_cameras, min_separation_deg

    inputs, evals = input_and_eval_cameras(
        recipe.n_input,
        recipe.n_eval,
        recipe.resolution,
        recipe.radius,
        recipe.fov_x_deg,
        recipe.eval_elevation_deg,
        companion_deg=recipe.eval_companion_deg,
    )
    ring = [f"ring-{k:02d}" for k in range(recipe.n_eval)]
    assert len(inputs) == recipe.n_input and [c.id for c in evals] == ring + [r + "b" for r in ring]
    sep = min_separation_deg(np.array([c.position for c in inputs]), np.array([c.position for c in evals]))
    assert sep >= 5.0
    assert not any(np.allclose(a.c2w, b.c2w, atol=1e-3) for a in inputs for b in evals)
    # the companions move neither the input views nor the ring (so renders and fits carry over)
    inputs0, evals0 = input_and_eval_cameras(
        recipe.n_input, recipe.n_eval, recipe.resolution, recipe.radius, recipe.fov_x_deg, recipe.eval_elevation_deg
    )
    assert [c.id for c in evals0] == ring
    assert all(np.array_equal(a.c2w, b.c2w) for a, b in zip(inputs, inputs0))
    assert all(np.array_equal(a.c2w, b.c2w) for a, b in zip(evals[: recipe.n_eval], evals0))


def test_objects_fill_the_frame():
    """Every point of the unit sphere projects inside the image (objects are never cut off)."""
    from texmorph_datasets.cameras import input_and_eval_cameras

    inputs, evals = input_and_eval_cameras(24, 8, (128, 128), 2.7, 45.0, 20.0)
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(2000, 3))
    pts /= np.linalg.norm(pts, axis=1, keepdims=True)
    for cam in inputs + evals:
        uv = cam.project(pts)
        assert uv.min() > 0 and uv.max() < 128


def _file_hashes(root: Path) -> dict[str, str]:
    return {
        p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


_BUILD = (
    "import sys\nfrom pathlib import Path\nfrom texmorph.splits import build_split\n"
    "from texmorph_datasets.recipes import TEST\n"
    "print(build_split(TEST, Path(sys.argv[1])))\n"
)


@pytest.fixture(scope="module")
def built_twice(tmp_path_factory):
    """The test split built in this process and again in a fresh one (Mitsuba determinism
    across processes, not just within one)."""
    from texmorph.splits import build_split

    a_data, b_data = tmp_path_factory.mktemp("a"), tmp_path_factory.mktemp("b")
    calls = []
    a = build_split(TEST, a_data, lambda d, t, m: calls.append((d, t, m)))
    out = subprocess.run([sys.executable, "-c", _BUILD, str(b_data)], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    return a, Path(out.stdout.strip().splitlines()[-1]), calls


@pytest.mark.slow
def test_build_is_deterministic(built_twice):
    a, b, _ = built_twice
    ha, hb = _file_hashes(a), _file_hashes(b)
    assert ha.keys() == hb.keys()
    diff = [k for k in ha if ha[k] != hb[k]]
    assert not diff, diff[:10]
    assert json.loads((a / "split.json").read_text())["sha256"] == json.loads((b / "split.json").read_text())["sha256"]


@pytest.mark.slow
def test_built_split_layout(built_twice):
    from texmorph.imageio import inspect_png, read_rgba
    from texmorph.splits import verify_split
    from texmorph.types import Split

    root, _, calls = built_twice
    verify_split(root)
    split = Split.load(root)
    doc = json.loads((root / "split.json").read_text())
    assert doc["format"] == "texmorph-split" and doc["format_version"] == 2 and doc["id"] == "test"
    assert split.times == TEST_RECIPE.times and split.resolution == (64, 64) and split.background == (1, 1, 1)
    assert doc["render"]["variant"] in ("llvm_ad_rgb", "scalar_rgb") and doc["render"]["spp"] == TEST_RECIPE.spp
    assert [p.id for p in split.pairs] == ["plate-bowl", "apple-orange"]
    assert calls[-1][0] == calls[-1][1] == 4 * (8 + 3 + 3)  # progress counts views (ring + companions)
    for pair in split.pairs:
        assert pair.category == (pair.id.split("-")[0], pair.id.split("-")[1])
        for cap, truth in ((pair.source, pair.source_truth), (pair.target, pair.target_truth)):
            assert len(cap) == 8 and truth.mesh_path is not None and truth.parts_path is not None
            assert cap.meta["licence"] and cap.meta["category"] in pair.category
            assert len(truth.depth_paths) == len(truth.normal_paths) == 8 and truth.depth_unit > 0
            assert truth.meta["seed"] == int(truth.meta["object"].rsplit("-s", 1)[1])
            # the input capture holds the input views and nothing else (split format 2)
            files = sorted(p.relative_to(cap.root).as_posix() for p in cap.root.rglob("*") if p.is_file())
            assert files == [f"images/{k:03d}.png" for k in range(8)] + ["transforms_train.json"]
            assert set(cap.meta) <= {"category", "kind", "licence", "attribution"}
            parts = json.loads(truth.parts_path.read_text())
            assert len(parts["face_labels"]) > 0
            imgs = cap.load_images()
            assert imgs.shape == (8, 64, 64, 4)
            assert imgs[..., 3].max() == 1.0 and imgs[:, 0, 0, 3].max() == 0.0  # object on transparent bg
            assert 0.05 < imgs[..., 3].mean() < 0.9
            for cam in cap.cameras:
                assert not any(np.allclose(cam.c2w, ec.c2w, atol=1e-3) for ec in pair.cameras.values())
        assert sorted(pair.cameras) == ["ring-00", "ring-00b", "ring-01", "ring-01b", "ring-02", "ring-02b"]
        assert pair.view_pairs == (("ring-00", "ring-00b"), ("ring-01", "ring-01b"), ("ring-02", "ring-02b"))
        for a, b in pair.view_pairs:  # the companion: 10 degrees further in azimuth, same elevation and distance
            pa, pb = pair.cameras[a].position, pair.cameras[b].position
            assert np.degrees(np.arctan2(pb[1], pb[0]) - np.arctan2(pa[1], pa[0])) % 360 == pytest.approx(10.0)
            assert pa[2] == pytest.approx(pb[2]) and np.linalg.norm(pa) == pytest.approx(np.linalg.norm(pb))
        for cid in pair.cameras:
            for path in (pair.gt_source[cid], pair.gt_target[cid]):
                assert inspect_png(path)[0] is None
                assert read_rgba(path).shape == (64, 64, 4)


@pytest.mark.slow
def test_depth_matches_geometry(built_twice):
    """Stored depth agrees with the GT mesh: the depth at the object's nearest pixel is
    about the camera distance minus the mesh's extent toward the camera."""
    from PIL import Image

    from texmorph.types import Split

    root, _, _ = built_twice
    pair = Split.load(root).pairs[1]  # the apple
    cap, truth = pair.source, pair.source_truth
    import trimesh

    mesh = trimesh.load(truth.mesh_path, process=False)
    for depth_path, cam in zip(truth.depth_paths[:3], cap.cameras):
        d = np.asarray(Image.open(depth_path), dtype=np.float64) * truth.depth_unit
        w2c = cam.opencv_w2c()
        z = mesh.vertices @ w2c[:3, :3].T + w2c[:3, 3]
        assert abs(d[d > 0].min() - z[:, 2].min()) < 0.05
        assert d[d > 0].max() <= z[:, 2].max() + 0.05


@pytest.mark.slow
def test_damage_is_named_and_build_force_renders_it_again(tmp_path):
    """Split files are hard links into the object cache: damage done through the split is in the
    cache too. Verification names the file and the repair; `build --force` re-renders the damaged
    object (not relinking the damaged render) and the file comes back byte for byte."""
    from texmorph.errors import TexmorphError
    from texmorph.splits import build_split, verify_split

    data = tmp_path / "home"
    root = build_split(TEST, data)
    assert (root / "files.sha256").is_file()
    gt = root / "plate-bowl" / "eval" / "target" / "ring-01b.png"
    other = root / "plate-bowl" / "eval" / "target" / "ring-02.png"
    original = gt.read_bytes()
    # the cache's files are read-only: a user other than root cannot damage them through a split
    assert not any(f.stat().st_mode & 0o222 for f in (root / "plate-bowl").rglob("*.png"))
    if os.geteuid() != 0:
        with pytest.raises(PermissionError):
            gt.write_bytes(b"x")
    os.chmod(gt, 0o644)  # as someone who insists would
    gt.write_bytes(other.read_bytes())  # another valid PNG: only a hash can tell
    with pytest.raises(TexmorphError, match=r"changed 1: plate-bowl/eval/target/ring-01b\.png") as e:
        verify_split(root)
    assert "texmorph build --split test --force" in str(e.value)
    msgs: list[str] = []
    build_split(TEST, data, progress=lambda d, n, m: msgs.append(m), force=True)
    assert any("cached renders damaged, rendering again" in m for m in msgs)
    assert gt.read_bytes() == original
    verify_split(root)
    (root / "apple-orange" / "source" / "images" / "003.png").unlink()
    with pytest.raises(TexmorphError, match=r"missing 1: apple-orange/source/images/003\.png"):
        verify_split(root)


def test_a_render_worker_that_hangs_at_the_end_is_killed_and_the_build_goes_on(monkeypatch):
    """``proc.wait(timeout=60) is None`` could never be true (wait raises TimeoutExpired), so a
    worker that did not exit left the consumer loop waiting for its exit event forever."""
    import subprocess
    import sys
    import time
    from types import SimpleNamespace

    from texmorph_datasets import render_exec

    hang = (
        "import json, sys, time\n"
        "sys.stdin.readline(); print(json.dumps({'ready': True}), flush=True)\n"
        "for line in sys.stdin:\n"
        "    if not line.strip(): break\n"
        "    print(json.dumps({'done': 'obj', 'meta': {'ok': 1}}), flush=True)\n"
        "while True: time.sleep(1)\n"
    )
    monkeypatch.setattr(render_exec, "WORKER_ARGV", [sys.executable, "-c", hang])
    monkeypatch.setattr(render_exec, "WORKER_EXIT_TIMEOUT_S", 0.5)
    import threading

    job = SimpleNamespace(obj=SimpleNamespace(id="obj"))
    events: list = []
    pool = render_exec.ProcessPool(1, None, 1)
    consumer = threading.Thread(target=lambda: events.extend(pool.run([job])), daemon=True)
    consumer.start()
    consumer.join(20)
    assert not consumer.is_alive(), "the build waits forever for a worker that does not exit"
    assert events == [("done", "obj", {"ok": 1})]
    time.sleep(0.2)
    out = subprocess.run(["pgrep", "-f", "while True: time.sleep"], capture_output=True, text=True)
    assert not out.stdout.strip(), "the hanging worker is still running"


def _dying_worker(monkeypatch) -> None:
    """Render workers that start, take their first job and die (exit 5) before answering."""
    import sys

    from texmorph_datasets import render_exec

    die = (
        "import json, sys\n"
        "sys.stdin.readline(); print(json.dumps({'ready': True}), flush=True)\n"
        "sys.stdin.readline(); sys.exit(5)\n"
    )
    monkeypatch.setattr(render_exec, "WORKER_ARGV", [sys.executable, "-c", die])
    monkeypatch.setenv("TEXMORPH_BUILD_WORKERS", "2")


def test_a_render_worker_that_dies_is_an_internal_error_not_bad_input(tmp_path, monkeypatch, capsys):
    """A dying render worker raised TexmorphError, documented as bad user input, so `texmorph
    build` exited 2 ("bad input") for what is texmorph's own failure: it must exit 3."""
    from texmorph import cli
    from texmorph.errors import WorkerError

    _dying_worker(monkeypatch)
    monkeypatch.setenv("TEXMORPH_HOME", str(tmp_path / "home"))
    monkeypatch.delenv("TEXMORPH_OBJECT_CACHE", raising=False)
    assert cli.main(["build", "--split", "test", "--data-dir", str(tmp_path / "data")]) == cli.EXIT_INTERNAL == 3
    err = capsys.readouterr().err
    assert f"internal error: {WorkerError.__name__}: objects failed to render" in err
    assert "render worker died while rendering" in err and "(status 5)" in err


def test_a_dying_worker_stops_a_custom_build_instead_of_failing_its_entries(tmp_path, monkeypatch):
    """A custom split lists an entry's own failures and builds the rest; a dead worker is not
    the entry's fault, so it is an internal error, not a `failed_entries` line."""
    from texmorph.errors import TexmorphError, WorkerError
    from texmorph.splits import build_custom_split

    _dying_worker(monkeypatch)
    monkeypatch.delenv("TEXMORPH_OBJECT_CACHE", raising=False)
    f = tmp_path / "pairs.yaml"
    f.write_text(
        "render: {resolution: 24, spp: 1, n_input: 3, n_eval: 2, max_depth: 2, normals: false}\n"
        "pairs:\n  - {id: a-b, source: {procedural: apple}, target: {procedural: pear}}\n"
    )
    with pytest.raises(WorkerError, match="render worker died while rendering") as info:
        build_custom_split(f, "mine", tmp_path / "data", lambda d, t, m: None, {})
    assert not isinstance(info.value, TexmorphError)


def test_render_failure_is_bad_input_only_when_every_object_was():
    from texmorph.errors import TexmorphError, WorkerError
    from texmorph.executor import TaskLost
    from texmorph_datasets.builder import render_failure

    bad = render_failure({"a": TexmorphError("not square"), "b": TexmorphError("no texture")})
    assert type(bad) is TexmorphError and "a: TexmorphError: not square; b: TexmorphError: no texture" in str(bad)
    assert type(render_failure({"a": TexmorphError("x"), "b": RuntimeError("segfault")})) is WorkerError
    assert type(render_failure({"b": WorkerError("no render worker left")})) is WorkerError
    # `build --executor ray`: a task whose node died is no bad input either
    assert type(render_failure({"a": TexmorphError("x"), "b": TaskLost("lost")})) is WorkerError
