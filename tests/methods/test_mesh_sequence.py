"""The mesh-sequence adapter: a folder of per-t meshes from outside texmorph, rendered at the
evaluation cameras and scored; declared inputs reach the tables; bad folders are refused
with what was expected and what is there."""

from __future__ import annotations

import json

import pytest
import trimesh

from texmorph_testing import texmorph_cli


def _write_sequence(split, root, suffix=".glb", skip=None):
    """The ground-truth meshes as a mesh 'morph': A for t < 0.5, B from t = 0.5 on (a cut)."""
    for pair in split.pairs:
        a = trimesh.load(pair.source_truth.mesh_path, process=False)
        b = trimesh.load(pair.target_truth.mesh_path, process=False)
        for k, t in enumerate(split.times):
            if (pair.id, k) == skip:
                continue
            (root / pair.id).mkdir(parents=True, exist_ok=True)
            (a if t < 0.5 else b).export(root / pair.id / f"{k:03d}{suffix}")
    return root


@pytest.mark.slow
def test_a_folder_of_textured_meshes_is_rendered_scored_and_marked(test_split, texmorph_home, tmp_path):
    try:
        from texmorph.raster import render_mesh
        from texmorph.types import Camera

        render_mesh(trimesh.creation.icosphere(), Camera.look_at([3.0, 0, 0], width=8, height=8, fov_x_deg=40))
    except Exception as e:  # noqa: BLE001
        pytest.skip(f"no headless OpenGL here: {e}")
    meshes = _write_sequence(test_split, tmp_path / "meshes")
    env = {"TEXMORPH_HOME": str(texmorph_home)}
    runs = tmp_path / "runs"
    r = texmorph_cli(
        "eval",
        "--method",
        "mesh-sequence",
        "--split",
        "test",
        "--out",
        str(runs),
        "--no-progress",
        "--set",
        f"root={meshes}",
        "--set",
        "inputs_used=source_mesh,target_mesh",
        env=env,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    res = json.loads((runs / "mesh-sequence" / "test" / "results.json").read_text())
    assert not res["pairs_failed"]
    assert res["method"]["inputs"] == ["source_mesh", "target_mesh"]
    for pid, v in res["per_pair"].items():
        # the ground-truth shape at the ground-truth cameras: the silhouettes agree, the colours are flat
        # (the split's renders are lit)
        assert v["endpoint_psnr"] > 14, (pid, v)
        assert v["coverage_min"] > 0.8 and v["ghosting"] < 0.05, (pid, v)
    from texmorph_leaderboard import table

    assert "Mesh sequence †" in table([res], "markdown")
    # the conformance checklist works on it too (a time between frames shows the nearest frame)
    r = texmorph_cli(
        "test-method", "mesh-sequence", "--data-dir", str(texmorph_home), "--set", f"root={meshes}", env=env
    )
    assert r.returncode == 0 and "FAIL" not in r.stdout, r.stdout + r.stderr


def test_missing_frames_and_folders_are_named(test_split, texmorph_home, tmp_path):
    meshes = tmp_path / "meshes"
    pair = test_split.pairs[0]
    a = trimesh.creation.icosphere(radius=0.3)
    (meshes / pair.id).mkdir(parents=True)
    for k in range(test_split.K):
        if k != 4:
            a.export(meshes / pair.id / f"{k:03d}.ply")
    env = {"TEXMORPH_HOME": str(texmorph_home)}
    r = texmorph_cli(
        "eval",
        "--method",
        "mesh-sequence",
        "--split",
        "test",
        "--out",
        str(tmp_path / "runs"),
        "--no-progress",
        "--set",
        f"root={meshes}",
        env=env,
    )
    assert r.returncode == 1  # the pairs fail, texmorph does not crash
    res = json.loads((tmp_path / "runs" / "mesh-sequence" / "test" / "results.json").read_text())
    errors = {p: v.get("error", "") for p, v in res["per_pair"].items()}
    assert "lacks the mesh of frame(s) 004" in errors[pair.id] and "000.ply" in errors[pair.id]
    other = test_split.pairs[1].id
    assert f"no folder {meshes / other}" in errors[other] and pair.id in errors[other]
    r = texmorph_cli(
        "eval",
        "--method",
        "mesh-sequence",
        "--split",
        "test",
        "--out",
        str(tmp_path / "runs2"),
        "--no-progress",
        "--set",
        f"root={meshes}",
        "--set",
        "inputs_used=gt_depth",
        env=env,
    )
    assert r.returncode == 2 and "inputs_used must name inputs from" in r.stdout + r.stderr
    assert not (tmp_path / "runs2" / "mesh-sequence").exists() or not any(
        (tmp_path / "runs2" / "mesh-sequence").rglob("*.png")
    )


@pytest.mark.slow
def test_meshes_in_a_frame_of_their_own_are_placed_from_the_input_views(test_split, tmp_path):
    """align=views: the ground-truth meshes, moved into a 'generative model's frame' (y up:
    turned 90 degrees about X, then 20 degrees about the new up, scaled by 0.6, shifted), are
    put back from the input views' silhouettes alone: the rendered endpoints cover the
    ground-truth silhouettes as the unmoved meshes do, and the recovered similarity undoes
    the move."""
    import numpy as np
    from scipy.spatial.transform import Rotation

    from texmorph.imageio import read_rgba
    from texmorph.method import MethodInputs
    from texmorph.registry import registry

    try:
        from texmorph.raster import render_mesh
        from texmorph.types import Camera

        render_mesh(trimesh.creation.icosphere(), Camera.look_at([3.0, 0, 0], width=8, height=8, fov_x_deg=40))
    except Exception as e:  # noqa: BLE001
        pytest.skip(f"no headless OpenGL here: {e}")
    move = np.eye(4)
    move[:3, :3] = (
        0.6 * (Rotation.from_euler("y", 20, degrees=True) * Rotation.from_euler("x", 90, degrees=True)).as_matrix()
    )
    move[:3, 3] = [0.1, -0.2, 0.05]
    root = tmp_path / "own-frame"
    for pair in test_split.pairs:
        for k, t in enumerate(test_split.times):
            m = trimesh.load((pair.source_truth if t < 0.5 else pair.target_truth).mesh_path, process=False)
            m.apply_transform(move)
            (root / pair.id).mkdir(parents=True, exist_ok=True)
            m.export(root / pair.id / f"{k:03d}.glb")
    spec = registry.method("mesh-sequence")
    for aligned in (False, True):
        impl = spec.build(spec.make_config({"root": str(root), "align": "views" if aligned else "none"}))
        for pair in test_split.pairs:
            inputs = MethodInputs.for_pair(
                spec, pair, test_split.resolution, test_split.background, test_split.times, stage=tmp_path / "inputs"
            )
            impl.prepare(inputs, tmp_path, lambda *a: None)
            ious = []
            for cid, cam in pair.cameras.items():
                for t, gt in ((0.0, pair.gt_source[cid]), (1.0, pair.gt_target[cid])):
                    a, b = impl.render(cam, t)[..., 3] >= 0.5, read_rgba(gt)[..., 3] >= 0.5
                    ious.append((a & b).sum() / max((a | b).sum(), 1))
            if aligned:
                assert min(ious) > 0.85, (pair.id, np.round(ious, 3))
                rep = impl.summary()["alignment"]
                # 3000 samples cannot fill every pixel: 1 is out of reach
                assert rep["source"]["silhouette_fscore"] > 0.75, rep
                # recovered o move has unit scale; its rotation is the identity only up to the object's
                # symmetries (silhouettes cannot tell a plate from the plate upside down)
                undo = np.asarray(rep["source"]["matrix"]) @ move
                assert abs(np.cbrt(np.linalg.det(undo[:3, :3])) - 1) < 0.1, undo
            else:
                assert np.mean(ious) < 0.5, (pair.id, np.round(ious, 3))  # as written, the meshes miss


@pytest.mark.slow
def test_a_mesh_deformed_with_one_connectivity_is_scored_over_t(test_split, texmorph_home, tmp_path):
    """A's ground-truth mesh scaled by 1 + t/2 about the origin at each t: its geometry files keep A's faces,
    so the deformation metrics apply, with the values a uniform scaling has by hand: ARAP (s - 1)^2 at each t,
    mean over t = .25 .. 1 of (t/2)^2 = 0.1171875; every edge stretched by s, the 95th percentile over the
    four steps the last one's 1.5; no flip, no pair more than doubled. The cut of the slow test above
    (A's mesh, then B's) has no value over t."""
    import numpy as np

    try:
        from texmorph.raster import render_mesh
        from texmorph.types import Camera

        render_mesh(trimesh.creation.icosphere(), Camera.look_at([3.0, 0, 0], width=8, height=8, fov_x_deg=40))
    except Exception as e:  # noqa: BLE001
        pytest.skip(f"no headless OpenGL here: {e}")
    root = tmp_path / "meshes"
    for pair in test_split.pairs:
        (root / pair.id).mkdir(parents=True)
        for k, t in enumerate(test_split.times):
            m = trimesh.load(pair.source_truth.mesh_path, force="mesh", process=False)
            trimesh.Trimesh(np.asarray(m.vertices) * (1 + 0.5 * t), m.faces, process=False).export(
                root / pair.id / f"{k:03d}.ply"
            )
    runs = tmp_path / "runs"
    r = texmorph_cli(
        "eval",
        "--method",
        "mesh-sequence",
        "--split",
        "test",
        "--out",
        str(runs),
        "--no-progress",
        "--set",
        f"root={root}",
        "--metrics",
        "arap_energy,edge_stretch_p95,flip_rate,tear_rate,chamfer_t0",
        env={"TEXMORPH_HOME": str(texmorph_home)},
    )
    assert r.returncode == 0, r.stdout + r.stderr
    res = json.loads((runs / "mesh-sequence" / "test" / "results.json").read_text())
    for pid, v in res["per_pair"].items():
        assert v["arap_energy"] == pytest.approx(0.1171875, rel=1e-5), (pid, v)
        assert v["edge_stretch_p95"] == pytest.approx(1.5, rel=1e-5), (pid, v)
        assert v["flip_rate"] == 0.0 and v["tear_rate"] == 0.0, (pid, v)
        assert v["chamfer_t0"] < 1e-3, (pid, v)  # A's own mesh at t = 0
    geo = runs / "mesh-sequence" / "test" / "predictions" / test_split.pairs[0].id / "geometry"
    assert sorted(p.name for p in geo.iterdir()) == [f"{k:03d}.ply" for k in range(test_split.K)]
