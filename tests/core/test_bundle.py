"""Submission bundles: pack, then score, round trip; and every hostile bundle refused before
anything is extracted (or, for content that does not match, with nothing left behind)."""

from __future__ import annotations

import io
import json
import struct
import tarfile
import zlib

import pytest

from texmorph.bundle import MANIFEST, extract, pack
from texmorph.cli import main
from texmorph.errors import TexmorphError
from test_validate import write_valid_predictions


@pytest.fixture()
def bundle(tiny_split, tmp_path):
    pred = write_valid_predictions(tiny_split, tmp_path / "pred")
    m = json.loads((pred / "predictions.json").read_text())
    m.update(hardware="2 CPU cores", seconds_per_pair={p.id: 1.5 for p in tiny_split.pairs})
    m["method"].update(paper="https://example.org/paper", url="https://example.org/code", license="MIT")
    (pred / "predictions.json").write_text(json.dumps(m))
    return pack(pred, tmp_path / "sub.tar.gz"), pred


def _rewrite(src, dst, edit):
    """Copy a bundle member by member, letting ``edit(info, data)`` return replacements."""
    with tarfile.open(src, "r:gz") as tin, tarfile.open(dst, "w:gz", format=tarfile.PAX_FORMAT) as tout:
        for info in tin:
            data = tin.extractfile(info).read() if info.isreg() else None
            for ninfo, ndata in edit(info, data):
                tout.addfile(ninfo, io.BytesIO(ndata) if ndata is not None else None)
    return dst


def _file(name, data: bytes):
    info = tarfile.TarInfo(name)
    info.size = len(data)
    return info, data


def test_pack_then_score_round_trip(bundle, tiny_split_dir, tiny_split, tmp_path, capsys):
    path, pred = bundle
    with tarfile.open(path) as tar:
        names = tar.getnames()
        manifest = json.loads(tar.extractfile(MANIFEST).read())
    assert names[0] == MANIFEST and all(n == MANIFEST or n.startswith("predictions/") for n in names)
    card = manifest["card"]
    assert card["hardware"] == "2 CPU cores" and card["license"] == "MIT" and card["paper"].endswith("/paper")
    assert card["track"] == "image-pair" and "endpoint images" in card["inputs_used"]
    assert card["seconds_per_pair"] == {p.id: 1.5 for p in tiny_split.pairs}
    frames = [n for n in manifest["files"] if n.endswith(".png")]
    assert len(frames) == sum(len(p.cameras) for p in tiny_split.pairs) * tiny_split.K
    assert all(len(rec["sha256"]) == 64 for rec in manifest["files"].values())
    rc = main(["score", str(path), "--split", str(tiny_split_dir), "--metrics", "mse_ssim,endpoint_psnr"])
    assert rc == 0
    res = json.loads((tmp_path / "sub.results.json").read_text())
    direct = tmp_path / "direct.json"
    assert (
        main(
            [
                "score",
                str(pred),
                "--split",
                str(tiny_split_dir),
                "--metrics",
                "mse_ssim,endpoint_psnr",
                "--out",
                str(direct),
            ]
        )
        == 0
    )
    assert res["aggregate"] == json.loads(direct.read_text())["aggregate"]
    assert res["predictions_sha256"] == json.loads(direct.read_text())["predictions_sha256"]
    assert main(["validate", str(path), "--split", str(tiny_split_dir)]) == 0
    assert "all matching the manifest's sha256" in capsys.readouterr().err


def test_pack_refuses_links_and_non_predictions(tiny_split, tmp_path):
    pred = write_valid_predictions(tiny_split, tmp_path / "pred")
    (pred / "link.png").symlink_to(next(pred.rglob("000.png")))
    with pytest.raises(TexmorphError, match="links and special files cannot be packed"):
        pack(pred, tmp_path / "x.tar.gz")
    with pytest.raises(TexmorphError, match="no predictions.json"):
        pack(tmp_path, tmp_path / "y.tar.gz")
    with pytest.raises(TexmorphError, match="must end in .tar.gz"):
        pack(pred, tmp_path / "y.zip")


HOSTILE = {
    "traversal": (lambda: _file("predictions/../../evil.txt", b"x"), "leaves the bundle"),
    "absolute": (lambda: _file("/tmp/evil.txt", b"x"), "an absolute path"),
    "outside": (lambda: _file("elsewhere/evil.txt", b"x"), "outside manifest.json and predictions/"),
    "backslash": (lambda: _file("predictions\\..\\evil.txt", b"x"), "backslash"),
}


