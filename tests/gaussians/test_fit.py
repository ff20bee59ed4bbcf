"""Fitting: the loss goes down, seeds are deterministic, the cap holds, resume, cache, CLI."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from texmorph.errors import TexmorphError
from texmorph.types import Capture
from texmorph_gaussians import Gaussians, read_ply
from texmorph_gaussians.fitting import (
    FIT_STAGES,
    PRESETS,
    DensifyConfig,
    FitConfig,
    InitConfig,
    OptimConfig,
    cache_path,
    evaluate,
    fit,
    fit_and_evaluate,
    fit_cached,
    hull_points,
    prepare_views,
    scaled,
    split_views,
)

from .helpers import mask_coverage, top_centre, tray_views, write_tiny_capture

TINY = FitConfig(
    name="tiny",
    resolution=32,
    iterations=40,
    sh_degree=1,
    sh_increase_every=20,
    checkpoint_every=10,
    max_scale=0.1,
    init=InitConfig(points=300, hull_grid=32),
    optim=OptimConfig(lr_means=3e-3, lr_means_final=1e-4),
    densify=DensifyConfig(densify_from=10, densify_until=35, densify_every=10, max_gaussians=600),
)


@pytest.fixture(scope="module")
def capture(tmp_path_factory) -> Capture:
    return Capture.load(write_tiny_capture(tmp_path_factory.mktemp("cap") / "object"))


def _same(a: Gaussians, b: Gaussians) -> bool:
    return a.n == b.n and all(torch.equal(x, y) for x, y in zip(a.tensors(), b.tensors()))


def test_presets_are_frozen_and_sane():
    assert set(PRESETS) == {"test", "default", "quality"}
    with pytest.raises(dataclasses.FrozenInstanceError):
        PRESETS["default"].iterations = 1  # type: ignore[misc]
    assert PRESETS["test"].resolution == 64 and PRESETS["default"].resolution == 128
    with pytest.raises(TexmorphError, match="InitConfig.kind must be 'hull' or 'random', got 'sphere'"):
        InitConfig(kind="sphere")
    with pytest.raises(TexmorphError, match="FitConfig.init must be a InitConfig, got 'hull'"):
        FitConfig(init="hull")  # type: ignore[arg-type]
    with pytest.raises(TexmorphError, match="max_gaussians must be >= 1, got 0"):
        DensifyConfig(max_gaussians=0)
    # the composed config's JSON (what the cache records) nests the parts
    doc = PRESETS["test"].to_json()
    assert (
        doc["init"]["points"] == 2000 and doc["densify"]["max_gaussians"] == 6000 and doc["optim"]["lr_means"] == 3e-3
    )
    assert all(c.rasterize_mode == "antialiased" for c in PRESETS.values())
    with pytest.raises(TexmorphError, match="rasterize_mode must be one of classic, antialiased, got 'mip'"):
        FitConfig(rasterize_mode="mip")


#: config_hash of each preset, as cached fits were keyed when it was pinned: a change of every
#: pin orphans every cached fit (a change of the fitting code's results must come with a
#: FIT_VERSION bump and new pins); a preset's new values change its own pin only
PINNED_PRESET_HASHES = {
    "test": "86a3c94e8c43a0a59648d37cad730e5139ef00ad4385d880daf1ba2213742f69",
    "default": "fe02b235bd75ebb17e823db42e12e82df1ef7c45a6f268d10e911f149e4778be",
    "quality": "aa26901c4c685f33bfa0f55863572a29dbc69f4bfac3120539d2d176f65e24f8",
}


def test_preset_hashes_are_pinned():
    from texmorph_gaussians.fitting import FIT_VERSION, config_hash

    assert FIT_VERSION == "9"
    assert {name: config_hash(cfg) for name, cfg in PRESETS.items()} == PINNED_PRESET_HASHES
    # checkpoint_every does not change a fit, so it is not part of the key
    assert config_hash(dataclasses.replace(PRESETS["test"], checkpoint_every=7)) == PINNED_PRESET_HASHES["test"]


def test_scaled_moves_the_whole_schedule_with_the_step_count():
    base = FitConfig(iterations=2000, coarse_steps=400, densify=DensifyConfig(opacity_reset_every=500))
    half = scaled(base, 1000)
    assert (half.iterations, half.coarse_steps, half.sh_increase_every) == (1000, 200, 300)
    d = half.densify
    assert (d.densify_from, d.densify_until, d.densify_every, d.opacity_reset_every) == (150, 700, 50, 250)
    # everything else (thresholds, cap, learning rates, init) is the preset's
    assert (d.grad_threshold, d.max_gaussians, half.optim, half.init) == (
        base.densify.grad_threshold,
        base.densify.max_gaussians,
        base.optim,
        base.init,
    )
    assert scaled(base, base.iterations) == base
    # an interval that is off stays off; one that would round to 0 steps becomes 1
    tiny = scaled(dataclasses.replace(base, densify=dataclasses.replace(base.densify, opacity_reset_every=0)), 5)
    assert tiny.densify.opacity_reset_every == 0 and tiny.densify.densify_every == 1 and tiny.sh_increase_every == 2
    with pytest.raises(TexmorphError, match="scaled: iterations must be >= 1, got 0"):
        scaled(base, 0)


def test_hull_points_lie_on_the_object(capture):
    cams, imgs = prepare_views(list(capture.cameras), capture.load_images(), 32)
    pts, cols = hull_points(cams, imgs, 500, 32, torch.Generator().manual_seed(0))
    assert pts.shape == (500, 3) and cols.shape == (500, 3)
    assert np.linalg.norm(pts, axis=1).max() < 1.05
    for cam, img in zip(cams, imgs):  # every point projects onto the (dilated) mask
        uv = cam.project(pts)
        j, i = np.clip(uv[:, 0].astype(int), 0, 31), np.clip(uv[:, 1].astype(int), 0, 31)
        from scipy.ndimage import maximum_filter

        assert (maximum_filter(img[..., 3], size=5)[i, j] > 0.3).mean() > 0.97


def test_hull_volume_draws_points_inside(capture):
    cams, imgs = prepare_views(list(capture.cameras), capture.load_images(), 32)
    surf, _ = hull_points(cams, imgs, 2000, 32, torch.Generator().manual_seed(0))
    vol, cols = hull_points(cams, imgs, 2000, 32, torch.Generator().manual_seed(0), volume=1.0)
    assert vol.shape == (2000, 3) and np.isfinite(cols).all()
    # the tiny object is a blob: points drawn inside lie nearer its centre than surface points
    c = surf.mean(0)
    assert np.linalg.norm(vol - c, axis=1).mean() < 0.9 * np.linalg.norm(surf - c, axis=1).mean()


def test_fit_reduces_the_loss_and_is_deterministic(capture):
    cams, imgs = prepare_views(list(capture.cameras), capture.load_images(), 32)
    before = evaluate(fit(capture, dataclasses.replace(TINY, iterations=0), progress=False), cams, imgs)
    losses: list[float] = []
    a = fit(capture, TINY, progress=False, callback=lambda step, s: losses.append(s["loss"]))
    after = evaluate(a, cams, imgs)
    assert after.psnr > before.psnr + 3.0, (before.psnr, after.psnr)
    assert np.mean(losses[-10:]) < 0.85 * np.mean(losses[:10])
    times: dict[str, float] = {}
    b = fit(capture, TINY, progress=False, stage_seconds=times)
    assert _same(a, b), "same seed, different result (or timing the stages changed it)"
    assert tuple(times) == FIT_STAGES and all(v >= 0 for v in times.values()) and times["training"] > 0
    c = fit(capture, dataclasses.replace(TINY, seed=1), progress=False)
    assert not _same(a, c)


def test_a_fit_reports_its_stages_and_steps(capture, tmp_path):
    told: list[tuple[int, int, str]] = []
    steps: list[tuple[int, float, int]] = []
    g = fit(
        capture,
        TINY,
        progress=lambda done, total, msg: told.append((done, total, msg)),
        callback=lambda step, s: steps.append((step, s["psnr"], s["n"])),
    )
    assert [s for s, _, _ in steps] == list(range(1, TINY.iterations + 1))  # the callback gets every step
    assert all(np.isfinite(p) and p > 0 and n > 0 for _, p, n in steps)
    msgs = [m for _, _, m in told]
    # the initialisation's stages, in order, then the steps with their PSNR and count
    first = {
        stage: next(i for i, m in enumerate(msgs) if m.startswith(stage))
        for stage in ("visual hull", "stereo, 128 planes: view 1/8", "photo carving, pass 1", "step 1/40")
    }
    assert list(first.values()) == sorted(first.values()), msgs[:12]
    assert sum(m.startswith("stereo, 128 planes: view ") for m in msgs) == 8
    last = told[-1]
    assert last[:2] == (40, 40) and last[2].startswith("step 40/40, PSNR ") and last[2].endswith(f", {g.n} Gaussians")
    assert [d for d, _, m in told if m.startswith("step ")] == list(range(1, 41))  # every 40/200-th step: all
    # through the cache: a fit, then a hit that says so
    told.clear()
    fit_cached(capture, TINY, cache_dir=tmp_path, progress=lambda d, n, m: told.append((d, n, m)))
    assert told[-1][2].startswith("step 40/40")
    told.clear()
    fit_cached(capture, TINY, cache_dir=tmp_path, progress=lambda d, n, m: told.append((d, n, m)))
    assert [m for _, _, m in told] == [f"reading the cached fit {cache_path(capture, TINY, tmp_path).name}"]


def test_coarse_steps_train_at_half_the_resolution_first(capture, monkeypatch):
    import texmorph_gaussians.fitting.train as F

    widths: list[int] = []
    orig = F.render

    def spy(g, cam, **kw):
        widths.append(cam.width)
        return orig(g, cam, **kw)

    monkeypatch.setattr(F, "render", spy)
    g = fit(capture, dataclasses.replace(TINY, iterations=12, coarse_steps=5), progress=False)
    assert widths == [16] * 5 + [32] * 7 and g.n > 0
    with pytest.raises(TexmorphError, match="coarse_steps must be >= 0"):
        dataclasses.replace(TINY, coarse_steps=-1)


def test_random_init_also_fits(capture):
    cfg = dataclasses.replace(TINY, init=dataclasses.replace(TINY.init, kind="random"), iterations=30)
    losses: list[float] = []
    fit(capture, cfg, progress=False, callback=lambda step, s: losses.append(s["loss"]))
    assert np.mean(losses[-8:]) < np.mean(losses[:8])


def test_densification_respects_the_cap(capture):
    cap = 380
    cfg = dataclasses.replace(
        TINY,
        iterations=36,
        densify=dataclasses.replace(TINY.densify, grad_threshold=1e-12, max_gaussians=cap, prune_opacity=0.0),
    )
    counts: list[int] = []
    events: list[dict] = []

    def cb(step, s):
        counts.append(s["n"])
        if "cloned" in s:
            events.append(s)

    g = fit(capture, cfg, progress=False, callback=cb)
    assert events and events[0]["cloned"] + events[0]["split"] > 0  # it did densify
    assert max(counts) <= cap and g.n <= cap
    assert max(counts) == cap  # and filled the budget


def test_resume_from_checkpoint_gives_the_same_result(capture, tmp_path):
    full = fit(capture, TINY, progress=False, checkpoint_dir=tmp_path / "a")

    class Stop(Exception):
        pass

    def stop_at_25(step, s):
        if step == 25:
            raise Stop

    with pytest.raises(Stop):
        fit(capture, TINY, progress=False, checkpoint_dir=tmp_path / "b", callback=stop_at_25)
    assert (tmp_path / "b" / "checkpoint.pt").is_file()
    steps: list[int] = []
    resumed = fit(
        capture, TINY, progress=False, checkpoint_dir=tmp_path / "b", callback=lambda step, s: steps.append(step)
    )
    assert steps[0] == 21  # restarted after the checkpoint of step 20
    assert _same(full, resumed)
    # a checkpoint of another config is ignored, not resumed
    other = dataclasses.replace(TINY, seed=5, iterations=12)
    steps.clear()
    fit(capture, other, progress=False, checkpoint_dir=tmp_path / "b", callback=lambda step, s: steps.append(step))
    assert steps[0] == 1


def test_fit_cache(capture, tmp_path):
    cfg = dataclasses.replace(TINY, iterations=12)
    g1 = fit_cached(capture, cfg, cache_dir=tmp_path, progress=False)
    ply = cache_path(capture, cfg, tmp_path)
    assert ply.is_file() and json.loads(ply.with_suffix(".json").read_text())["n_gaussians"] == g1.n
    assert not ply.with_suffix(".checkpoint").exists()
    called: list[int] = []
    import texmorph_gaussians.fitting.train as F

    orig = F.fit
    try:
        F.fit = lambda *a, **k: called.append(1)  # type: ignore[assignment]
        g2 = fit_cached(capture, cfg, cache_dir=tmp_path, progress=False)
    finally:
        F.fit = orig
    assert not called and _same(g1, g2)
    assert cache_path(capture, dataclasses.replace(cfg, seed=3), tmp_path) != ply


def test_fit_endpoints_fits_both_objects_once_through_the_cache(capture, tmp_path, monkeypatch):
    # the prologue of morphflow and semmorph3d: A's and B's fits, each message labelled with its side;
    # a pair whose two objects are one capture fits it once, and the cache folder is the caller's alone
    from texmorph_gaussians.fitting import fit_endpoints

    monkeypatch.setenv("TEXMORPH_HOME", str(tmp_path / "home"))
    cfg = dataclasses.replace(TINY, iterations=8)
    told: list[str] = []
    ends = fit_endpoints(capture, capture, cfg, tmp_path / "cache", lambda d, n, m: told.append(m))
    stem = cache_path(capture, cfg, tmp_path / "cache").stem
    assert ends.ids == (stem, stem) and _same(*ends.gaussians) and all(s >= 0 for s in ends.seconds)
    assert _same(ends.gaussians[0], read_ply(tmp_path / "cache" / f"{stem}.ply"))
    assert told[0] == "fit_a: Gaussian fit (tiny, cached per object)" and told[-1].startswith(
        "fit_b: reading the cached"
    )
    assert any(m.startswith("fit_a: step 8/8") for m in told) and not any(m.startswith("fit_b: step") for m in told)
    assert not (tmp_path / "home").exists()  # the engine looked up no data folder


def test_the_engines_errors_are_the_cores_bad_input(capture, tmp_path, capsys):
    # a GaussianError is a TexmorphError: `texmorph fit` exits 2 with one line, and so does the core's
    # CLI for it, without knowing the engine
    import texmorph.cli
    from texmorph_gaussians import GaussianError

    assert issubclass(GaussianError, TexmorphError)
    with pytest.raises(GaussianError, match="SH degree must be 0, 1, 2 or 3, got 4"):
        FitConfig(sh_degree=4)
    rc = texmorph.cli.main(["fit", str(capture.root), "--out", str(tmp_path / "g.ply"), "--iterations", "-1"])
    err = capsys.readouterr().err
    assert rc == 2 and err.strip() == "texmorph fit: error: --iterations must be >= 0, got -1", err


def test_stage_seconds_in_the_cache_record_and_the_report(capture, tmp_path):
    cfg = dataclasses.replace(TINY, iterations=12)
    rep = fit_and_evaluate(capture, cfg, progress=False, cache_dir=tmp_path)
    stages = (*FIT_STAGES, "cache_write", "evaluation")
    assert tuple(rep.stage_seconds) == stages and all(v >= 0 for v in rep.stage_seconds.values())
    assert rep.stage_seconds["visual_hull"] > 0 and rep.stage_seconds["training"] > 0
    ply = cache_path(capture, dataclasses.replace(cfg, holdout_every=8), tmp_path)
    meta = json.loads(ply.with_suffix(".json").read_text())
    assert tuple(meta["stage_seconds"]) == (*FIT_STAGES, "cache_write")
    assert meta["stage_seconds"] == {k: round(v, 3) for k, v in rep.stage_seconds.items() if k != "evaluation"}
    assert sum(meta["stage_seconds"][k] for k in FIT_STAGES) <= meta["seconds"] + 0.01  # the fit's parts (rounded)
    assert [p.name for p in tmp_path.iterdir() if ".partial" in p.name] == []
    again = fit_and_evaluate(capture, cfg, progress=False, cache_dir=tmp_path)  # a hit: read, score
    assert tuple(again.stage_seconds) == ("cache_read", "evaluation") and again.seconds == 0
    assert _same(rep.gaussians, again.gaussians)


def test_heldout_evaluation_never_trains_on_eval_views(capture):
    train, held = split_views(8, 8)
    assert held == [0] and 0 not in train
    seen: list[int] = []
    cfg = dataclasses.replace(TINY, iterations=8, holdout_every=4)
    import texmorph_gaussians.fitting.train as F

    orig = F.render

    def spy(g, cam, **kw):
        seen.append(cam.c2w.tobytes())
        return orig(g, cam, **kw)

    F.render = spy
    try:
        rep = fit_and_evaluate(capture, cfg, progress=False)
    finally:
        F.render = orig
    held_poses = {capture.cameras[i].c2w.tobytes() for i in (0, 4)}
    assert rep.n_eval == 2 and rep.n_train == 6
    assert not held_poses & set(seen[:8])  # the 8 training steps used no held-out view
    assert np.isfinite(rep.eval.psnr) and 0 < rep.eval.ssim <= 1


@pytest.mark.slow
def test_cli_fit_writes_ply_picture_and_reports(capture, tmp_path, capsys):
    from texmorph_gaussians.cli import fit_command

    out, pic = tmp_path / "splat.ply", tmp_path / "views.png"
    rc = fit_command(
        [
            str(capture.root),
            "--out",
            str(out),
            "--preset",
            "test",
            "--iterations",
            "30",
            "--cache-dir",
            str(tmp_path / "cache"),
            "--views-out",
            str(pic),
            "--no-progress",
        ]
    )
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "held-out PSNR" in text and "SSIM" in text
    assert read_ply(out).n > 0
    from texmorph_gaussians.ply import ply_comments

    assert "rasterize_mode antialiased" in ply_comments(out)  # how to render it
    cached = list((tmp_path / "cache").rglob("*.ply"))
    assert len(cached) == 1 and "rasterize_mode antialiased" in ply_comments(cached[0])
    from texmorph.imageio import read_rgba

    assert read_rgba(pic).shape[1] == 2 * 32 + 2
    rc = fit_command([str(tmp_path / "nothing"), "--out", str(out)])
    assert rc == 2
    with pytest.raises(SystemExit):
        fit_command(["--help"])


def test_photo_carving_opens_a_concavity_and_keeps_the_silhouettes():
    from texmorph_gaussians.fitting.init import photo_carve, visual_hull

    cams, imgs, _ = tray_views()
    grid = 40
    P, hull = visual_hull(cams, imgs, grid)
    carved = photo_carve(cams, imgs, P, hull, grid, tau=0.08)
    assert carved.sum() < hull.sum() and not (carved & ~hull).any()

    # the hull closes the tray with a lid near the rim (z = 0.25); carving goes down to the floor
    assert top_centre(P, hull, grid) > 0.1, top_centre(P, hull, grid)
    assert top_centre(P, carved, grid) < -0.15, top_centre(P, carved, grid)
    # every mask pixel is still covered by a surface voxel (in 2x2 cells, as the carver counts)
    for cam, img in zip(cams, imgs):
        assert mask_coverage(P, carved, grid, cam, img) > 0.99
