"""Phone captures on real photos: COLMAP loading, the axe reconstruction, normalisation, masks.

Real material: ``../shared/assets/micropasts_socketed_axe`` (48 photos, masks, reference
poses as a COLMAP text model; CC BY 4.0, MicroPasts). Tests that need it skip when the
folder is absent. The reconstruction runs once per module (about 2-4 minutes on 2 cores).
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from texmorph.errors import TexmorphError
from texmorph.types import Capture

ASSETS = Path(__file__).resolve().parents[2].parent / "shared" / "assets"
AXE = ASSETS / "micropasts_socketed_axe"
REFERENCE = AXE / "sparse_photoscan" / "0"

needs_axe = pytest.mark.skipif(
    not (AXE / "images").is_dir() or not REFERENCE.is_dir(),
    reason=f"real test material not found: {AXE} (../shared/assets is absent)",
)


def umeyama(src: np.ndarray, dst: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Least-squares similarity dst ~ s R src + t (Umeyama 1991); ``src``, ``dst`` [N, 3]."""
    mu_s, mu_d = src.mean(0), dst.mean(0)
    xs, xd = src - mu_s, dst - mu_d
    U, D, Vt = np.linalg.svd(xd.T @ xs / len(src))
    S = np.eye(3)
    if np.linalg.det(U) * np.linalg.det(Vt) < 0:
        S[2, 2] = -1
    R = U @ S @ Vt
    s = float(np.trace(np.diag(D) @ S) / ((xs**2).sum() / len(src)))
    return s, R, mu_d - s * R @ mu_s


def _read_reference_text():
    """cameras/images/points3D.txt parsed by hand (independent of pycolmap)."""
    cams = {}
    for line in (REFERENCE / "cameras.txt").read_text().splitlines():
        if line and not line.startswith("#"):
            p = line.split()
            cams[int(p[0])] = (p[1], int(p[2]), int(p[3]), np.array(p[4:], float))
    images, lines = {}, [ln for ln in (REFERENCE / "images.txt").read_text().splitlines() if not ln.startswith("#")]
    for head, pts in zip(lines[0::2], lines[1::2]):
        h = head.split()
        xy = np.array(pts.split(), float).reshape(-1, 3)
        images[int(h[0])] = {
            "q": np.array(h[1:5], float),
            "t": np.array(h[5:8], float),
            "camera": int(h[8]),
            "name": h[9],
            "points2D": xy,
        }
    points = {}
    for line in (REFERENCE / "points3D.txt").read_text().splitlines():
        if line and not line.startswith("#"):
            p = line.split()
            track = np.array(p[8:], int).reshape(-1, 2)
            points[int(p[0])] = (np.array(p[1:4], float), track)
    return cams, images, points


@pytest.fixture(scope="module")
def reference():
    if not REFERENCE.is_dir():
        pytest.skip(f"real test material not found: {REFERENCE}")
    from texmorph_datasets.phone import load_colmap_model

    return load_colmap_model(REFERENCE, AXE / "images")


def _centres_by_name(rec) -> dict[str, np.ndarray]:
    return {v.name: v.centre for v in rec.views}


def _orbit_radius(ref) -> float:
    """Median distance of the reference cameras from the reference object (median point)."""
    centre = np.median(ref.points, axis=0)
    return float(np.median([np.linalg.norm(v.centre - centre) for v in ref.views]))


# --- cheap checks ---------------------------------------------------------------------


def test_options_reject_bad_values():
    from texmorph_datasets.phone import SfMOptions

    with pytest.raises(TexmorphError, match="camera_model"):
        SfMOptions(camera_model="FISHEYE_PLEASE")
    with pytest.raises(TexmorphError, match="min_registered_fraction"):
        SfMOptions(min_registered_fraction=1.5)
    assert SfMOptions().to_json()["camera_model"] == "SIMPLE_RADIAL"


