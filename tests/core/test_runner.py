"""`texmorph eval`: resume, failing pairs, no silent overwrite, config identity."""

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from texmorph import MethodSpec, TexmorphError
from texmorph.registry import registry
from texmorph.runner import evaluate

PREPARED: list[str] = []


@dataclass(frozen=True)
class FlakyConfig:
    fail_on: str = ""  # pair id whose prepare raises
    grey: float = 0.5


class Flaky:
    """A real (if dull) multiview method: a grey disc that grows with t."""

    def __init__(self, spec, config):
        self.config = config

    def prepare(self, inputs, workdir, progress):
        PREPARED.append(inputs.pair_id)
        assert inputs.source is not None and not inputs.endpoints  # multiview: no GT endpoints
        if inputs.pair_id == self.config.fail_on:
            raise RuntimeError(f"cannot morph {inputs.pair_id}")
        progress(1, 1, "ready")

    def render(self, camera, t):
        yy, xx = np.mgrid[0 : camera.height, 0 : camera.width] / camera.height
        alpha = (np.hypot(xx - 0.5, yy - 0.5) < 0.2 + 0.1 * t).astype(np.float32)
        return np.dstack([np.full_like(alpha, self.config.grey)] * 3 + [alpha])


SPEC = MethodSpec(
    id="flaky-test",
    name="Flaky",
    version="1",
    description="test method",
    track="multiview",
    implementation=f"{__name__}:Flaky",
    config=FlakyConfig,
)


def _flaky_spec(method_id: str, impl: str) -> MethodSpec:
    """A test method of this module (``impl``, a class name) with Flaky's config, under ``method_id``."""
    return MethodSpec(
        id=method_id,
        name=method_id,
        version="1",
        description="",
        track="multiview",
        implementation=f"{__name__}:{impl}",
        config=FlakyConfig,
    )


@pytest.fixture(autouse=True)
def registered():
    registry.methods.add(SPEC)
    PREPARED.clear()
    yield
    registry.methods.remove(SPEC.id)


def metrics():
    return registry.metric_specs(["mse_ssim", "ei", "seconds"])


def test_failing_pair_is_recorded_and_the_rest_runs_then_resume(tiny_split, tmp_path):
    out = evaluate(SPEC, tiny_split, tmp_path, metrics(), {"fail_on": "disc-square"}, show_progress=False)
    assert out.failed == ["disc-square"]
    per = out.results["per_pair"]
    assert "RuntimeError: cannot morph disc-square" in per["disc-square"]["error"]
    assert set(per["square-disc"]) >= {"mse_ssim", "ei", "seconds"}
    assert out.results["pairs_failed"] == ["disc-square"]
    assert out.results["aggregate"]["mse_ssim"] == per["square-disc"]["mse_ssim"]
    assert PREPARED == ["disc-square", "square-disc"]

    # A run with the same config resumes: the finished pair is not recomputed, the failed one is retried
    # (and fails again, since the config is the same).
    PREPARED.clear()
    again = evaluate(SPEC, tiny_split, tmp_path, metrics(), {"fail_on": "disc-square"}, show_progress=False)
    assert PREPARED == ["disc-square"] and again.resumed == ["square-disc"]
    assert again.write_status == "unchanged"


def test_interrupted_pair_leaves_no_finished_looking_output(tiny_split, tmp_path):
    class Interrupt(Flaky):
        calls = 0

        def render(self, camera, t):
            Interrupt.calls += 1
            if Interrupt.calls == 7:
                raise KeyboardInterrupt
            return super().render(camera, t)

    spec = _flaky_spec("interrupt-test", "Flaky")
    import texmorph.method as m

    orig = m.MethodSpec.build
    m.MethodSpec.build = lambda self, config=None: Interrupt(self, config or self.make_config())
    try:
        with pytest.raises(KeyboardInterrupt):
            evaluate(spec, tiny_split, tmp_path, metrics(), show_progress=False)
    finally:
        m.MethodSpec.build = orig
    pred = tmp_path / "interrupt-test" / "tiny" / "predictions"
    assert not (pred / "disc-square").exists()  # 7 < 2 cameras x 5 times: first pair unfinished
    assert not list(pred.glob(".*partial"))
    PREPARED.clear()
    out = evaluate(spec, tiny_split, tmp_path, metrics(), show_progress=False)
    assert not out.failed and PREPARED == ["disc-square", "square-disc"]