@pytest.mark.parametrize(
    "kind", sorted(HOSTILE) + ["symlink", "hardlink", "device", "fifo", "duplicate", "unlisted", "missing", "oversize"]
)
def test_hostile_members_are_refused_before_extraction(bundle, tmp_path, kind):
    path, _ = bundle
    first_png = {"done": False}

    def edit(info, data):
        yield info, data
        if info.name != MANIFEST or first_png["done"]:
            return
        first_png["done"] = True
        if kind in HOSTILE:
            yield HOSTILE[kind][0]()
        elif kind in ("symlink", "hardlink"):
            link = tarfile.TarInfo("predictions/evil.png")
            link.type = tarfile.SYMTYPE if kind == "symlink" else tarfile.LNKTYPE
            link.linkname = "/etc/passwd"
            yield link, None
        elif kind in ("device", "fifo"):
            dev = tarfile.TarInfo("predictions/dev")
            dev.type = tarfile.CHRTYPE if kind == "device" else tarfile.FIFOTYPE
            yield dev, None
        elif kind == "duplicate":
            yield _file(MANIFEST, data)
        elif kind == "unlisted":
            yield _file("predictions/extra.txt", b"not in the manifest")

    def drop_one(info, data):  # "missing": a listed frame is absent
        if info.name.endswith("/000.png") and not first_png["done"]:
            first_png["done"] = True
            return
        yield info, data

    bad = _rewrite(path, tmp_path / f"{kind}.tar.gz", drop_one if kind == "missing" else edit)
    dest = tmp_path / "out"
    expected = {
        "symlink": "a link",
        "hardlink": "a link",
        "device": "a device, FIFO",
        "fifo": "a device, FIFO",
        "duplicate": "duplicate name",
        "unlisted": "is not in the manifest",
        "missing": "which the bundle does not hold",
        "oversize": "over the 1000-byte limit per file",
    }
    message = HOSTILE[kind][1] if kind in HOSTILE else expected[kind]
    with pytest.raises(TexmorphError, match="refused") as e:
        extract(bad, dest, max_file_bytes=1000 if kind == "oversize" else 256 << 20)
    assert message in str(e.value)
    assert not dest.exists() or not any(dest.iterdir())
    assert not (tmp_path / "evil.txt").exists() and not (tmp_path.parent / "evil.txt").exists()


def test_count_and_total_size_limits_stop_a_bomb_while_streaming(bundle, tmp_path):
    path, _ = bundle
    with pytest.raises(TexmorphError, match="more than 5 members"):
        extract(path, tmp_path / "a", max_members=5)
    with pytest.raises(TexmorphError, match="add up to more than 2000 bytes"):
        extract(path, tmp_path / "b", max_total_bytes=2000)
    # a gzip bomb: 64 MB of zeros in one member compress to about 64 kB; refused from its tar
    # header, and reading stops there (a real bomb would decompress for ever)
    bomb = tmp_path / "bomb.tar.gz"
    size = 64 << 20
    with tarfile.open(bomb, "w:gz") as tar:
        info = tarfile.TarInfo("predictions/zeros.bin")
        info.size = size
        tar.addfile(info, io.BytesIO(bytes(size)))
        after, data = _file("predictions/after.txt", b"never reached")
        tar.addfile(after, io.BytesIO(data))
    assert bomb.stat().st_size < 1 << 20
    with pytest.raises(TexmorphError, match=f"{size} bytes, over the {16 << 20}-byte limit per file") as e:
        extract(bomb, tmp_path / "c", max_file_bytes=16 << 20)
    assert "after.txt" not in str(e.value)


def test_tampered_content_is_refused_and_nothing_is_left(bundle, tmp_path):
    path, _ = bundle
    done = {"x": False}

    def tamper(info, data):
        if info.name.endswith(".png") and not done["x"]:
            done["x"] = True
            arr = bytearray(data)
            arr[-20] ^= 0xFF  # same size, different bytes
            yield info, bytes(arr)
            return
        yield info, data

    bad = _rewrite(path, tmp_path / "tampered.tar.gz", tamper)
    with pytest.raises(TexmorphError, match="do not match the manifest"):
        extract(bad, tmp_path / "out")
    assert not (tmp_path / "out").exists()
    (tmp_path / "junk.tar.gz").write_bytes(b"\x1f\x8b not really gzip")
    with pytest.raises(TexmorphError, match="not a readable .tar.gz bundle|damaged"):
        extract(tmp_path / "junk.tar.gz", tmp_path / "out2")