def test_mask_names_matched_and_missing_reported(tmp_path):
    from PIL import Image

    from texmorph_datasets.phone import match_masks

    names = ["a.JPG", "b.jpg", "c.jpeg", "d.png"]
    for f in ("a.png", "b_mask.png", "c.jpeg.png"):
        Image.new("L", (4, 4), 255).save(tmp_path / f)
    with pytest.raises(TexmorphError, match=r"1 of 4 photos have no mask.*d\.png.*d_mask\.png"):
        match_masks(tmp_path, names)
    Image.new("L", (4, 4), 0).save(tmp_path / "d_mask.png")
    got = match_masks(tmp_path, names)
    assert {k: v.name for k, v in got.items()} == {
        "a.JPG": "a.png",
        "b.jpg": "b_mask.png",
        "c.jpeg": "c.jpeg.png",
        "d.png": "d_mask.png",
    }


def test_poor_registration_message_names_images_and_options():
    from texmorph_datasets.phone import RegistrationError, SfMOptions
    from texmorph_datasets.phone.model import Reconstruction, check_registration

    names = tuple(f"IMG_{k}.JPG" for k in range(10))
    rec = Reconstruction(names, (), np.zeros((0, 3)), np.zeros((0, 3), np.uint8), (), {})
    with pytest.raises(RegistrationError) as e:
        check_registration(rec, SfMOptions(camera_model="OPENCV"), masked=False)
    msg = str(e.value)
    assert "registered 0 of 10" in msg and "IMG_3.JPG" in msg
    assert "masks" in msg and "SIMPLE_RADIAL" in msg and "peak_threshold" in msg


@needs_axe
def test_pycolmap_log_goes_to_the_capture_log_file_not_the_terminal(tmp_path, capfd):
    """SfM on 8 of the axe's photos, downscaled (too small to register: the loader gives up after
    one step): glog's hundreds of lines, written from C++ to file descriptor 2, land in
    ``out/colmap/sfm.log`` between the loader's stages, the error names that file, and the
    terminal keeps only the user's progress."""
    from PIL import Image

    from texmorph_datasets.phone import RegistrationError, SfMOptions, load_photo_capture

    names = sorted(p.name for p in (AXE / "images").iterdir())[:8]
    (tmp_path / "images").mkdir()
    (tmp_path / "masks").mkdir()
    for n in names:
        with Image.open(AXE / "images" / n) as im:
            im.resize((432, 288), Image.LANCZOS).save(tmp_path / "images" / n, quality=90)
        with Image.open(AXE / "masks" / f"{Path(n).stem}_mask.png") as m:
            m.resize((432, 288), Image.NEAREST).save(tmp_path / "masks" / f"{Path(n).stem}.png")
    out = tmp_path / "out"
    told: list[str] = []
    with pytest.raises(RegistrationError) as e:
        load_photo_capture(
            tmp_path / "images",
            out,
            masks=tmp_path / "masks",
            options=SfMOptions(ladder=False, resolution=96),
            progress=lambda d, n, m: told.append(m),
        )
    log = out / "colmap" / "sfm.log"
    assert f"pycolmap's log: {log}" in str(e.value)
    text = log.read_text()
    assert "feature_extraction.cc" in text and "incremental_pipeline.cc" in text  # glog's lines
    assert ": SIFT features of 8 photos (masked)\n" in text and ": incremental mapping\n" in text  # and our stages
    assert text.count("\n") > 100
    terminal = capfd.readouterr()
    assert ".cc:" not in terminal.err and ".cc:" not in terminal.out, terminal.err[:2000]
    assert told[:3] == ["SIFT features of 8 photos (masked)", "exhaustive matching", "incremental mapping"]


def test_registration_ladder_only_relaxes_and_skips_steps_that_change_nothing():
    from texmorph_datasets.phone import SfMOptions
    from texmorph_datasets.phone.sfm import ladder_steps

    steps = ladder_steps(SfMOptions())
    assert [n for n, _ in steps] == ["given", "relaxed mapper", "more features", "affine features"]
    last = steps[-1][1]
    assert (last.abs_pose_min_num_inliers, last.init_min_num_inliers, last.init_min_tri_angle) == (15, 50, 4.0)
    assert last.peak_threshold == 0.0033 and last.estimate_affine_shape and last.domain_size_pooling
    # a user's options already looser than a step are kept; a step that would change nothing is left out
    mine = SfMOptions(
        abs_pose_min_num_inliers=10, init_min_num_inliers=20, init_min_tri_angle=2.0, peak_threshold=0.001
    )
    steps = ladder_steps(mine)
    assert [n for n, _ in steps] == ["given", "affine features"]
    assert steps[1][1].abs_pose_min_num_inliers == 10 and steps[1][1].peak_threshold == 0.001