def test_other_config_is_refused_unless_forced(tiny_split, tmp_path):
    evaluate(SPEC, tiny_split, tmp_path, metrics(), show_progress=False)
    with pytest.raises(TexmorphError, match="holds a run with a different config .*--force"):
        evaluate(SPEC, tiny_split, tmp_path, metrics(), {"grey": "0.7"}, show_progress=False)
    res = tmp_path / "flaky-test" / "tiny" / "results.json"
    first = json.loads(res.read_text())
    out = evaluate(SPEC, tiny_split, tmp_path, metrics(), {"grey": "0.7"}, force=True, show_progress=False)
    assert out.results["method"]["config"]["grey"] == 0.7
    assert "previous results kept as results.previous-" in out.write_status
    kept = [p for p in res.parent.glob("results.previous-*.json")]
    assert len(kept) == 1 and json.loads(kept[0].read_text())["aggregate"] == first["aggregate"]


def test_bad_frames_are_reported_with_the_expected_shape(tiny_split, tmp_path):
    class Wrong(Flaky):
        def render(self, camera, t):
            return np.zeros((camera.height, camera.width, 3))

    import texmorph.method as m

    orig = m.MethodSpec.build
    m.MethodSpec.build = lambda self, config=None: Wrong(self, config or self.make_config())
    try:
        out = evaluate(SPEC, tiny_split, tmp_path, metrics(), show_progress=False)
    finally:
        m.MethodSpec.build = orig
    assert all(
        "rendered shape [32, 32, 3]" in v["error"] and "expected [32, 32, 4]" in v["error"]
        for v in out.results["per_pair"].values()
    )


def _rehash(root: Path) -> None:
    from texmorph.splits import hash_split_folder

    doc = json.loads((root / "split.json").read_text())
    doc["sha256"] = hash_split_folder(root)
    (root / "split.json").write_text(json.dumps(doc))


def test_image_pair_methods_skip_pairs_without_endpoints(tiny_split_dir, tmp_path):
    import shutil

    from texmorph.types import Split

    root = tmp_path / "split"
    shutil.copytree(tiny_split_dir, root)
    (root / "square-disc" / "eval" / "target" / "ring-01.png").unlink()  # like a phone pair
    _rehash(root)  # a split built that way, not one damaged after its build
    split = Split.load(root)
    out = evaluate(registry.method("crossfade"), split, tmp_path / "runs", metrics(), show_progress=False)
    assert not out.failed
    assert "need both endpoint images" in out.results["per_pair"]["square-disc"]["skipped"]
    assert "mse_ssim" in out.results["per_pair"]["disc-square"]
    assert out.results["aggregate"]["mse_ssim"] == out.results["per_pair"]["disc-square"]["mse_ssim"]


def test_one_metric_only_prints_its_table(tiny_split, tmp_path, capsys):
    """`--metrics ei` (exactly one column) used to crash the report after results.json was written."""
    from texmorph.report import results_table

    out = evaluate(
        registry.method("crossfade"), tiny_split, tmp_path / "runs", registry.metric_specs(["ei"]), show_progress=False
    )
    text = results_table(out.results, registry.metric_specs(["ei"]))
    assert "EI ↓" in text and f"mean ({len(tiny_split.pairs)} pairs)" in text


class _Picky:
    def __init__(self, spec, config):
        raise ValueError("strength must be below 1")


def test_a_config_the_method_refuses_fails_once_at_start_and_writes_nothing(tiny_split, tmp_path):
    spec = MethodSpec(
        id="picky", name="P", version="0", description="", track="multiview", implementation=f"{__name__}:_Picky"
    )
    with pytest.raises(TexmorphError, match="cannot be built with config .*ValueError: strength must be below 1"):
        evaluate(spec, tiny_split, tmp_path / "runs", registry.metric_specs(["ei"]), show_progress=False)
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").rglob("*.json"))


def test_a_read_only_data_folder_is_a_message_not_a_traceback(tmp_path, capsys):
    import os

    from texmorph.cli import main

    if os.geteuid() == 0:
        ro = Path("/sys/texmorph-data")  # refused even to root (EPERM), like a read-only mount
    else:
        (tmp_path / "ro").mkdir()
        (tmp_path / "ro").chmod(0o555)
        ro = tmp_path / "ro" / "data"
    rc = main(["build", "--split", "test", "--data-dir", str(ro), "--no-progress"])
    err = capsys.readouterr().err
    assert rc == 2 and "cannot write" in err and "--data-dir or TEXMORPH_HOME" in err, err
    assert "Traceback" not in err


def test_provenance_in_run_json_does_not_block_a_resume_but_a_damaged_one_says_so(tiny_split, tmp_path):
    spec = registry.method("crossfade")
    metrics = registry.metric_specs(["ei"])
    out = evaluate(spec, tiny_split, tmp_path / "runs", metrics, show_progress=False)
    ident = out.results_path.parent / "run.json"
    doc = json.loads(ident.read_text())
    doc["method"]["package"] = {"name": "texmorph", "version": "0.0.1-older"}  # another install, same science
    ident.write_text(json.dumps(doc))
    again = evaluate(spec, tiny_split, tmp_path / "runs", metrics, show_progress=False)
    assert set(again.resumed) == {p.id for p in tiny_split.pairs}
    ident.write_text("{not json")
    with pytest.raises(TexmorphError, match="run.json damaged.*--force"):
        evaluate(spec, tiny_split, tmp_path / "runs", metrics, show_progress=False)
    evaluate(spec, tiny_split, tmp_path / "runs", metrics, show_progress=False, force=True)  # --force recovers


