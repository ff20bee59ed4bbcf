"""The optional "gaussians" output and the 3D viewer: the 3DGS PLY read without torch and checked as
input, the compact scene the page loads, `texmorph view`, and the page itself in headless Chromium
(the canvas draws the morph, and draws something else at another t)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from texmorph.cli import main
from texmorph.errors import TexmorphError
from texmorph.registry import registry
from texmorph.runner import evaluate
from texmorph.splats import compact, inspect_gaussians_ply, read_gaussians_ply
from texmorph.types import Split
from texmorph.validate import validate_predictions
from texmorph.viewer import BYTES_PER_GAUSSIAN, MAGIC, decode_header, encode_scene, scene_from_folder
from texmorph_gaussians.model import SH_C0, Gaussians
from texmorph_gaussians.ply import write_ply

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "leaderboard"))
from splat_method import SPEC as SPLAT_BALL  # noqa: E402


def _gaussians(n: int = 50, seed: int = 0) -> Gaussians:
    return Gaussians.random(n, sh_degree=1, seed=seed)


def test_ply_is_read_without_torch_as_the_engine_wrote_it(tmp_path):
    g = _gaussians()
    path = write_ply(tmp_path / "g.ply", g)
    assert inspect_gaussians_ply(path) == g.n
    c = read_gaussians_ply(path)
    np.testing.assert_allclose(c.means, g.means.numpy(), atol=1e-6)
    np.testing.assert_allclose(c.opacities, torch.sigmoid(g.logit_opacities).numpy(), atol=1e-6)
    np.testing.assert_allclose(c.scales, torch.exp(g.log_scales).numpy(), rtol=1e-5)
    np.testing.assert_allclose(c.colours, np.clip(0.5 + SH_C0 * g.sh[:, 0].numpy(), 0, 1), atol=1e-6)
    q = g.quats.numpy() / np.linalg.norm(g.quats.numpy(), axis=1, keepdims=True)
    np.testing.assert_allclose(c.quats, q, atol=1e-6)
    kept = compact(c, 10)
    assert kept.n == 10
    w = c.opacities * np.sort(c.scales, 1)[:, 2] * np.sort(c.scales, 1)[:, 1]
    assert set(np.round(kept.opacities, 9)) <= set(np.round(c.opacities[np.argsort(-w)[:10]], 9))


def test_eval_keeps_the_most_visible_gaussians_at_sh_degree_0_bit_for_bit(tmp_path):
    from texmorph.splats import reduce_gaussians_ply
    from texmorph_gaussians.ply import read_ply

    g = _gaussians(500, seed=3)
    full = write_ply(tmp_path / "full.ply", g)
    assert reduce_gaussians_ply(full, tmp_path / "view.ply", max_gaussians=120) == 120
    small = read_ply(tmp_path / "view.ply")
    assert small.sh.shape[1] == 1  # f_rest dropped: degree 0
    picked = compact(read_gaussians_ply(full), 120)
    np.testing.assert_array_equal(small.means.numpy(), picked.means.astype(np.float32))
    idx = [int(np.flatnonzero((g.means.numpy() == m).all(1))[0]) for m in small.means.numpy()]
    np.testing.assert_array_equal(small.logit_opacities.numpy(), g.logit_opacities.numpy()[idx])
    np.testing.assert_array_equal(small.sh[:, 0].numpy(), g.sh[idx, 0].numpy())
    assert reduce_gaussians_ply(full, tmp_path / "all.ply") == 500  # under the bound: all kept


def test_a_broken_or_hostile_ply_is_refused_with_what_is_wrong(tmp_path):
    path = write_ply(tmp_path / "g.ply", _gaussians())
    raw = path.read_bytes()
    (tmp_path / "short.ply").write_bytes(raw[:-7])
    with pytest.raises(TexmorphError, match="bytes, but its header says"):
        inspect_gaussians_ply(tmp_path / "short.ply")
    (tmp_path / "long.ply").write_bytes(raw + b"\0" * 64)
    with pytest.raises(TexmorphError, match="bytes, but its header says"):
        inspect_gaussians_ply(tmp_path / "long.ply")
    (tmp_path / "huge.ply").write_bytes(raw.replace(b"element vertex 50", b"element vertex 99999999999"))
    with pytest.raises(TexmorphError, match="header says"):
        inspect_gaussians_ply(tmp_path / "huge.ply")
    (tmp_path / "noopacity.ply").write_bytes(raw.replace(b"property float opacity\n", b"property float opacitx\n"))
    with pytest.raises(TexmorphError, match=r"missing properties \['opacity'\]"):
        inspect_gaussians_ply(tmp_path / "noopacity.ply")
    (tmp_path / "ascii.ply").write_bytes(raw.replace(b"binary_little_endian", b"ascii"))
    with pytest.raises(TexmorphError, match="PLY format 'ascii'"):
        inspect_gaussians_ply(tmp_path / "ascii.ply")
    (tmp_path / "text.ply").write_text("not a ply")
    with pytest.raises(TexmorphError, match="not a PLY file"):
        inspect_gaussians_ply(tmp_path / "text.ply")
    nan = _gaussians()
    nan.means[3, 1] = float("nan")
    with pytest.raises(TexmorphError, match="non-finite"):
        read_gaussians_ply(write_ply(tmp_path / "nan.ply", nan))


@pytest.fixture(scope="module")
def ball_run(tiny_split_dir, tmp_path_factory):
    """The splat-ball method evaluated on the tiny split: frames plus gaussians/<k>.ply per pair."""
    split = Split.load(tiny_split_dir)
    runs = tmp_path_factory.mktemp("ball")
    out = evaluate(SPLAT_BALL, split, runs, registry.metric_specs(["mse_ssim", "coverage"]), show_progress=False)
    assert not out.failed
    return runs / "splat-ball" / split.id, split


def test_eval_writes_the_gaussians_output_and_validation_checks_it(ball_run):
    run, split = ball_run
    pred = run / "predictions"
    pid = split.pairs[0].id
    files = sorted(p.name for p in (pred / pid / "gaussians").iterdir())
    assert files == [f"{k:03d}.ply" for k in range(split.K)]
    assert inspect_gaussians_ply(pred / pid / "gaussians" / "000.ply") == 300
    assert validate_predictions(pred, split).ok
    # a stray file, and a truncated PLY: both named in the report
    (pred / pid / "gaussians" / "notes.ply").write_bytes(b"ply\n")
    bad = pred / pid / "gaussians" / "001.ply"
    keep = bad.read_bytes()
    bad.write_bytes(keep[:-4])
    try:
        rep = validate_predictions(pred, split)
        text = "\n".join(rep.errors)
        assert "gaussians/notes.ply: unexpected file; Gaussians are gaussians/000.ply .. 004.ply" in text
        assert "gaussians/001.ply" in text and "header says" in text
    finally:
        (pred / pid / "gaussians" / "notes.ply").unlink()
        bad.write_bytes(keep)


def test_a_bundle_with_geometry_and_gaussians_fits_what_its_split_allows(ball_run, tmp_path):
    """The member bound of a bundle checked against a split counts K Gaussian files per pair too."""
    from texmorph.bundle import extract, pack, split_limits

    run, split = ball_run
    bundle = pack(run / "predictions", tmp_path / "ball.tar.gz")
    pred, _ = extract(bundle, tmp_path / "x", **split_limits(split))
    assert len(list(pred.rglob("gaussians/*.ply"))) == len(list(pred.rglob("geometry/*.ply"))) == 2 * split.K
    assert validate_predictions(pred, split).ok
    # `full` (47 pairs, 8 cameras, K = 11): a SemMorph3D bundle with every optional output fits
    from types import SimpleNamespace

    full = SimpleNamespace(
        resolution=(256, 256),
        K=11,
        pairs=[SimpleNamespace(cameras={f"c{i}": None for i in range(8)}) for _ in range(47)],
    )
    per_pair = 8 * 11 + 11 + 11 + 1 + (1 + 8 + 2)  # frames, geometry, gaussians, correspondence; folders
    assert split_limits(full)["max_members"] >= 47 * per_pair + 3


def test_the_scene_packs_every_time_within_its_quantisation(ball_run):
    run, split = ball_run
    pid = split.pairs[0].id
    scene = scene_from_folder(run / "predictions" / pid, split.times, max_gaussians=200)
    data = encode_scene(scene)
    assert data[: len(MAGIC)] == MAGIC
    h = decode_header(data)
    assert [f["t"] for f in h["frames"]] == list(split.times) and h["format"] == "texmorph-view"
    assert "the 200 most visible of up to 300" in h["notes"][0]
    body = len(MAGIC) + 4 + int.from_bytes(data[len(MAGIC) : len(MAGIC) + 4], "little")
    for k, f in enumerate(h["frames"]):
        g = f["gaussians"]
        assert g["n"] == 200
        pos = np.frombuffer(data, "<u2", g["n"] * 3, body + g["position"]["offset"]).reshape(-1, 3)
        lo, hi = np.array(h["box"][0]), np.array(h["box"][1])
        back = lo + pos / 65535 * (hi - lo)
        truth = compact(read_gaussians_ply(run / "predictions" / pid / "gaussians" / f"{k:03d}.ply"), 200).means
        assert np.abs(back - truth).max() <= (hi - lo).max() / 65535 + 1e-9
        assert sum(g[a]["bytes"] for a in ("position", "rgba", "scale", "rotation")) == 200 * BYTES_PER_GAUSSIAN
        assert f["mesh"]["faces"] == 320 and f["mesh"]["index"]["bytes"] == 320 * 12  # geometry/<k>.ply too
    assert len(data) <= body + sum(
        e["bytes"] + 3
        for f in h["frames"]
        for part in ("gaussians", "mesh")
        for e in f[part].values()
        if isinstance(e, dict)
    )


def test_view_command_writes_one_page_and_refuses_what_it_cannot_show(ball_run, tmp_path, capsys):
    run, split = ball_run
    assert main(["view", str(run), "--no-open"]) == 0
    page = run / f"viewer-{split.pairs[0].id}.html"
    text = page.read_text()
    assert "TexmorphViewer.mount" in text and "http" not in text.split("<body>")[1].split("TexmorphViewer")[0]
    assert main(["view", str(run), "--pair", "no-such-pair", "--no-open"]) == 2
    assert "pairs with 3D output: disc-square, square-disc" in capsys.readouterr().err
    assert main(["view", str(tmp_path), "--no-open"]) == 2
    assert "neither a `texmorph morph` folder" in capsys.readouterr().err


@pytest.mark.slow
def test_viewer_page_draws_the_morph_and_the_slider_changes_it(ball_run, tmp_path):
    from PIL import Image

    from texmorph_browser import Browser, artefacts_dir

    run, split = ball_run
    page = tmp_path / "view.html"
    assert main(["view", str(run), "--pair", split.pairs[0].id, "--out", str(page), "--no-open"]) == 0
    shots = {}
    with Browser(downloads=tmp_path / "dl") as b:
        pg = b.page(page.as_uri(), 1000, 800)
        pg.wait("document.getElementById('viewer').dataset.ready === 'true'")
        for k in (0, split.K - 1):
            pg.js(
                f"document.querySelector('.tmv-t').value = '{k}';"
                "document.querySelector('.tmv-t').dispatchEvent(new Event('input'))"
            )
            pg.wait(f"document.getElementById('viewer').dataset.k === '{k}'")
            pg.wait("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(() => r(true))))")
            shots[k] = pg.element_png("#viewer canvas", tmp_path / f"canvas-{k}.png")
        assert pg.js("document.querySelector('.tmv-tlabel').textContent").startswith(f"t = 1.00 ({split.K} of")
        pg.screenshot(artefacts_dir() / "viewer.png")
        # the mesh alone (geometry/<k>.ply): drawn flat, where the Gaussians were
        pg.js(
            "const m = document.querySelector('.tmv-mesh'), g = document.querySelector('.tmv-gs');"
            "m.checked = true; m.dispatchEvent(new Event('change')); g.checked = false;"
            "g.dispatchEvent(new Event('change'))"
        )
        pg.wait("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(() => r(true))))")
        assert "mesh of 320 triangles" in pg.js("document.querySelector('.tmv-info').textContent")
        shots["mesh"] = pg.element_png("#viewer canvas", tmp_path / "canvas-mesh.png")
        assert not b.console, b.console
    imgs = {k: np.asarray(Image.open(p).convert("RGB"), dtype=np.float64) / 255 for k, p in shots.items()}
    mesh = imgs.pop("mesh")
    for k, img in imgs.items():
        drawn = (np.abs(img - 1.0).max(-1) > 0.1).mean()  # the background is white
        assert 0.01 < drawn < 0.6, (k, drawn)
    m_drawn, g_drawn = np.abs(mesh - 1.0).max(-1) > 0.1, np.abs(imgs[split.K - 1] - 1.0).max(-1) > 0.1
    assert m_drawn.mean() > 0.003 and (m_drawn & g_drawn).sum() > 0.5 * m_drawn.sum()
    a, b_ = imgs[0], imgs[split.K - 1]
    assert np.abs(a - b_).max(-1).mean() > 0.01  # a ball at t = 0, a flat disc in another colour at t = 1
    # the ball's colour is A's, the disc's B's: the mean drawn colour follows them
    assert np.linalg.norm(a[(np.abs(a - 1).max(-1) > 0.1)].mean(0) - b_[(np.abs(b_ - 1).max(-1) > 0.1)].mean(0)) > 0.1


def test_morph_writes_the_viewer_beside_its_video(tiny_split_dir, tmp_path):
    from texmorph.morph import run_morph
    from texmorph.viewer import STATIC_DIR

    split = Split.load(tiny_split_dir)
    pair = split.pairs[0]
    out = tmp_path / "morph"
    doc = run_morph(
        SPLAT_BALL,
        SPLAT_BALL.make_config(),
        pair.source,
        pair.target,
        out,
        frames=4,
        size=24,
        steps=3,
        show_progress=False,
        inputs_desc={"source": "disc", "target": "square"},
    )
    assert doc["written"]["viewer"] == "viewer.html" and doc["written"]["gaussians"] == "gaussians/000..002.ply"
    page = (out / "viewer.html").read_text()
    assert "<title>disc → square (Splat ball) - texmorph view</title>" in page
    assert (STATIC_DIR / "viewer.js").read_text().split("\n", 3)[2] in page  # the renderer is inlined: one file
    import base64
    import re

    h = decode_header(base64.b64decode(re.search(r'mount\(document.getElementById\("viewer"\), "([^"]+)"', page)[1]))
    assert [f["t"] for f in h["frames"]] == [0.0, 0.5, 1.0]
    assert all("gaussians" in f and "mesh" in f for f in h["frames"])
    # `texmorph view` reads the same folder
    assert main(["view", str(out), "--out", str(tmp_path / "again.html"), "--no-open"]) == 0
