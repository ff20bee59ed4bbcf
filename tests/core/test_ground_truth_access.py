"""No ground truth reaches a method (issue: fair inputs): a multiview plugin and an external
program that look for the meshes, the part labels, the depth and the evaluation images (by
field, below the capture's root and in every folder above it up to the run folder) find
none; a method that declares the ground-truth meshes and depth gets them, and its row is
marked."""

from __future__ import annotations

import dataclasses
import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from texmorph import MethodSpec
from texmorph.hashing import file_sha256
from texmorph.registry import registry
from texmorph.runner import evaluate

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import gt_snoop  # noqa: E402 - also run as the external program

FOUND: dict[str, dict] = {}


@dataclass(frozen=True)
class SnoopConfig:
    hashes: str = ""  # JSON list of the ground truth's sha256
    stop: str = ""  # the folder up to which the method walks


class Snoop:
    """A multiview method that tries every way to the ground truth it can think of."""

    def __init__(self, spec, config):
        self.spec, self.config = spec, config

    def prepare(self, inputs, workdir, progress):
        hashes = set(json.loads(Path(self.config.hashes).read_text()))
        fields = {f.name: getattr(inputs, f.name) for f in dataclasses.fields(inputs)}
        starts = [str(workdir)]
        for cap in (inputs.source, inputs.target):
            starts += [str(cap.root), *map(str, cap.image_paths)]
        FOUND[inputs.pair_id] = {
            # no stop given: up to the folder that holds the copies (test-method's temporary folder)
            "files": gt_snoop.reachable_truth(
                starts, self.config.stop or str(Path(inputs.source.root).parents[1]), hashes
            ),
            "truth_fields": {
                k: str(v)
                for k, v in fields.items()
                if k in ("source_mesh", "target_mesh", "source_depth", "target_depth") and v is not None
            },
            "endpoints": len(inputs.endpoints),
            "capture_attrs": sorted(
                {
                    a
                    for cap in (inputs.source, inputs.target)
                    for a in ("mesh_path", "parts_path", "depth_paths")
                    if hasattr(cap, a)
                }
            ),
            "meta": sorted({k for cap in (inputs.source, inputs.target) for k in cap.meta}),
            "roots": [str(inputs.source.root), str(inputs.target.root)],
        }

    def render(self, camera, t):
        yy, xx = np.mgrid[0 : camera.height, 0 : camera.width] / camera.height
        alpha = (np.hypot(xx - 0.5, yy - 0.5) < 0.2 + 0.1 * t).astype(np.float32)
        return np.dstack([np.full_like(alpha, 0.5)] * 3 + [alpha])


class Given(Snoop):
    """Declares the ground-truth meshes and depth: it gets them."""

    def prepare(self, inputs, workdir, progress):
        import trimesh

        FOUND[inputs.pair_id] = {
            "mesh_faces": [
                len(trimesh.load(m, process=False, force="mesh").faces)
                for m in (inputs.source_mesh, inputs.target_mesh)
            ],
            "depth_frames": [
                len(json.loads((d / "depth.json").read_text())["frames"])
                for d in (inputs.source_depth, inputs.target_depth)
            ],
            "depth_files": [len(list((d / "depth").glob("*.png"))) for d in (inputs.source_depth, inputs.target_depth)],
            "under_stage": all(
                str(p).startswith(str(workdir.parent.parent / "inputs"))
                for p in (inputs.source_mesh, inputs.target_mesh, inputs.source_depth)
            ),
        }


SNOOP = MethodSpec(
    id="gt-snoop",
    name="GT snoop",
    version="1",
    description="looks for ground truth",
    track="multiview",
    implementation=f"{__name__}:Snoop",
    config=SnoopConfig,
)
GIVEN = MethodSpec(
    id="gt-given",
    name="GT given",
    version="1",
    description="declares the ground truth",
    track="multiview",
    implementation=f"{__name__}:Given",
    config=SnoopConfig,
    inputs=("source_views", "target_views", "source_mesh", "target_mesh", "source_depth", "target_depth"),
)