# --- the reference model --------------------------------------------------------------


@needs_axe
def test_reference_model_loads_with_sane_intrinsics(reference):
    assert len(reference.views) == 48 and reference.unregistered == ()
    assert len(reference.points) == 12183
    for v in reference.views:
        assert (v.width, v.height) == (1296, 864) and v.model == "FULL_OPENCV"
        fx, fy, cx, cy = v.params[:4]
        # 55 mm on an 22.3 mm wide APS-C sensor at 1296 px: f ~ 3100 px (EXIF prior), centred-ish
        assert 2800 < fx < 3300 and abs(fx - fy) < 1 and abs(cx - 648) < 30 and abs(cy - 432) < 60


@needs_axe
def test_reference_points_reproject_onto_their_observations(reference):
    """A 3D point of points3D.txt, seen through the texmorph (OpenGL) camera of each image of
    its track, lands on the 2D observation recorded in images.txt: within 1 px after the
    observation is undistorted into that camera's pinhole (our undistortion), and within
    a few px even raw (the lens distortion is small near the object)."""
    from texmorph_datasets.phone import texmorph_camera, undistort_points

    cams, images, points = _read_reference_text()
    views = {v.name: v for v in reference.views}
    rng = np.random.default_rng(0)
    ids = rng.choice(sorted(points), size=300, replace=False)
    raw_err, und_err = [], []
    for pid in ids:
        X, track = points[pid]
        for image_id, idx in track:
            im = images[image_id]
            obs = im["points2D"][idx, :2]
            assert int(im["points2D"][idx, 2]) == pid
            view = views[im["name"]]
            cam = texmorph_camera(view)  # OpenCV -> OpenGL conversion inside Camera.from_opencv
            assert np.allclose(cam.c2w[:3, 2], -view.c2w_cv[:3, 2])  # GL looks down -Z
            proj = cam.project(X[None])[0]
            raw_err.append(np.linalg.norm(proj - obs))
            und_err.append(np.linalg.norm(proj - undistort_points(view, obs[None], cam.K)[0]))
    und_err, raw_err = np.array(und_err), np.array(raw_err)
    assert np.median(und_err) < 0.3 and np.percentile(und_err, 99) < 1.0, (np.median(und_err), und_err.max())
    assert np.median(raw_err) < 3.0


@needs_axe
def test_reference_pose_matches_hand_parsed_quaternion(reference):
    """images.txt stores world-to-camera (qw qx qy qz, t); the loader's c2w is its inverse."""
    _, images, _ = _read_reference_text()
    views = {v.name: v for v in reference.views}
    for im in list(images.values())[::7]:
        w, x, y, z = im["q"] / np.linalg.norm(im["q"])
        R = np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
            ]
        )
        c2w = views[im["name"]].c2w_cv
        assert np.allclose(c2w[:3, :3], R.T, atol=1e-9)
        assert np.allclose(c2w[:3, 3], -R.T @ im["t"], atol=1e-9)


# --- captures: from the reference model (fast) and from SfM (slow) --------------------


@pytest.fixture(scope="module")
def reference_capture(tmp_path_factory) -> Capture:
    if not REFERENCE.is_dir():
        pytest.skip(f"real test material not found: {REFERENCE}")
    from texmorph_datasets.phone import SfMOptions, load_photo_capture

    out = tmp_path_factory.mktemp("phone") / "axe_reference"
    return load_photo_capture(
        AXE / "images", out, masks=AXE / "masks", colmap_model=REFERENCE, options=SfMOptions(resolution=256)
    )