def test_resume_checks_the_frames_of_finished_pairs_and_redoes_what_changed(tiny_split, tmp_path, capsys):
    first = evaluate(SPEC, tiny_split, tmp_path, metrics(), show_progress=False)
    pred = first.results_path.parent / "predictions"
    status = json.loads((first.results_path.parent / "pairs" / "disc-square.json").read_text())
    assert len(status["frames_sha256"]) == len(tiny_split.pair("disc-square").cameras) * tiny_split.K
    frame = pred / "disc-square" / "ring-00" / "002.png"
    original = frame.read_bytes()
    frame.write_bytes(original[: len(original) // 2])  # truncated, as by a killed concurrent writer
    (pred / "square-disc" / "ring-01" / "004.png").unlink()
    PREPARED.clear()
    again = evaluate(SPEC, tiny_split, tmp_path, metrics(), show_progress=False)
    err = capsys.readouterr().err
    assert "pair disc-square: 1 frame(s) missing or changed since they were written (ring-00/002.png)" in err
    assert "pair square-disc: 1 frame(s) missing or changed" in err
    assert sorted(PREPARED) == ["disc-square", "square-disc"] and again.resumed == []
    assert frame.read_bytes() == original
    for k in ("mse_ssim", "ei"):  # rendered again, scored as before (seconds are remeasured)
        assert again.results["aggregate"][k] == first.results["aggregate"][k]


def test_a_damaged_split_is_refused_before_anything_runs(tiny_split_dir, tmp_path):
    import shutil

    from texmorph.types import Split

    root = tmp_path / "split"
    shutil.copytree(tiny_split_dir, root)
    gt = root / "disc-square" / "eval" / "target" / "ring-01.png"
    gt.write_bytes(gt.read_bytes()[:-20])
    with pytest.raises(TexmorphError, match="does not match its recorded sha256") as e:
        evaluate(SPEC, Split.load(root), tmp_path / "runs", metrics(), show_progress=False)
    assert PREPARED == [] and not (tmp_path / "runs").exists()
    assert "texmorph build --split tiny --force" in str(e.value)


def test_verify_command_checks_a_run_folder(tiny_split, tiny_split_dir, tmp_path, capsys):
    from texmorph.cli import main

    out = evaluate(SPEC, tiny_split, tmp_path, metrics(), show_progress=False)
    run = out.results_path.parent
    assert main(["verify", str(run), "--split", str(tiny_split_dir)]) == 0
    assert "disc-square: ok (hashes)" in capsys.readouterr().out
    (run / "predictions" / "square-disc" / "ring-00" / "001.png").write_bytes(b"not a png")
    assert main(["verify", str(run), "--split", str(tiny_split_dir)]) == 1
    text = capsys.readouterr().out
    assert "square-disc: 1 file(s) missing or changed: ring-00/001.png" in text and "disc-square: ok" in text
    assert main(["verify", str(tiny_split_dir)]) == 0


def test_a_second_writer_of_the_same_run_folder_is_refused(tiny_split, tmp_path):
    import subprocess
    import sys
    import time as _time

    from texmorph.runner import run_dir

    root = run_dir(tmp_path, SPEC.id, tiny_split.id)
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            (
                "import fcntl, os, sys, time\n"
                f"os.makedirs({str(root)!r}, exist_ok=True)\n"
                f"f = open({str(root / '.lock')!r}, 'a+'); fcntl.flock(f, fcntl.LOCK_EX)\n"
                "f.seek(0); f.truncate(); f.write(f'pid {os.getpid()} since now'); f.flush()\n"
                "print('locked', flush=True); time.sleep(60)\n"
            ),
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(TexmorphError, match=rf"being written by another `texmorph eval` \(pid {holder.pid} since"):
            evaluate(SPEC, tiny_split, tmp_path, metrics(), show_progress=False)
    finally:
        holder.kill()
        holder.wait()
    _time.sleep(0.1)
    out = evaluate(SPEC, tiny_split, tmp_path, metrics(), show_progress=False)  # the lock died with its holder
    assert not out.failed


def test_a_run_whose_record_lacks_only_the_declared_inputs_resumes_and_a_new_version_is_named(tiny_split, tmp_path):
    # run folders written before method records carried `inputs` stay resumable: what a method
    # declares it used is description, not what its frames depend on (the config holds inputs_used)
    evaluate(SPEC, tiny_split, tmp_path, metrics(), show_progress=False)
    ident = tmp_path / "flaky-test" / "tiny" / "run.json"
    doc = json.loads(ident.read_text())
    assert doc["method"]["inputs"] == list(SPEC.inputs)
    del doc["method"]["inputs"]
    ident.write_text(json.dumps(doc))
    out = evaluate(SPEC, tiny_split, tmp_path, metrics(), show_progress=False)
    assert not out.failed
    # a different version is refused, and the message says which field of the method record differs
    doc["method"]["version"] = "0"
    ident.write_text(json.dumps(doc))
    with pytest.raises(TexmorphError, match=r"a different method \(version of the method record\)"):
        evaluate(SPEC, tiny_split, tmp_path, metrics(), show_progress=False)


FAIL_ONCE: set[str] = set()


class FailsOnce(Flaky):
    """Fails each pair of FAIL_ONCE the first time it is prepared (a crash that a retry fixes)."""

    def prepare(self, inputs, workdir, progress):
        if inputs.pair_id in FAIL_ONCE:
            FAIL_ONCE.discard(inputs.pair_id)
            raise RuntimeError(f"transient failure on {inputs.pair_id}")
        super().prepare(inputs, workdir, progress)


def test_a_retry_of_failed_pairs_updates_the_results_without_keeping_a_previous_file(tiny_split, tmp_path):
    spec = _flaky_spec("fails-once", "FailsOnce")
    FAIL_ONCE.add("disc-square")
    first = evaluate(spec, tiny_split, tmp_path, metrics(), show_progress=False)
    assert first.failed == ["disc-square"]
    again = evaluate(spec, tiny_split, tmp_path, metrics(), show_progress=False)
    assert again.failed == [] and again.resumed == ["square-disc"] and again.write_status == "updated"
    res = again.results_path
    assert list(res.parent.glob("results.previous-*")) == [], "same science: the retry must not keep a previous file"
    assert json.loads(res.read_text())["pairs_failed"] == []
    forced = evaluate(spec, tiny_split, tmp_path, metrics(), {"grey": "0.6"}, force=True, show_progress=False)
    assert "previous results kept" in forced.write_status and len(list(res.parent.glob("results.previous-*"))) == 1


class Resumes(Flaky):
    """Saves its 'training' in the work folder and fails on the first attempt at a pair (an interruption after
    training); on the next, finds it there and says how long it took (``reused_seconds``), as SemMorph3D does."""

    TRAINING_SECONDS = 1000.0

    def prepare(self, inputs, workdir, progress):
        done = Path(workdir) / "trained.json"
        self.reused = done.is_file()
        if not self.reused:
            done.write_text(json.dumps({"seconds": self.TRAINING_SECONDS}))
            raise RuntimeError("interrupted after training")
        super().prepare(inputs, workdir, progress)

    def summary(self):
        return {"reused_seconds": self.TRAINING_SECONDS if self.reused else 0.0, "resumed_training": self.reused}


def test_a_resumed_pair_costs_the_work_it_reused(tiny_split, tmp_path):
    from texmorph.runner import pair_seconds

    spec = _flaky_spec("resumes-test", "Resumes")
    first = evaluate(spec, tiny_split, tmp_path, metrics(), show_progress=False)
    assert sorted(first.failed) == sorted(p.id for p in tiny_split.pairs)
    again = evaluate(spec, tiny_split, tmp_path, metrics(), show_progress=False)
    assert again.failed == []
    root = again.results_path.parent
    for p in tiny_split.pairs:
        status = json.loads((root / "pairs" / f"{p.id}.json").read_text())
        assert status["seconds"] < 60  # this attempt's own wall time stays in the pair's status
        cost = again.results["per_pair"][p.id]["seconds"]
        assert cost == pytest.approx(status["seconds"] + Resumes.TRAINING_SECONDS)
        assert again.results["method_reports"][p.id]["reused_seconds"] == Resumes.TRAINING_SECONDS
    manifest = json.loads((root / "predictions" / "predictions.json").read_text())
    assert all(s > Resumes.TRAINING_SECONDS for s in manifest["seconds_per_pair"].values())
    # what a report may say is checked: only a finite, non-negative number adds
    for bad in (-5, float("inf"), float("nan"), 1e12, "100", True, None):
        assert pair_seconds({"seconds": 2.0, "report": {"reused_seconds": bad}}) == 2.0
    assert pair_seconds({"seconds": 2.0}) == 2.0
    assert pair_seconds({"seconds": 2.0, "report": {"reused_seconds": 3}}) == 5.0
    month = 30 * 24 * 3600.0  # what predictions.json may state (validate.MAX_SECONDS_PER_PAIR)
    assert pair_seconds({"seconds": 10.0, "report": {"reused_seconds": month}}) == month
