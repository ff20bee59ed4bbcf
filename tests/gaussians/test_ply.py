"""The standard 3DGS PLY layout: round trip and property order."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from texmorph.errors import TexmorphError
from texmorph_gaussians import Gaussians, read_ply, write_ply
from texmorph_gaussians.ply import ply_property_names


@pytest.mark.parametrize("degree", [0, 1, 3])
def test_round_trip_is_exact(tmp_path, degree):
    g = Gaussians.random(257, sh_degree=degree, seed=degree)
    path = write_ply(tmp_path / "splat.ply", g)
    h = read_ply(path)
    assert h.n == g.n and h.sh_degree == degree
    for a, b in zip(g.tensors(), h.tensors()):
        assert torch.equal(a, b)


def test_comments_are_written_and_read_back(tmp_path):
    from texmorph_gaussians.ply import ply_comments

    g = Gaussians.random(5, seed=0)
    path = write_ply(tmp_path / "c.ply", g, comments=["rasterize_mode antialiased", "made by a test"])
    assert ply_comments(path) == ["texmorph 3D Gaussians (3DGS layout)", "rasterize_mode antialiased", "made by a test"]
    assert all(torch.equal(a, b) for a, b in zip(g.tensors(), read_ply(path).tensors()))
    with pytest.raises(TexmorphError, match="one ASCII line"):
        write_ply(tmp_path / "d.ply", g, comments=["two\nlines"])
    assert not (tmp_path / "d.ply").exists()


def test_layout_matches_3dgs(tmp_path):
    k = 16
    g = Gaussians.random(3, sh_degree=3, seed=1)
    path = write_ply(tmp_path / "s.ply", g)
    raw = path.read_bytes()
    head, body = raw.split(b"end_header\n", 1)
    lines = head.decode().splitlines()
    assert lines[:2] == ["ply", "format binary_little_endian 1.0"]
    props = [ln.split()[2] for ln in lines if ln.startswith("property")]
    # the 3DGS layout written out (graphdeco-inria/gaussian-splatting's save_ply), not read from the writer
    expected = (
        ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
        + [f"f_rest_{i}" for i in range(45)]
        + ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    )
    assert props == expected
    assert all(ln.split()[1] == "float" for ln in lines if ln.startswith("property"))
    assert "element vertex 3" in lines
    assert props[:9] == ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
    assert props[-8:] == ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    assert len([p for p in props if p.startswith("f_rest_")]) == 45
    rec = np.frombuffer(body, dtype=np.dtype([(p, "<f4") for p in props]))
    # f_rest is channel-major: coefficient j (1..15) of channel c is f_rest_{c * 15 + j - 1}
    for c in range(3):
        for j in range(1, k):
            np.testing.assert_array_equal(rec[f"f_rest_{c * (k - 1) + j - 1}"], g.sh[:, j, c].numpy())
    np.testing.assert_array_equal(rec["opacity"], g.logit_opacities.numpy())  # logit, not opacity
    np.testing.assert_array_equal(rec["scale_1"], g.log_scales[:, 1].numpy())  # log scale
    np.testing.assert_array_equal(rec["rot_0"], g.quats[:, 0].numpy())  # w first
    np.testing.assert_array_equal(rec["nx"], 0)


def test_reads_extra_properties_and_rejects_other_files(tmp_path):
    props = ply_property_names(0) + ["extra"]
    rec = np.zeros(2, dtype=np.dtype([(p, "<f4") for p in props]))
    rec["rot_0"] = 1
    rec["f_dc_1"] = [0.5, -0.5]
    head = (
        "ply\nformat binary_little_endian 1.0\nelement vertex 2\n"
        + "".join(f"property float {p}\n" for p in props)
        + "end_header\n"
    )
    (tmp_path / "x.ply").write_bytes(head.encode() + rec.tobytes())
    g = read_ply(tmp_path / "x.ply")
    assert g.sh[:, 0, 1].tolist() == [0.5, -0.5]
    bad = "ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\nend_header\n"
    (tmp_path / "bad.ply").write_bytes(bad.encode() + b"\0" * 4)
    with pytest.raises(TexmorphError, match="missing properties"):
        read_ply(tmp_path / "bad.ply")
    (tmp_path / "ascii.ply").write_bytes(b"ply\nformat ascii 1.0\nelement vertex 0\nend_header\n")
    with pytest.raises(TexmorphError, match="ascii"):
        read_ply(tmp_path / "ascii.ply")