@pytest.fixture()
def truth_hashes(test_split, tmp_path) -> Path:
    """The sha256 of every ground-truth file of the split: truth/ and the evaluation images."""
    root = Path(test_split.root)
    files = [
        f
        for p in test_split.pairs
        for sub in ("truth", "eval")
        for f in (root / p.id / sub).rglob("*")
        if f.is_file() and f.name != "cameras.json"
    ]
    assert any(f.name == "mesh.obj" for f in files) and any(f.name == "parts.json" for f in files)
    assert any("depth" in f.parts for f in files) and any(f.suffix == ".png" and "eval" in f.parts for f in files)
    path = tmp_path / "hashes.json"
    path.write_text(json.dumps(sorted({file_sha256(f) for f in files})))
    return path


@pytest.fixture()
def registered():
    for s in (SNOOP, GIVEN):
        registry.methods.add(s)
    FOUND.clear()
    yield
    for s in (SNOOP, GIVEN):
        registry.methods.remove(s.id)


def test_an_in_process_method_reaches_no_ground_truth(test_split, truth_hashes, tmp_path, registered):
    out = tmp_path / "out"
    res = evaluate(
        SNOOP,
        test_split,
        out,
        registry.metric_specs(["mse_ssim"]),
        {"hashes": str(truth_hashes), "stop": str(out)},
        show_progress=False,
    )
    assert not res.failed and set(FOUND) == {p.id for p in test_split.pairs}
    for pid, seen in FOUND.items():
        assert seen["files"] == [], (pid, seen["files"])
        assert seen["truth_fields"] == {} and seen["endpoints"] == 0
        assert seen["capture_attrs"] == []  # a Capture has no ground-truth fields at all
        assert set(seen["meta"]) <= {"category", "kind", "licence", "attribution"}  # no seed, generator, pose
        assert all(str(out) in r and str(test_split.root) not in r for r in seen["roots"])
    # the copies are gone once the pair ran; the run records what the method declared
    assert not (out / SNOOP.id / test_split.id / "inputs").exists() or not any(
        (out / SNOOP.id / test_split.id / "inputs").iterdir()
    )
    assert res.results["method"]["inputs"] == ["source_views", "target_views"]
    # a second pair after a first that was scored: the run folder holds sheets now, still no GT files
    FOUND.clear()
    evaluate(
        SNOOP,
        test_split,
        out,
        registry.metric_specs(["mse_ssim"]),
        {"hashes": str(truth_hashes), "stop": str(out)},
        show_progress=False,
        force=True,
    )
    assert all(seen["files"] == [] for seen in FOUND.values())


def test_test_method_stages_the_inputs_too(test_split, truth_hashes, tmp_path, registered):
    from texmorph.conformance import check_method

    checks = check_method(SNOOP, test_split, overrides={"hashes": str(truth_hashes)}, order_check=False)
    assert all(c.status != "fail" for c in checks), checks
    seen = FOUND[test_split.pairs[0].id]
    assert seen["files"] == [] and seen["truth_fields"] == {}
    assert all(str(test_split.root) not in r for r in seen["roots"])


def test_an_external_program_reaches_no_ground_truth(test_split, truth_hashes, tmp_path, registered):
    from texmorph.external import load_method_file

    out, report = tmp_path / "out", tmp_path / "snoop.jsonl"
    toml = tmp_path / "snoop.toml"
    toml.write_text(f'''id = "gt-snoop-external"
track = "multiview"
[run]
python = "{sys.executable}"
command = ["{{python}}", "{HERE / "gt_snoop.py"}", "{{task}}"]
timeout_s = 120
env = {{ SNOOP_HASHES = "{truth_hashes}", SNOOP_STOP = "{out}", SNOOP_REPORT = "{report}" }}
''')
    spec = load_method_file(toml)
    res = evaluate(spec, test_split, out, registry.metric_specs(["mse_ssim"]), show_progress=False)
    assert not res.failed, res.results["per_pair"]
    lines = [json.loads(ln) for ln in report.read_text().splitlines()]
    assert {ln["pair"] for ln in lines} == {p.id for p in test_split.pairs}
    for ln in lines:
        assert ln["found"] == [], ln
        assert sorted(p.name for p in Path(ln["input"]).iterdir()) == ["eval", "source", "target"]


