"""Camera conventions, ids, split loading."""

import json

import numpy as np
import pytest

from texmorph import Camera, TexmorphError
from texmorph.errors import InvalidIdError, UnknownIdError, check_id
from texmorph.types import Capture, Split


def random_rotation(rng):
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


def test_look_at_points_the_camera_at_the_target():
    cam = Camera.look_at((3, 0, 0), width=64, height=48, fov_x_deg=50)
    # OpenGL: the camera looks down its -Z axis
    assert np.allclose(cam.c2w[:3, 2], [1, 0, 0])
    assert np.allclose(cam.project(np.zeros((1, 3))), [[32, 24]])
    # +Z world is up in the image (smaller row); seen from +X facing -X, +Y is to the right
    up, right = cam.project(np.array([[0, 0, 0.5], [0, 0.5, 0]]))
    assert up[1] < 24 and np.isclose(up[0], 32)
    assert right[0] > 32 and np.isclose(right[1], 24)


def _random_camera(rng) -> Camera:
    """An 80x60 camera with a random pose (rotation from ``rng``, centre within a few units)."""
    c2w = np.eye(4)
    c2w[:3, :3] = random_rotation(rng)
    c2w[:3, 3] = rng.normal(size=3) * 3
    return Camera(80, 60, 70.0, 72.0, 41.0, 29.5, c2w)


def test_opengl_opencv_round_trip_and_projection_model():
    rng = np.random.default_rng(20261215)  # fixed: a failure reproduces
    for _ in range(5):
        cam = _random_camera(rng)
        c2w = cam.c2w
        cv = cam.opencv_c2w()
        assert np.allclose(cv[:3, 0], c2w[:3, 0]) and np.allclose(cv[:3, 1], -c2w[:3, 1])
        back = Camera.from_opencv(cam.K, cv, 80, 60)
        assert back == cam
        # the NeRF pinhole model, written out: a point at depth d in front of the camera
        d, x, y = 2.5, 0.3, -0.2
        p_cam_gl = np.array([x, y, -d, 1.0])
        p_world = (c2w @ p_cam_gl)[:3]
        u, v = cam.project(p_world[None])[0]
        assert np.isclose(u, 41.0 + 70.0 * x / d) and np.isclose(v, 29.5 - 72.0 * y / d)


def _project_np_as_it_was(cam, pts):
    """The projection the Gaussians' initialisation wrote out before Camera.project_points."""
    w2c = cam.opencv_w2c()
    pc = pts @ w2c[:3, :3].T + w2c[:3, 3]
    z = pc[:, 2]
    zs = np.where(z > 1e-6, z, 1.0)
    return cam.fx * pc[:, 0] / zs + cam.cx, cam.fy * pc[:, 1] / zs + cam.cy, z


def test_project_points_is_the_old_formula_bit_for_bit():
    rng = np.random.default_rng(20270107)  # fixed: a failure reproduces
    for _ in range(5):
        cam = _random_camera(rng)
        c2w = cam.c2w
        pts = rng.normal(size=(500, 3)) * 2  # in front, behind and beside the camera
        pts[:3] = (c2w @ np.array([[0.3, 0.1, -1e-7, 1], [0, 0, 0, 1], [0.2, -0.4, 1.0, 1]]).T).T[:, :3]
        x, y, z = cam.project_points(pts)
        for got, want in zip((x, y, z), _project_np_as_it_was(cam, pts)):
            assert got.dtype == np.float64 and np.array_equal(got, want)
        assert np.isfinite(x).all() and np.isfinite(y).all() and (z[:3] <= 1e-6).all()
        front = z > 1e-6
        assert front.any() and not front.all()
        # Camera.project is the same map in front of the camera (and the projective one behind)
        assert np.array_equal(cam.project(pts[front]), np.stack([x[front], y[front]], -1))
        pc = (np.linalg.inv(cam.opencv_c2w()) @ np.c_[pts, np.ones(len(pts))].T).T
        assert np.allclose(
            cam.project(pts[~front][3:]), (pc[~front][3:, :2] / pc[~front][3:, 2:3]) * [70.0, 72.0] + [41.0, 29.5]
        )
    with pytest.raises(TexmorphError, match=r"project_points: points must have shape \[N, 3\], got \[4\]"):
        cam.project_points(np.zeros(4))


def test_nerf_intrinsics_from_angle_and_json_round_trip():
    cam = Camera.from_nerf({"camera_angle_x": np.radians(90)}, np.eye(4), width=64, height=32)
    assert np.isclose(cam.fx, 32) and (cam.cx, cam.cy) == (32, 16)
    again = Camera.from_json(json.loads(json.dumps(cam.to_json())))
    assert again == cam and np.isclose(again.fov_x_deg, 90)
    with pytest.raises(TexmorphError, match="camera_angle_x"):
        Camera.from_nerf({"w": 4, "h": 4}, np.eye(4))


def test_camera_rejects_bad_shapes_and_values():
    with pytest.raises(TexmorphError, match=r"shape \[4, 4\]"):
        Camera(4, 4, 1, 1, 2, 2, np.eye(3))
    with pytest.raises(TexmorphError, match="positive"):
        Camera(4, 4, -1, 1, 2, 2, np.eye(4))
    with pytest.raises(TexmorphError, match="non-finite"):
        Camera(4, 4, 1, 1, 2, 2, np.full((4, 4), np.nan))


