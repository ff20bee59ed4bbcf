"""SemMorph3D end to end on the real `test` split, through the CLI: fits, meshes, training,
frames, geometry, correspondence, the 3D metrics, resume, the conformance checklist, the
bidirectional variant and `texmorph morph`.

Small settings keep it to a few minutes on two cores: the `test` fit preset (64 px, 300
steps), 400-vertex meshes and 120 training steps. What the defaults reach on `mini` is in
docs/semmorph3d.md.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from texmorph_testing import texmorph_cli

pytestmark = pytest.mark.slow

SMALL = [
    "--set",
    "fit_preset=test",
    "--set",
    "mesh_vertices=400",
    "--set",
    "iterations=120",
    "--set",
    "geo_rows=200",
    "--set",
    "colour_iterations=50",
    "--set",
    "mesh_resolution=64",
]


@pytest.fixture(scope="module")
def semmorph_run(test_split, texmorph_home, tmp_path_factory):
    runs = tmp_path_factory.mktemp("semmorph_runs")
    env = {"TEXMORPH_HOME": str(texmorph_home), "OMP_NUM_THREADS": "2"}
    r = texmorph_cli(
        "eval", "--method", "semmorph3d", "--split", "test", "--out", str(runs), "--no-progress", *SMALL, env=env
    )
    assert r.returncode == 0, r.stdout + r.stderr
    return runs, env, r


def test_eval_writes_frames_geometry_correspondence_and_3d_scores(semmorph_run, test_split):
    runs, env, r = semmorph_run
    assert "SemMorph3D [multiview] on test" in r.stdout
    root = runs / "semmorph3d" / "test"
    res = json.loads((root / "results.json").read_text())
    assert not res["pairs_failed"] and set(res["per_pair"]) == {p.id for p in test_split.pairs}
    for pid, vals in res["per_pair"].items():
        pred = root / "predictions" / pid
        assert sorted(p.name for p in (pred / "geometry").iterdir()) == [f"{k:03d}.ply" for k in range(test_split.K)]
        with np.load(pred / "correspondence.npz") as d:
            assert d["source_points"].shape == d["target_points"].shape and d["source_points"].shape[1] == 3
        # a real 3D morph: solid in between (cross-fade is at 0.2-0.3), its t = 0 frame is the fit of A
        assert vals["ghosting"] < 0.1, vals
        assert vals["chamfer_t0"] < 0.1 and vals["chamfer_t1"] < 0.15, vals
        # its geometry over t is A's mesh deformed, one connectivity: the deformation metrics apply (measured on
        # this preset: ARAP 0.016-0.034, stretch p95 1.24-1.40, flips 0.005, tears 0.0006-0.12)
        assert 0 < vals["arap_energy"] < 0.2 and 1 < vals["edge_stretch_p95"] < 3, vals
        assert 0 <= vals["flip_rate"] < 0.1 and 0 <= vals["tear_rate"] < 0.5, vals
        assert 0.0 <= vals["part_transfer"] <= 1.0 and "part_transfer_floor" in vals
        rep = res["method_reports"][pid]
        assert set(rep["stages"]) >= {"fit_a", "fit_b", "mesh", "geodesics", "binding", "training", "rendering"}
        assert rep["scaffolds"][0]["watertight"] and rep["scaffolds"][0]["mesh_vertices"] > 300
    assert res["metrics"]["chamfer_endpoints"]["higher_is_better"] is False
    assert res["method"]["config"]["fit_preset"] == "test"
    assert (root / "work" / test_split.pairs[0].id / "networks.pt").is_file()


def test_endpoint_at_t0_reproduces_the_source_fit(semmorph_run):
    runs, env, _ = semmorph_run
    from texmorph.imageio import read_rgba

    res = json.loads((runs / "semmorph3d" / "test" / "results.json").read_text())
    # endpoint_psnr averages t = 0 (the fit of A, about as good as the fit) and t = 1 (colours through Pi)
    assert res["aggregate"]["endpoint_psnr"] > 18
    frame0 = read_rgba(next((runs / "semmorph3d" / "test" / "predictions").glob("*/*/000.png")))
    assert frame0[..., 3].max() > 0.9


def test_a_second_eval_resumes_without_retraining(semmorph_run):
    runs, env, _ = semmorph_run
    r = texmorph_cli(
        "eval", "--method", "semmorph3d", "--split", "test", "--out", str(runs), "--no-progress", *SMALL, env=env
    )
    assert r.returncode == 0 and "resumed: 2 finished pair(s)" in r.stderr and "(unchanged)" in r.stdout


def test_a_fresh_out_reuses_the_cached_training_with_the_same_frames_and_its_cost(semmorph_run, tmp_path):
    """A second run into another ``--out`` (the same data folder) reads the trained pair from the shared
    cache instead of training it again: the same frames byte for byte, and ``seconds`` still counts
    the training (``reused_seconds``), so a warm run costs what a cold one did."""
    runs, env, _ = semmorph_run
    r = texmorph_cli(
        "eval", "--method", "semmorph3d", "--split", "test", "--out", str(tmp_path), "--no-progress",
        "--pairs", "plate-bowl", *SMALL, env=env,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    first = json.loads((runs / "semmorph3d" / "test" / "results.json").read_text())
    again = json.loads((tmp_path / "semmorph3d" / "test" / "results.json").read_text())
    rep0, rep = first["method_reports"]["plate-bowl"], again["method_reports"]["plate-bowl"]
    assert rep["networks_from"] == "cache" and rep["resumed_training"], rep
    assert rep["training_seconds_when_trained"] == rep0["training_seconds_when_trained"] > 0
    assert rep["reused_seconds"] == rep0["training_seconds_when_trained"]
    assert again["per_pair"]["plate-bowl"]["seconds"] > rep["reused_seconds"]
    frames0 = sorted((runs / "semmorph3d" / "test" / "predictions" / "plate-bowl").rglob("*.png"))
    frames = sorted((tmp_path / "semmorph3d" / "test" / "predictions" / "plate-bowl").rglob("*.png"))
    assert len(frames) == len(frames0) > 0
    assert all(a.read_bytes() == b.read_bytes() for a, b in zip(frames0, frames))
    # the run keeps its own copy, for init_from=<run>/work/<pair>/networks.pt
    assert (tmp_path / "semmorph3d" / "test" / "work" / "plate-bowl" / "networks.pt").is_file()


def test_conformance_and_bidirectional_endpoints(semmorph_run, texmorph_home):
    runs, env, _ = semmorph_run
    # the order check (two more trainings) is tested on the cheap methods (tests/core/test_order_independence.py)
    r = texmorph_cli(
        "test-method", "semmorph3d-bi", "--data-dir", str(texmorph_home), "--no-order-check", *SMALL, env=env
    )
    assert r.returncode == 0 and "FAIL" not in r.stdout, r.stdout + r.stderr
    r = texmorph_cli(
        "eval",
        "--method",
        "semmorph3d-bi",
        "--split",
        "test",
        "--out",
        str(runs),
        "--no-progress",
        "--pairs",
        "plate-bowl",
        *SMALL,
        env=env,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    bi = json.loads((runs / "semmorph3d-bi" / "test" / "results.json").read_text())["per_pair"]["plate-bowl"]
    one = json.loads((runs / "semmorph3d" / "test" / "results.json").read_text())["per_pair"]["plate-bowl"]
    # B's own Gaussians at t = 1: the target endpoint is the fit of B, not colours carried through Pi
    assert bi["endpoint_psnr"] > one["endpoint_psnr"] + 1.0, (bi["endpoint_psnr"], one["endpoint_psnr"])
    assert bi["ghosting"] < 0.1


def test_plus_passes_conformance(semmorph_run, texmorph_home):
    """``semmorph3d-plus`` (refinement, closest binding, Sinkhorn, detail path, stretch fade) behind the
    Method contract, with a short refinement and flow refinement."""
    _, env, _ = semmorph_run
    r = texmorph_cli(
        "test-method",
        "semmorph3d-plus",
        "--data-dir",
        str(texmorph_home),
        "--no-order-check",
        *SMALL,
        "--set",
        "refine_steps=40",
        "--set",
        "flow_refine_iterations=30",
        env=env,
    )
    assert r.returncode == 0 and "FAIL" not in r.stdout and "7/7 checks passed" in r.stdout, r.stdout + r.stderr


def test_bad_config_is_refused_with_the_choices(texmorph_home, test_split):
    r = texmorph_cli(
        "eval",
        "--method",
        "semmorph3d",
        "--split",
        "test",
        "--out",
        "/tmp/never",
        "--set",
        "mesh_extractor=marching",
        env={"TEXMORPH_HOME": str(texmorph_home)},
    )
    assert r.returncode == 2
    choices = "density, tsdf, poisson, density-parts"
    assert f"mesh_extractor must be one of {choices}, got 'marching'" in (r.stdout + r.stderr)


def test_morph_command_writes_video_frames_and_plys(semmorph_run, test_split, tmp_path):
    runs, env, _ = semmorph_run
    pair = test_split.pairs[0]
    out = tmp_path / "morph"
    r = texmorph_cli(
        "morph",
        str(pair.source.root),
        str(pair.target.root),
        "--out",
        str(out),
        "--frames",
        "8",
        "--size",
        "48",
        "--steps",
        "3",
        "--no-progress",
        *SMALL,
        env=env,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    doc = json.loads((out / "morph.json").read_text())
    assert doc["method"]["id"] == "semmorph3d" and doc["frames"] == 8
    assert len(list((out / "frames").glob("*.png"))) == 8
    assert sorted(p.name for p in (out / "geometry").glob("*.ply")) == ["000.ply", "001.ply", "002.ply"]
    assert len(list((out / "gaussians").glob("*.ply"))) == 3
    assert (out / "strip.png").is_file()
    assert (out / "morph.mp4").is_file() and (out / "morph.mp4").stat().st_size > 1000, doc["written"]["video"]


def test_neuromorph_shown_as_a_mesh(semmorph_run, test_split):
    """`neuromorph-mesh`: the morphed scaffold with vertex colours, rendered flat by pyrender at
    the evaluation cameras: opaque surfaces (no Gaussian haze), the same geometry as the
    Gaussian rendering of the same recipe."""
    import trimesh

    from texmorph.types import Camera
    from texmorph.raster import render_mesh

    try:
        render_mesh(trimesh.creation.icosphere(), Camera.look_at([3.0, 0, 0], width=8, height=8, fov_x_deg=40))
    except Exception as e:  # noqa: BLE001
        pytest.skip(f"no headless OpenGL here: {e}")
    runs, env, _ = semmorph_run
    r = texmorph_cli(
        "eval",
        "--method",
        "neuromorph-mesh",
        "--split",
        "test",
        "--out",
        str(runs),
        "--no-progress",
        "--pairs",
        "plate-bowl",
        *SMALL,
        env=env,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    res = json.loads((runs / "neuromorph-mesh" / "test" / "results.json").read_text())
    vals = res["per_pair"]["plate-bowl"]
    assert res["method"]["config"]["render"] == "mesh"
    assert vals["ghosting"] < 0.05 and vals["coverage_min"] > 0.5, vals
    assert vals["endpoint_psnr"] > 14, vals  # flat vertex colours of a 400-vertex mesh against the textured render
    assert vals["chamfer_t0"] < 0.1, vals
    from texmorph.imageio import read_rgba

    middle = f"{test_split.K // 2:03d}.png"  # t = 0.5
    frame = read_rgba(runs / "neuromorph-mesh" / "test" / "predictions" / "plate-bowl" / "ring-00" / middle)
    covered = frame[..., 3] > 0
    assert covered.sum() > 100 and (frame[..., 3][covered] > 0.99).mean() > 0.7  # solid, only the rim is partial