@pytest.fixture(scope="module")
def sfm_capture(tmp_path_factory) -> tuple[Capture, float]:
    """The full pipeline on the axe: SfM with the default options, once per module."""
    if not (AXE / "images").is_dir():
        pytest.skip(f"real test material not found: {AXE}")
    from texmorph_datasets.phone import load_photo_capture

    out = tmp_path_factory.mktemp("phone") / "axe_sfm"
    stages = []
    t = time.perf_counter()
    cap = load_photo_capture(
        AXE / "images", out, masks=AXE / "masks", progress=lambda d, n, m: stages.append((d, n, m))
    )
    seconds = time.perf_counter() - t
    assert stages[0][0] == 0 and stages[-1][0] == stages[-1][1]
    # the mapper's callback fires per registration after the initial pair (pycolmap does not call it for those
    # two), once per model tried: counts 1, 2, 3, ... and at most the photos of all models tried
    counts = [int(m.split(": ")[1].split()[0]) for _, _, m in stages if m.startswith("incremental mapping: ")]
    assert counts and counts == list(range(1, len(counts) + 1)), counts
    assert "incremental_pipeline.cc" in (out / "colmap" / "sfm.log").read_text()  # pycolmap's log, beside its model
    return cap, seconds


@needs_axe
@pytest.mark.slow
def test_axe_reconstruction_registers_and_recovers_poses(sfm_capture, reference):
    """>= 45/48 photos registered; median camera-centre error <= 1% of the orbit radius after
    a similarity alignment to the PhotoScan reference (measured: 48/48, ~0.2-0.3%)."""
    from texmorph_datasets.phone import load_colmap_model

    cap, seconds = sfm_capture
    reg = cap.meta["registration"]
    assert reg["num_registered"] >= 45, reg
    assert len(cap) == reg["num_registered"]
    rec = load_colmap_model(cap.root / "colmap" / "sparse" / "0", AXE / "images")
    ours, ref = _centres_by_name(rec), _centres_by_name(reference)
    names = sorted(set(ours) & set(ref))
    P, Q = np.array([ours[n] for n in names]), np.array([ref[n] for n in names])
    s, R, t = umeyama(P, Q)
    err = np.linalg.norm(s * P @ R.T + t - Q, axis=1) / _orbit_radius(reference)
    print(
        f"\naxe SfM: {len(names)}/48 registered, camera-centre error median {100 * np.median(err):.2f}% "
        f"max {100 * err.max():.2f}% of the orbit radius; whole pipeline {seconds:.0f} s; {reg}"
    )
    assert np.median(err) <= 0.01


def _check_normalised(cap: Capture, rec_points_world: np.ndarray) -> None:
    meta = cap.meta
    assert meta["source"] == "phone" and "CC BY 4.0" in meta["licence"] and "MicroPasts" in meta["attribution"]
    assert (cap.root / "SOURCE.txt").is_file() and (cap.root / "LICENSE.md").is_file()
    obj = rec_points_world
    r = np.linalg.norm(obj, axis=1)
    assert np.mean(r <= 1.0) >= 0.995 and np.percentile(r, 99) <= 0.9, np.percentile(r, [50, 99, 100])
    # centred: the middle of the robust bounding box at the origin
    lo, hi = np.percentile(obj, 0.5, axis=0), np.percentile(obj, 99.5, axis=0)
    assert np.abs(0.5 * (lo + hi)).max() < 0.02
    # +Z up: the documented rule (mean of the cameras' up vectors) gives +Z
    up = np.mean([c.c2w[:3, 1] for c in cap.cameras], axis=0)
    assert up[2] > 0 and np.linalg.norm(up[:2]) < 1e-6 * max(1.0, np.linalg.norm(up)) + 1e-9
    # the cameras look at the object: the origin projects inside every image, in front
    for c in cap.cameras:
        x, y = c.project(np.zeros((1, 3)))[0]
        assert 0 <= x < c.width and 0 <= y < c.height
        assert (c.opencv_w2c() @ np.array([0, 0, 0, 1.0]))[2] > 0


def _object_points_normalised(cap: Capture, model_dir: Path) -> np.ndarray:
    from texmorph_datasets.phone import Similarity, load_colmap_model, match_masks, object_point_mask, read_mask

    rec = load_colmap_model(model_dir, AXE / "images")
    masks = {n: read_mask(p) for n, p in match_masks(AXE / "masks", [v.name for v in rec.views]).items()}
    inside = object_point_mask(rec, masks, cap.meta["options"]["mask_inlier_fraction"])
    n = cap.meta["normalisation"]
    T = Similarity(n["scale"], np.array(n["rotation"]), np.array(n["centre"]))
    return T.points(rec.points[inside])