def _png_header_only(width: int, height: int) -> bytes:
    """A PNG whose header declares ``width`` x ``height`` RGBA but whose data is one tiny
    zlib stream: decoding it would allocate width * height * 4 bytes."""

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    ihdr = struct.pack(">IIBBBBB", width, height, 8, 6, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"\x00" * 64)) + chunk(b"IEND", b"")
    )


def test_a_frame_declaring_a_huge_size_is_refused_from_its_header(tiny_split, tiny_split_dir, tmp_path, capsys):
    from texmorph.validate import validate_predictions

    pred = write_valid_predictions(tiny_split, tmp_path / "pred")
    frame = next(pred.rglob("001.png"))
    frame.write_bytes(_png_header_only(100_000, 100_000))
    rep = validate_predictions(pred, tiny_split)
    assert not rep.ok and "size 100000x100000 (from the PNG header, not decoded), expected 32x32" in rep.format()
    sub = pack(pred, tmp_path / "bomb-frame.tar.gz")
    assert main(["score", str(sub), "--split", str(tiny_split_dir)]) == 2
    assert "100000x100000" in capsys.readouterr().err


# ---------------------------------------------------------------------------- #29, #28: hostile round two


def _cli(capsys, *argv):
    """(rc, stderr) of the real CLI in this process."""
    rc = main(list(argv))
    return rc, capsys.readouterr().err


def test_a_predictions_member_that_is_a_file_is_refused_in_one_line(bundle, tiny_split_dir, tmp_path, capsys):
    """#29: a bundle whose member `predictions` is a file (then frames under it) gave rc 1 and a traceback."""
    path, _ = bundle
    done = {"x": False}

    def file_then_frames(info, data):
        if info.name == MANIFEST:
            m = json.loads(data)
            m["files"]["predictions"] = {"size": 4, "sha256": "0" * 64}
            yield _file(MANIFEST, json.dumps(m).encode())
            yield _file("predictions", b"file")
            done["x"] = True
            return
        yield info, data

    bad = _rewrite(path, tmp_path / "file.tar.gz", file_then_frames)
    with pytest.raises(TexmorphError, match="member 'predictions' is a file") as e:
        extract(bad, tmp_path / "out")
    assert "member(s) lie below 'predictions', which is a file, not a folder" in str(e.value)
    assert not (tmp_path / "out").exists()
    rc, err = _cli(capsys, "score", str(bad), "--split", str(tiny_split_dir), "--metrics", "mse_ssim")
    assert rc == 2 and err.startswith("texmorph score: error: ") and "Traceback" not in err


class _Zeros(io.RawIOBase):
    """``size`` zero bytes, read in chunks (a bomb without holding it in memory)."""

    def __init__(self, size):
        self.left = size

    def readinto(self, b):
        n = min(len(b), self.left)
        b[:n] = bytes(n)
        self.left -= n
        return n


@pytest.mark.slow
def test_a_bundle_of_zeros_is_refused_from_its_headers_within_what_the_split_needs(
    bundle, tiny_split, tiny_split_dir, tmp_path, capsys
):
    """#29: four 250 MiB members of zeros (1 MB compressed, correct hashes) extracted 1000 MiB before
    refusing; the general limits allow 8 GiB. Against a split, the bound is what it can need."""
    from texmorph.bundle import MAX_TOTAL_BYTES, split_limits

    limits = split_limits(tiny_split)
    assert limits["max_total_bytes"] < 1000 << 20 < MAX_TOTAL_BYTES
    size = 250 << 20
    path, _ = bundle
    with tarfile.open(path) as tar:
        manifest = json.loads(tar.extractfile(MANIFEST).read())
    names = [f"predictions/{p.id}/geometry/{k:03d}.ply" for p in tiny_split.pairs for k in (0, 4)]
    import hashlib

    zero_sha = hashlib.sha256()
    chunk = bytes(1 << 20)
    for _ in range(size >> 20):
        zero_sha.update(chunk)
    for n in names:
        manifest["files"][n] = {"size": size, "sha256": zero_sha.hexdigest()}
    bomb = tmp_path / "zeros.tar.gz"
    with tarfile.open(path) as tin, tarfile.open(bomb, "w:gz", compresslevel=1) as tout:
        data = json.dumps(manifest).encode()
        tout.addfile(_file(MANIFEST, data)[0], io.BytesIO(data))
        for info in tin:
            if info.name != MANIFEST:
                tout.addfile(info, tin.extractfile(info) if info.isreg() else None)
        for n in names:
            info = tarfile.TarInfo(n)
            info.size = size
            tout.addfile(info, _Zeros(size))
    assert bomb.stat().st_size < 8 << 20
    dest = tmp_path / "out"
    with pytest.raises(TexmorphError, match=f"add up to more than {limits['max_total_bytes']} bytes"):
        extract(bomb, dest, **limits)
    assert not dest.exists()  # refused from the headers: nothing written
    rc, err = _cli(capsys, "score", str(bomb), "--split", str(tiny_split_dir), "--metrics", "mse_ssim")
    assert rc == 2 and f"add up to more than {limits['max_total_bytes']} bytes" in err


