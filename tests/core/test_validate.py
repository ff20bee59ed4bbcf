"""Submission validation: every problem reported at once, nothing written."""

import json
import os
import shutil

import numpy as np
from PIL import Image

from texmorph.cli import main
from texmorph.imageio import write_rgba
from texmorph.validate import validate_predictions


def write_valid_predictions(split, root, frame=None):
    """A complete, valid submission: the cross-fade written by hand."""
    root.mkdir(parents=True, exist_ok=True)
    (root / "predictions.json").write_text(
        json.dumps(
            {
                "format": "texmorph-predictions",
                "format_version": 1,
                "split": split.id,
                "times": list(split.times),
                "track": "image-pair",
                "method": {"id": "handmade", "name": "Hand-made"},
            }
        )
    )
    for pair in split.pairs:
        for cid in pair.cameras:
            for k in range(split.K):
                img = frame if frame is not None else np.full((*split.resolution[::-1], 4), 0.5, np.float32)
                write_rgba(root / pair.id / cid / f"{k:03d}.png", img)
    return root


def test_valid_submission_passes(tiny_split, tmp_path):
    rep = validate_predictions(write_valid_predictions(tiny_split, tmp_path / "pred"), tiny_split)
    assert rep.ok, rep.format()
    assert not rep.warnings