def test_ids_are_safe_path_components():
    assert check_id("pair", "dog-lion_2") == "dog-lion_2"
    for bad in ["", "Dog", "../x", "a/b", "-a", "a b", "é"]:
        with pytest.raises(InvalidIdError, match=r"\[a-z0-9\]"):
            check_id("pair", bad)


def test_unknown_id_suggests_and_lists():
    e = UnknownIdError("method", "crossfad", ["crossfade", "cut"])
    assert "Did you mean: crossfade?" in str(e) and "Available: crossfade, cut" in str(e)


def test_split_load(tiny_split):
    s = tiny_split
    assert s.id == "tiny" and s.K == 5 and s.resolution == (32, 32) and len(s.pairs) == 2
    p = s.pair("disc-square")
    assert list(p.cameras) == ["ring-00", "ring-01"] and p.cameras["ring-00"].id == "ring-00"
    assert p.gt_source["ring-00"].is_file() and len(p.source) == 4
    imgs = p.source.load_images()
    assert imgs.shape == (4, 32, 32, 4) and imgs.dtype == np.float32
    with pytest.raises(UnknownIdError, match="Available: disc-square, square-disc"):
        s.pair("nope")


def test_capture_load_explains_a_wrong_folder(tmp_path):
    with pytest.raises(TexmorphError, match="transforms_train.json"):
        Capture.load(tmp_path)
    with pytest.raises(TexmorphError, match="split.json is missing"):
        Split.load(tmp_path)


def test_custom_splits_are_found_by_name(tmp_path, capsys):
    """A split built with `texmorph build --pairs` lives under splits/custom/<name>/ and every
    verb that takes --split finds it by name; unknown names list it among the available ones."""
    from texmorph.cli import main
    from texmorph.splits import custom_split_dir
    from texmorph_testing import write_tiny_split

    write_tiny_split(custom_split_dir("my-pairs", tmp_path), split_id="my-pairs")
    assert main(["show", "--split", "my-pairs", "--data-dir", str(tmp_path), "--out", str(tmp_path / "s.png")]) == 0
    assert (tmp_path / "s.png").is_file()
    assert main(["show", "--split", "my-pairz", "--data-dir", str(tmp_path), "--out", str(tmp_path / "t.png")]) == 2
    assert "Did you mean: my-pairs?" in capsys.readouterr().err


def test_written_files_and_folders_follow_the_umask(tmp_path):
    """mkstemp / mkdtemp make 0600 / 0700; renamed into place they would hide shared results."""
    import os
    import stat

    from texmorph.imageio import atomic_write_bytes, follow_umask

    old = os.umask(0o022)
    try:
        atomic_write_bytes(tmp_path / "a.json", b"{}")
        assert stat.S_IMODE((tmp_path / "a.json").stat().st_mode) == 0o644
        import tempfile

        d = tempfile.mkdtemp(dir=tmp_path)
        follow_umask(d, folder=True)
        assert stat.S_IMODE(os.stat(d).st_mode) == 0o755
        os.umask(0o077)
        atomic_write_bytes(tmp_path / "b.json", b"{}")
        assert stat.S_IMODE((tmp_path / "b.json").stat().st_mode) == 0o600
    finally:
        os.umask(old)


@pytest.mark.parametrize(
    "pairs, match",
    [
        ([["ring-00", "ring-01"]], None),
        ([["ring-00", "ring-07"]], r"names unknown cameras \['ring-07'\]; cameras: \['ring-00', 'ring-01'\]"),
        ([["ring-00", "ring-00"]], "two different camera ids"),
        ([["ring-00"]], "two different camera ids"),
        ({"ring-00": "ring-01"}, "must be a list"),
    ],
)
def test_view_pairs_are_loaded_and_checked(tiny_split_dir, tmp_path, pairs, match):
    import shutil

    from texmorph.errors import TexmorphError
    from texmorph.types import Split

    root = tmp_path / "s"
    shutil.copytree(tiny_split_dir, root)
    f = root / "disc-square" / "eval" / "cameras.json"
    doc = json.loads(f.read_text())
    f.write_text(json.dumps({**doc, "view_pairs": pairs}))
    if match is None:
        assert Split.load(root).pair("disc-square").view_pairs == (("ring-00", "ring-01"),)
        assert Split.load(root).pair("square-disc").view_pairs == ()  # none listed: none
    else:
        with pytest.raises(TexmorphError, match=match):
            Split.load(root)


def test_partial_builds_of_dead_processes_are_removed(tmp_path):
    import os
    import subprocess
    import sys

    from texmorph.splits import remove_stale_partials

    dest = tmp_path / "splits" / "mini-v3"
    dead = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True
    ).stdout.strip()
    stale = tmp_path / "splits" / f".mini-v3.{dead}.abc123"
    live = tmp_path / "splits" / f".mini-v3.{os.getpid()}.def456"
    other = tmp_path / "splits" / f".mini-yaw-v2.{dead}.x"
    for p in (stale, live, other):
        p.mkdir(parents=True)
    assert remove_stale_partials(dest) == [stale]
    assert not stale.exists() and live.exists() and other.exists()