@needs_axe
def test_reference_capture_layout_and_normalisation(reference_capture):
    cap = reference_capture
    train = json.loads((cap.root / "transforms_train.json").read_text())
    test = json.loads((cap.root / "transforms_test.json").read_text())
    assert len(train["frames"]) == 42 and len(test["frames"]) == 6 and len(cap) == 48
    held = [f["source_image"] for f in test["frames"]]
    assert held == sorted(n.name for n in (AXE / "images").iterdir())[::8] == cap.meta["held_out"]
    for f in train["frames"] + test["frames"]:
        assert {"fl_x", "fl_y", "cx", "cy", "w", "h"} <= set(f) and (f["w"], f["h"]) == (256, 171)
    img = cap.load_images()
    assert img.shape == (48, 171, 256, 4)
    a = img[..., 3]
    assert 0.01 < (a > 0.5).mean() < 0.2  # the axe covers a few % of each photo
    assert np.all(img[..., :3][a == 0] == 0)
    _check_normalised(cap, _object_points_normalised(cap, REFERENCE))


@needs_axe
def test_reference_capture_alpha_matches_projected_object(reference_capture):
    """Undistortion and camera agree: object points project into the written alpha."""
    cap = reference_capture
    obj = _object_points_normalised(cap, REFERENCE)
    hits = []
    for c, p in zip(cap.cameras[::6], cap.image_paths[::6]):
        from texmorph.imageio import read_rgba

        a = read_rgba(p)[..., 3]
        xy = c.project(obj)
        ij = np.clip(np.floor(xy).astype(int), 0, [c.width - 1, c.height - 1])
        hits.append(np.mean(a[ij[:, 1], ij[:, 0]] > 0))
    assert np.min(hits) > 0.97, hits


@needs_axe
@pytest.mark.slow
def test_sfm_capture_normalisation(sfm_capture):
    cap, _ = sfm_capture
    _check_normalised(cap, _object_points_normalised(cap, cap.root / "colmap" / "sparse" / "0"))


@needs_axe
@pytest.mark.slow
def test_computed_masks_match_given_masks(sfm_capture):
    """Computed masks vs the axe's hand-made masks. GrabCut per view, seeded from the
    reconstruction's points (measured on all 48: mean IoU 0.956, worst 0.72, IMG_8839, an
    end-on view whose receding body has no seed points), then made consistent across views
    through the voted hull, two rounds (measured with the reference poses on all 48: mean
    0.949 -> 0.968, worst 0.714 -> 0.940). The hull needs every view's first mask; the comparison is
    on every 4th photo. The thresholds leave a margin for other pycolmap builds."""
    from texmorph_datasets.phone import compute_masks, load_colmap_model, mask_iou, match_masks, object_seeds, read_mask
    from texmorph_datasets.phone.capture import likely_object_points
    from texmorph_datasets.phone.hull import hull_masks

    cap, _ = sfm_capture
    rec = load_colmap_model(cap.root / "colmap" / "sparse" / "0", AXE / "images")
    names = [v.name for v in rec.views]
    seeds = object_seeds(rec)
    first = compute_masks(AXE / "images", names, seeds)
    given = match_masks(AXE / "masks", names)
    sub = names[::4]
    ious = np.array([mask_iou(first[n], read_mask(given[n])) for n in sub])
    print(f"\nGrabCut vs given masks on {len(sub)} photos: IoU mean {ious.mean():.3f} min {ious.min():.3f}")
    assert ious.mean() >= 0.90 and ious.min() >= 0.6, dict(zip(sub, ious.round(3)))
    hull = hull_masks(rec, AXE / "images", first, rec.points[likely_object_points(rec)], seeds, vote=0.95)
    hious = np.array([mask_iou(hull[n], read_mask(given[n])) for n in sub])
    print(f"hull-consistent masks: IoU mean {hious.mean():.3f} min {hious.min():.3f}")
    assert hious.mean() >= 0.95 and hious.min() >= 0.85, dict(zip(sub, hious.round(3)))
    assert hious.min() > ious.min() + 0.1  # the view GrabCut cuts short is repaired by the others