def test_every_problem_in_one_report(tiny_split, tmp_path):
    pred = write_valid_predictions(tiny_split, tmp_path / "pred")
    p0, p1 = tiny_split.pairs
    c0 = list(p0.cameras)[0]
    d = pred / p0.id / c0
    # missing frame
    (d / "004.png").unlink()
    # wrong size
    write_rgba(d / "001.png", np.zeros((16, 16, 4)))
    # not a PNG, named .png
    (d / "002.png").write_bytes(b"GIF89a not really an image")
    # truncated PNG
    data = (d / "003.png").read_bytes()
    (d / "003.png").write_bytes(data[: len(data) // 2])
    # 16-bit PNG and palette PNG in the other camera
    c1 = list(p0.cameras)[1]
    Image.fromarray(np.zeros((32, 32), np.uint16)).save(pred / p0.id / c1 / "000.png")
    Image.fromarray(np.zeros((32, 32, 3), np.uint8)).convert("P").save(pred / p0.id / c1 / "001.png")
    import cv2  # Pillow cannot write 16-bit RGBA; it also reads it back as 8-bit, hiding the problem

    cv2.imwrite(str(pred / p0.id / c1 / "002.png"), np.zeros((32, 32, 4), np.uint16))
    # extra frame beyond K, unknown camera, unknown pair, bad id
    write_rgba(pred / p1.id / list(p1.cameras)[0] / "005.png", np.zeros((32, 32, 4)))
    (pred / p1.id / "ring-99").mkdir()
    (pred / "other-pair").mkdir()
    (pred / "Bad Name").mkdir()
    # a link escaping the folder
    outside = tmp_path / "outside.png"
    write_rgba(outside, np.zeros((32, 32, 4)))
    f = pred / p1.id / list(p1.cameras)[1] / "000.png"
    f.unlink()
    os.symlink(outside, f)
    # wrong times
    m = json.loads((pred / "predictions.json").read_text())
    m["times"] = [0, 0.5, 1]
    (pred / "predictions.json").write_text(json.dumps(m))

    rep = validate_predictions(pred, tiny_split)
    text = rep.format()
    expected = [
        f"{p0.id}/{c0}/004.png: missing",
        f"{p0.id}/{c0}/001.png: size 16x16 (from the PNG header, not decoded), expected 32x32",
        f"{p0.id}/{c0}/002.png: not a PNG file",
        f"{p0.id}/{c0}/003.png: PNG cannot be decoded",
        f"{p0.id}/{c1}/000.png: 16-bit PNG",
        f"{p0.id}/{c1}/001.png: palette PNG",
        f"{p0.id}/{c1}/002.png: 16-bit PNG",
        "005.png: unexpected file",
        "unknown camera 'ring-99'",
        "unknown pair 'other-pair'",
        "unexpected entry 'Bad Name'",
        "points outside the predictions folder",
        "times must equal",
    ]
    for e in expected:
        assert e in text, f"{e!r} not reported in:\n{text}"
    assert len(rep.errors) == len(expected)


def test_transparent_frames_are_valid_but_warned(tiny_split, tmp_path):
    pred = write_valid_predictions(tiny_split, tmp_path / "pred", frame=np.zeros((32, 32, 4), np.float32))
    rep = validate_predictions(pred, tiny_split)
    assert rep.ok
    assert "entirely transparent" in rep.warnings[0]


def test_rgb_frames_need_a_declared_background(tiny_split, tmp_path):
    pred = write_valid_predictions(tiny_split, tmp_path / "pred")
    pair = tiny_split.pairs[0]
    Image.fromarray(np.full((32, 32, 3), 200, np.uint8)).save(pred / pair.id / "ring-00" / "000.png")
    rep = validate_predictions(pred, tiny_split)
    assert any("declares no 'background'" in e for e in rep.errors)
    m = json.loads((pred / "predictions.json").read_text())
    m["background"] = [1, 1, 1]
    (pred / "predictions.json").write_text(json.dumps(m))
    assert validate_predictions(pred, tiny_split).ok


def test_bad_manifest_fields(tiny_split, tmp_path):
    pred = write_valid_predictions(tiny_split, tmp_path / "pred")
    (pred / "predictions.json").write_text(
        json.dumps(
            {
                "format": "x",
                "format_version": 9,
                "split": "other",
                "times": list(tiny_split.times),
                "track": "2d",
                "method": {"id": "Bad"},
            }
        )
    )
    text = validate_predictions(pred, tiny_split).format()
    for e in [
        "'format' must be 'texmorph-predictions'",
        "format_version 9",
        "split is 'other'",
        "track must be",
        "method.id must be",
    ]:
        assert e in text
    (pred / "predictions.json").write_text("{not json")
    assert "not valid JSON" in validate_predictions(pred, tiny_split).format()


def test_score_cli_rejects_and_writes_nothing(tiny_split_dir, tiny_split, tmp_path, capsys):
    pred = write_valid_predictions(tiny_split, tmp_path / "pred")
    shutil.rmtree(pred / tiny_split.pairs[0].id)
    before = sorted(p.relative_to(pred) for p in pred.rglob("*"))
    rc = main(["score", str(pred), "--split", str(tiny_split_dir)])
    err = capsys.readouterr().err
    assert rc == 2
    assert "folder missing" in err and "1 problem(s)" in err
    assert sorted(p.relative_to(pred) for p in pred.rglob("*")) == before


def _manifest_with(pred, text_patch):
    path = pred / "predictions.json"
    path.write_text(text_patch(path.read_text()))


def test_degenerate_numbers_in_the_manifest_are_refused(tiny_split, tmp_path):
    """Times that would silently drop a pair from the Time mean, and numbers that crash a parser."""
    p0, p1 = (p.id for p in tiny_split.pairs)
    cases = {
        "infinite": (f'"{p0}": Infinity', "Infinity is not a number a submission may report"),
        "nan": (f'"{p0}": NaN', "NaN is not a number a submission may report"),
        "overflowing float": (f'"{p0}": 1e999', "the number 1e999 is beyond the range of a double"),
        "absurd": (f'"{p0}": 1e12', "finite seconds in [0, 2.592e+06] (30 days)"),
        "negative": (f'"{p0}": -1', f"{p0}: -1"),
        "5000 digits": (f'"{p0}": 1' + "0" * 5000, "has 5001 digits; no field takes more than 18"),
        "boolean": (f'"{p0}": true', f"{p0}: True"),
        "unknown pair": (f'"{p0}": 1.5, "no-such-pair": 2', "names pairs that are not in split 'tiny': no-such-pair"),
    }
    for name, (entry, message) in cases.items():
        pred = write_valid_predictions(tiny_split, tmp_path / name.replace(" ", "-"))
        _manifest_with(pred, lambda s, entry=entry: s[:-1] + ', "seconds_per_pair": {' + entry + "}}")
        rep = validate_predictions(pred, tiny_split)
        assert not rep.ok and any(message in e for e in rep.errors), (name, rep.errors)
    pred = write_valid_predictions(tiny_split, tmp_path / "fine")
    _manifest_with(pred, lambda s: s[:-1] + f', "seconds_per_pair": {{"{p0}": 12.5, "{p1}": 0}}}}')
    assert validate_predictions(pred, tiny_split).ok


def test_a_huge_integer_elsewhere_is_refused_not_a_crash(tiny_split_dir, tiny_split, tmp_path, capsys):
    pred = write_valid_predictions(tiny_split, tmp_path / "pred")
    _manifest_with(pred, lambda s: s.replace('"format_version": 1', '"format_version": ' + "9" * 5000))
    rep = validate_predictions(pred, tiny_split)
    assert not rep.ok and "has 5000 digits" in rep.format()
    rc = main(["score", str(pred), "--split", str(tiny_split_dir)])
    assert rc != 0 and "has 5000 digits" in capsys.readouterr().err
    assert not (pred / "results.json").exists()


def test_declared_inputs_are_checked_against_the_known_inputs_and_the_track(tiny_split, tmp_path):
    pred = write_valid_predictions(tiny_split, tmp_path / "pred")
    doc = json.loads((pred / "predictions.json").read_text())

    def with_inputs(inputs, track="image-pair"):
        (pred / "predictions.json").write_text(
            json.dumps({**doc, "track": track, "method": {**doc["method"], "inputs": inputs}})
        )
        return validate_predictions(pred, tiny_split)

    assert with_inputs(["endpoints"]).ok
    assert with_inputs(["source_views", "target_views", "source_mesh", "target_mesh"], "multiview").ok
    text = with_inputs(["source_views", "gt_depth"], "multiview").format()
    assert "method.inputs must be a list of the inputs the method used" in text and "'gt_depth'" in text
    assert "'source_mesh'" in text  # what is available
    assert "only the image-pair track may use" in with_inputs(["endpoints"], "multiview").format()
    assert not with_inputs("endpoints").ok  # a string, not a list


def test_an_overflowing_number_in_the_method_config_is_refused_at_validation(
    tiny_split_dir, tiny_split, tmp_path, capsys
):
    """#29: 1e999 in method.config passed validation, then `score` failed with rc 3 writing the results."""
    pred = write_valid_predictions(tiny_split, tmp_path / "pred")
    _manifest_with(pred, lambda s: s.replace('"name": "Hand-made"}', '"name": "Hand-made", "config": {"lr": 1e999}}'))
    rep = validate_predictions(pred, tiny_split)
    assert not rep.ok and "the number 1e999 is beyond the range of a double" in rep.format()
    assert main(["score", str(pred), "--split", str(tiny_split_dir), "--metrics", "mse_ssim"]) == 2
    assert "1e999" in capsys.readouterr().err and not (pred / "results.json").exists()


def test_the_card_fields_of_the_method_are_text_of_bounded_length(tiny_split, tmp_path):
    pred = write_valid_predictions(tiny_split, tmp_path / "pred")
    doc = json.loads((pred / "predictions.json").read_text())

    def with_method(**fields):
        (pred / "predictions.json").write_text(json.dumps({**doc, "method": {**doc["method"], **fields}}))
        return validate_predictions(pred, tiny_split)

    assert with_method(
        description="Optical flow, both ends warped to t.",
        paper="https://arxiv.org/abs/0000.00000",
        code="https://example.org/code",
        license="MIT",
        url=None,
    ).ok
    text = with_method(description="x" * 5000, paper=["not", "text"]).format()
    assert "method.description must be text of at most 4000 characters, got 5000 characters" in text
    assert "method.paper must be text of at most 500 characters, got list" in text