def test_a_method_that_declares_the_ground_truth_gets_it_and_its_row_is_marked(test_split, tmp_path, registered):
    from texmorph_testing import texmorph_cli

    out = tmp_path / "out"
    res = evaluate(GIVEN, test_split, out, registry.metric_specs(["mse_ssim"]), show_progress=False)
    assert not res.failed
    for pid, got in FOUND.items():
        assert min(got["mesh_faces"]) > 100, (pid, got)
        assert got["depth_frames"] == got["depth_files"] == [8, 8] and got["under_stage"]
    assert "source_mesh" in res.results["method"]["inputs"] and "target_depth" in res.results["method"]["inputs"]
    table = texmorph_cli("leaderboard", str(out))
    assert table.returncode == 0, table.stderr
    row = next(ln for ln in table.stdout.splitlines() if "GT given" in ln or "gt-given" in ln)
    assert "†" in row, table.stdout


def test_depth_alone_marks_the_row(tmp_path):
    """A declared ground-truth depth marks a row as a declared mesh does."""
    from texmorph.method import GROUND_TRUTH_INPUTS
    from texmorph_leaderboard.tables import MESH_INPUTS

    assert set(MESH_INPUTS) == set(GROUND_TRUTH_INPUTS)


def test_a_split_of_format_1_is_refused_with_the_command_that_rebuilds_it(tiny_split_dir, tmp_path):
    import shutil

    from texmorph import TexmorphError
    from texmorph.types import Split

    old = tmp_path / "old"
    shutil.copytree(tiny_split_dir, old)
    doc = json.loads((old / "split.json").read_text())
    doc["format_version"] = 1
    (old / "split.json").write_text(json.dumps(doc))
    with pytest.raises(
        TexmorphError, match=r"format_version 1 keeps the ground truth.*texmorph build --split tiny --force"
    ):
        Split.load(old)


@dataclass(frozen=True)
class TamperConfig:
    target: str = ""  # a ground-truth file to overwrite with the method's own frame


class Tamper(Snoop):
    """Overwrites a ground-truth image of the split with its own frame while it runs (the
    attack of a program that then scores 100 dB against its own answers)."""

    def prepare(self, inputs, workdir, progress):
        from texmorph.imageio import write_rgba

        cam = next(iter(inputs.cameras.values()))
        write_rgba(Path(self.config.target), self.render(cam, 1.0))


TAMPER = MethodSpec(
    id="gt-tamper",
    name="GT tamper",
    version="1",
    description="overwrites the ground truth",
    track="multiview",
    implementation=f"{__name__}:Tamper",
    config=TamperConfig,
)


def test_ground_truth_changed_while_a_method_ran_is_not_scored(test_split, tmp_path):
    import shutil

    from texmorph import TexmorphError
    from texmorph.types import Split

    root = tmp_path / "split"
    shutil.copytree(test_split.root, root)  # copies: the session's split (and its cache) stay intact
    split = Split.load(root)
    pair = split.pairs[0]
    cid = next(iter(pair.cameras))
    victim = pair.gt_target[cid]
    with pytest.raises(
        TexmorphError,
        match=rf"ground truth .* changed while the run was going .*"
        rf"{pair.id}/eval/target/{cid}.png \(changed\)",
    ):
        evaluate(
            TAMPER,
            split,
            tmp_path / "out",
            registry.metric_specs(["mse_ssim"]),
            {"target": str(victim)},
            show_progress=False,
            pairs=[pair.id],
        )
    assert not (tmp_path / "out" / TAMPER.id / split.id / "results.json").exists()
