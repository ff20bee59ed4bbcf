"""Custom pairs files and the resumable object cache, on tiny renders."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from texmorph.errors import TexmorphError

TINY = "render: {resolution: 24, spp: 2, n_input: 3, n_eval: 2, max_depth: 2, normals: false}\n"


def _build(tmp_path: Path, text: str, name: str = "mine", overrides=None):
    from texmorph.splits import build_custom_split

    f = tmp_path / "pairs.yaml"
    f.write_text(text)
    msgs = []
    root = build_custom_split(f, name, tmp_path / "data", lambda d, t, m: msgs.append(m), overrides or {})
    return root, msgs


def test_one_bad_entry_the_rest_builds(tmp_path):
    from texmorph.types import Split

    (tmp_path / "notamesh.obj").write_text("this is not an OBJ file\n")
    text = TINY + (
        "objects:\n  apple: {procedural: apple, seed: 2}\n"
        "pairs:\n"
        "  - {id: good, source: apple, target: {procedural: pear, seed: 1}}\n"
        "  - {id: missing, source: apple, target: {gso: no/such/folder}}\n"
        "  - {id: broken, source: {mesh: notamesh.obj}, target: apple}\n"
    )
    root, msgs = _build(tmp_path, text, overrides={"spp": "1"})
    doc = json.loads((root / "split.json").read_text())
    assert doc["id"] == "mine" and [p["id"] for p in doc["pairs"]] == ["good"]
    failed = {f["pair"]: f["error"] for f in doc["failed_entries"]}
    assert set(failed) == {"missing", "broken"}
    assert "pairs[1].target" in failed["missing"] and "does not exist" in failed["missing"]
    assert "pairs[2].source" in failed["broken"]
    assert any("FAILED missing" in m for m in msgs)
    split = Split.load(root)
    assert split.resolution == (24, 24) and doc["render"]["spp"] == 1  # --set beats the YAML
    assert len(split.pairs[0].source) == 3
    assert sorted(split.pairs[0].cameras) == ["ring-00", "ring-00b", "ring-01", "ring-01b"]


def test_no_pair_buildable_is_an_error(tmp_path):
    with pytest.raises(TexmorphError, match="no pair"):
        _build(tmp_path, TINY + "pairs:\n  - {source: {procedural: nosuch}, target: {mesh: nope.obj}}\n")


def test_phone_entry_without_loader_is_a_per_entry_error(tmp_path, monkeypatch):
    import sys

    import texmorph_datasets

    monkeypatch.setitem(sys.modules, "texmorph_datasets.phone", None)  # loader absent -> ImportError
    # `from . import phone` finds an already imported submodule as a package attribute first
    monkeypatch.delattr(texmorph_datasets, "phone", raising=False)
    (tmp_path / "photos").mkdir()
    text = TINY + (
        "pairs:\n  - {id: ok, source: {procedural: orange}, target: {procedural: lemon}}\n"
        "  - {id: ph, source: {photos: photos}, target: {photos: photos}}\n"
    )
    root, _ = _build(tmp_path, text)
    doc = json.loads((root / "split.json").read_text())
    assert [p["id"] for p in doc["pairs"]] == ["ok"]
    assert "phone-capture loader" in doc["failed_entries"][0]["error"]


def test_unknown_render_key(tmp_path):
    with pytest.raises(TexmorphError, match="unknown render setting 'sp'"):
        _build(tmp_path, "render: {sp: 3}\npairs:\n  - {source: {procedural: apple}, target: {procedural: pear}}\n")


def test_killed_build_resumes_from_the_cache(tmp_path):
    """A finished object's cache entry is reused; a missing one (the object a killed build
    was rendering) is rendered again; the split is identical either way."""
    import hashlib

    from texmorph.splits import build_split
    from texmorph_datasets.recipes import TEST

    data = tmp_path / "data"
    first = []
    a = build_split(TEST, data, lambda d, t, m: first.append(m))
    cache = data / "cache" / "objects"
    entries = sorted(p for p in cache.iterdir() if not p.name.startswith("."))
    assert len(entries) == 4 and all((e / "object.json").is_file() for e in entries)
    hashes = {
        p.relative_to(a).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest() for p in a.rglob("*") if p.is_file()
    }
    import shutil

    shutil.rmtree(entries[0])  # the object being rendered when the build was killed
    (cache / f".{entries[0].name}.partial-1-deadbeef").mkdir()  # and its half-written leftovers
    again = []
    b = build_split(TEST, data, lambda d, t, m: again.append(m), force=True)
    assert sum(m.endswith(": cached") for m in again) == 3 and sum(m.endswith(": rendered") for m in again) == 1
    assert {
        p.relative_to(b).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest() for p in b.rglob("*") if p.is_file()
    } == hashes


def test_exr_and_normal_maps(tmp_path):
    """Optional linear EXR (OpenImageIO) and normal maps, next to the sRGB PNGs."""
    import numpy as np
    from PIL import Image

    import importlib.util
    import subprocess
    import sys

    if importlib.util.find_spec("OpenImageIO") is None:
        pytest.skip("OpenImageIO is not installed: no EXR output")
    from texmorph.imageio import read_rgba

    text = (
        "render: {resolution: 24, spp: 4, n_input: 2, n_eval: 1, max_depth: 2, exr: true, normals: true}\n"
        "pairs:\n  - {id: aa, source: {procedural: apple}, target: {procedural: orange}}\n"
    )
    root, _ = _build(tmp_path, text)
    # split format 2: the EXR and normal maps are ground truth, in truth/, named by truth.json
    doc = json.loads((root / "aa" / "truth" / "source" / "truth.json").read_text())
    frame = doc["frames"][0]
    train = json.loads((root / "aa" / "source" / "transforms_train.json").read_text())
    assert "exr_file_path" not in train["frames"][0]
    # Read back in a child process: OpenImageIO's bindings print nanobind leak reports when the
    # interpreter that imported them exits, which would bury pytest's summary line.
    npy = tmp_path / "exr.npy"
    subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys, numpy as np, OpenImageIO as oiio; "
            "b = oiio.ImageBuf(sys.argv[1]); np.save(sys.argv[2], np.asarray(b.get_pixels(oiio.FLOAT)))",
            str(root / "aa" / "truth" / "source" / frame["exr_file_path"]),
            str(npy),
        ],
        check=True,
    )
    lin = np.load(npy).reshape(24, 24, 4)
    png = read_rgba(root / "aa" / "source" / frame["file_path"])
    assert np.allclose(lin[..., 3], png[..., 3], atol=1.5 / 255)  # same coverage (PNG alpha is 8-bit)
    from texmorph_datasets.render import linear_to_srgb

    fg = png[..., 3] > 0.99
    assert np.allclose(linear_to_srgb(lin[..., :3][fg]), png[..., :3][fg], atol=2 / 255)
    nrm = np.asarray(Image.open(root / "aa" / "truth" / "source" / frame["normal_file_path"]), dtype=float)
    n = nrm[fg] / 127.5 - 1
    assert np.allclose(np.linalg.norm(n, axis=1), 1, atol=0.03) and (nrm[png[..., 3] == 0] == 0).all()


def test_build_prints_each_pair_it_could_not_build_in_full(tmp_path):
    from texmorph_testing import texmorph_cli

    f = tmp_path / "pairs.yaml"
    f.write_text(
        TINY + "pairs:\n  - {id: good, source: {procedural: apple}, target: {procedural: pear}}\n"
        "  - {id: missing, source: {procedural: apple}, target: {gso: no/such/folder}}\n"
    )
    r = texmorph_cli(
        "build",
        "--pairs",
        str(f),
        "--name",
        "mine",
        "--data-dir",
        str(tmp_path / "data"),
        "--set",
        "spp=1",
        "--no-progress",
    )
    assert r.returncode == 0, r.stderr
    assert "1 pair(s) of the pairs file were not built:" in r.stderr
    line = next(ln for ln in r.stderr.splitlines() if ln.startswith("  missing: "))
    assert "pairs[1].target" in line and "does not exist" in line
