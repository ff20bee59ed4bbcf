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
        a = trimesh.load(pair.source.mesh_path, process=False)
        b = trimesh.load(pair.target.mesh_path, process=False)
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
    r = texmorph_cli("eval", "--method", "mesh-sequence", "--split", "test", "--out", str(runs), "--no-progress",
                     "--set", f"root={meshes}", "--set", "inputs_used=source_mesh,target_mesh", env=env)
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
    r = texmorph_cli("test-method", "mesh-sequence", "--data-dir", str(texmorph_home), "--set", f"root={meshes}",
                     env=env)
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
    r = texmorph_cli("eval", "--method", "mesh-sequence", "--split", "test", "--out", str(tmp_path / "runs"),
                     "--no-progress", "--set", f"root={meshes}", env=env)
    assert r.returncode == 1  # the pairs fail, texmorph does not crash
    res = json.loads((tmp_path / "runs" / "mesh-sequence" / "test" / "results.json").read_text())
    errors = {p: v.get("error", "") for p, v in res["per_pair"].items()}
    assert "lacks the mesh of frame(s) 004" in errors[pair.id] and "000.ply" in errors[pair.id]
    other = test_split.pairs[1].id
    assert f"no folder {meshes / other}" in errors[other] and pair.id in errors[other]
    r = texmorph_cli("eval", "--method", "mesh-sequence", "--split", "test", "--out", str(tmp_path / "runs2"),
                     "--no-progress", "--set", f"root={meshes}", "--set", "inputs_used=gt_depth", env=env)
    assert r.returncode == 2 and "inputs_used must name inputs from" in r.stdout + r.stderr
    assert not (tmp_path / "runs2" / "mesh-sequence").exists() or not any(
        (tmp_path / "runs2" / "mesh-sequence").rglob("*.png"))