def test_messages_name_the_bundle_and_pack_hints_at_its_split(tiny_split, tiny_split_dir, tmp_path, capsys):
    """#28: `score BUNDLE` named a temporary folder in its messages; `pack` said `--split ID`."""
    pred = write_valid_predictions(tiny_split, tmp_path / "pred")
    (next(pred.rglob("003.png"))).unlink()
    assert main(["pack", str(pred), "--out", str(tmp_path / "sub.tar.gz")]) == 0
    rc, err = _cli(capsys, "score", str(tmp_path / "sub.tar.gz"), "--split", str(tiny_split_dir))
    assert rc == 2 and f"Predictions {tmp_path / 'sub.tar.gz'} against split 'tiny'" in err
    assert "texmorph-bundle-" not in err and "003.png: missing" in err
    rc = main(["validate", str(tmp_path / "sub.tar.gz"), "--split", str(tiny_split_dir)])
    out = capsys.readouterr().out
    assert rc == 2 and f"Predictions {tmp_path / 'sub.tar.gz'} against" in out and "texmorph-bundle-" not in out
    assert main(["pack", str(pred), "--out", str(tmp_path / "again.tar.gz")]) == 0
    assert f"--split {tiny_split.id}`" in capsys.readouterr().out


def test_the_card_says_what_the_submission_declared(tiny_split, tmp_path):
    """#28: the card's inputs_used said the track's default, whatever the submission declared."""
    pred = write_valid_predictions(tiny_split, tmp_path / "pred")
    m = json.loads((pred / "predictions.json").read_text())
    m["track"] = "multiview"
    m["method"].update(
        inputs=["source_views", "target_views", "source_mesh", "target_mesh"],
        description="Meshes morphed by ARAP.",
        code="https://example.org/code",
    )
    (pred / "predictions.json").write_text(json.dumps(m))
    with tarfile.open(pack(pred, tmp_path / "a.tar.gz")) as tar:
        card = json.loads(tar.extractfile(MANIFEST).read())["card"]
    assert card["inputs_used"].startswith("the input views of A, the input views of B, the ground-truth mesh of A")
    assert card["description"] == "Meshes morphed by ARAP." and card["code"] == "https://example.org/code"
    del m["method"]["inputs"]
    (pred / "predictions.json").write_text(json.dumps(m))
    with tarfile.open(pack(pred, tmp_path / "b.tar.gz")) as tar:
        card = json.loads(tar.extractfile(MANIFEST).read())["card"]
    assert card["inputs_used"].startswith("not declared (the multiview track gives")


def test_score_writes_no_sheets_into_the_submitted_folder(tiny_split, tiny_split_dir, tmp_path, capsys):
    """#28: `score PRED` wrote PRED/sheets/, which then travelled in the bundle."""
    pred = write_valid_predictions(tiny_split, tmp_path / "pred")
    assert main(["score", str(pred), "--split", str(tiny_split_dir), "--metrics", "mse_ssim"]) == 0
    assert (pred / "results.json").is_file() and not (pred / "sheets").exists()
    assert f"{tiny_split.pairs[0].id}.png" in {p.name for p in (tmp_path / "pred-sheets").iterdir()}
    assert f"pictures: {tmp_path / 'pred-sheets'}/" in capsys.readouterr().out
    with tarfile.open(pack(pred, tmp_path / "sub.tar.gz")) as tar:
        assert not any("sheets" in n for n in tar.getnames())
    assert (
        main(
            [
                "score",
                str(pred),
                "--split",
                str(tiny_split_dir),
                "--metrics",
                "mse_ssim",
                "--out",
                str(tmp_path / "elsewhere" / "mine.json"),
            ]
        )
        == 0
    )
    assert (tmp_path / "elsewhere" / "mine-sheets").is_dir() and not (pred / "sheets").exists()
