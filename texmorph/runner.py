"""`texmorph eval`: run a method on every pair of a split, write predictions, score them.

:func:`evaluate` is a short list of stages, each owned elsewhere: the method built from its config (a
bad value is refused before anything is written); the run folder claimed and its finished pairs resumed
(:mod:`texmorph.runfolder`: identity, lock, statuses, frame hashes); the pairs left run, one after
another in this process or as Ray tasks (:mod:`texmorph.pairrun`, :mod:`texmorph.raypairs`); then the
predictions scored, the results written and the pictures drawn by the code `texmorph score` runs
(:func:`texmorph.scorefolder.score_folder`). The run folder's layout is in :mod:`texmorph.runfolder`.
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import TexmorphError
from .executor import RayOptions
from .method import MethodSpec, declared_inputs
from .metric import MetricSpec, PairCost
from .pairrun import cannot_run, check_frame, jsonable, render_pair, run_pair
from .raypairs import run_on_ray
from .runfolder import (
    RunFolder,
    RunLock,
    changed_frames,
    config_hash,
    run_dir,
    run_identity,
    run_science,
    write_json,
)
from .scorefolder import RunFacts, Scored, score_folder
from .scoring import ScoreCache
from .splits import verified_digests
from .types import Split
from .validate import MAX_SECONDS_PER_PAIR, PREDICTIONS_FORMAT_VERSION

__all__ = [
    "evaluate",
    "pair_seconds",
    "EvalOutcome",
    # where they lived before texmorph.runfolder and texmorph.pairrun: kept importable from here
    "render_pair",
    "run_pair",
    "check_frame",
    "run_dir",
    "run_science",
    "config_hash",
    "write_json",
    "changed_frames",
    "RunLock",
]


@dataclass
class EvalOutcome:
    results: dict[str, Any]
    results_path: Path
    sheets: list[Path]
    failed: list[str]
    resumed: list[str]
    write_status: str


def evaluate(
    spec: MethodSpec,
    split: Split,
    out: str | Path,
    metrics: list[MetricSpec],
    config_overrides: dict[str, Any] | None = None,
    force: bool = False,
    show_progress: bool = True,
    pairs: list[str] | None = None,
    ray: "RayOptions | None" = None,
    root: Path | None = None,
    write_results_file: bool = True,
) -> EvalOutcome:
    """Run ``spec`` on ``split`` (all pairs, or ``pairs``), then score with ``metrics``.

    Resumes a previous run with the same method config and split sha256; refuses to
    mix runs that differ (``force=True`` discards the old one). One run folder has one
    writer at a time: a second ``evaluate`` on the same folder, in any process, is refused
    while the first holds its lock (``<run>/.lock``; the lock goes with the process).

    With ``ray`` (:class:`texmorph.executor.RayOptions`) the objects' preparations and the
    pairs run as Ray tasks (docs/cluster.md); the results are those of a local run.

    ``root`` is the run folder (default ``out/<method>/<split>``; :mod:`texmorph.studies` puts one seed or
    one config of a study in a folder of its own); without ``write_results_file`` the results are returned
    but not written (a seed of a multi-seed run, whose one results file holds every seed).
    """
    # damaged ground truth is refused before anything runs (docs/datasets.md); the digests check,
    # before scoring, that nothing changed it while the method ran
    _, digests = verified_digests(split.root)
    root = Path(root) if root is not None else run_dir(Path(out), spec.id, split.id)
    with RunLock(root):
        run = _Run.start(spec, split, RunFolder(root), config_overrides, force, pairs)
        _run_pairs(run, ray, show_progress)
        run.folder.write_manifest(run.manifest())
        scored = _score(run, metrics, digests, show_progress, write_results_file)
    return EvalOutcome(
        scored.results, root / "results.json", scored.sheets, scored.failed, run.resumed, scored.write_status
    )


@dataclass
class _Run:
    """One `eval` in progress: the method as configured, its run folder, the pairs asked for and each
    pair's status so far (resumed, skipped, finished or failed)."""

    spec: MethodSpec
    split: Split
    folder: RunFolder
    config: Any
    config_dict: dict[str, Any]  # as run.json holds it (tuples are lists)
    inputs_used: Any
    impl: Any  # the first pair's implementation (built to check the config); None: build one per pair
    wanted: list[str]
    statuses: dict[str, dict[str, Any]]
    resumed: list[str]
    provenance: Any = None  # how it ran (e.g. a program's time-out), not its science
    frames: dict[str, int] = field(default_factory=dict)  # frames per pair, for the progress bar

    @classmethod
    def start(
        cls,
        spec: MethodSpec,
        split: Split,
        folder: RunFolder,
        config_overrides: dict[str, Any] | None,
        force: bool,
        pairs: list[str] | None,
    ) -> "_Run":
        """The method built (a bad config fails here, before anything is written), the run folder claimed
        for this run, the pairs asked for checked and the finished ones resumed."""
        config = spec.make_config(config_overrides)
        config_dict = json.loads(json.dumps(spec.config_dict(config)))
        inputs_used = declared_inputs(spec, config_dict)  # a bad inputs_used fails here, before anything runs
        impl = _build(spec, config, config_dict)
        folder.claim(run_identity(spec, config_dict, split), force=force)
        wanted = pairs or [p.id for p in split.pairs]
        for pid in wanted:
            split.pair(pid)  # unknown ids fail now, with the list of pairs
        resumed = folder.resume(split, wanted)
        for pid, bad in resumed.redone.items():
            print(
                f"pair {pid}: {len(bad)} frame(s) missing or changed since they were written "
                f"({', '.join(bad[:3])}{' ...' if len(bad) > 3 else ''}); running it again",
                file=sys.stderr,
            )
        frames = {pid: len(split.pair(pid).cameras) * split.K for pid in wanted}
        provenance = jsonable(spec.provenance(config))
        return cls(
            spec,
            split,
            folder,
            config,
            config_dict,
            inputs_used,
            impl,
            wanted,
            dict(resumed.statuses),
            list(resumed.statuses),
            provenance,
            frames,
        )

    def manifest(self) -> dict[str, Any]:
        """The predictions' ``predictions.json``: the submission's manifest, as a third party would write it."""
        spec, split = self.spec, self.split
        return {
            "format": "texmorph-predictions",
            "format_version": PREDICTIONS_FORMAT_VERSION,
            "split": split.id,
            "times": list(split.times),
            "track": spec.track,
            "background": list(split.background),
            "method": {
                **spec.record(),
                "inputs": self.inputs_used,
                "config": self.config_dict,
                **({"provenance": self.provenance} if self.provenance else {}),
            },
            "hardware": _hardware(),
            "seconds_per_pair": {p: pair_seconds(s) for p, s in self.statuses.items() if s.get("status") == "ok"},
        }

    def record(self, pid: str, st: dict[str, Any]) -> None:
        """A pair's status, kept and written with the manifest that now counts it."""
        self.statuses[pid] = st
        self.folder.write_status(pid, st)
        self.folder.write_manifest(self.manifest())

    def with_status(self, status: str) -> list[str]:
        return [p for p in self.wanted if self.statuses[p].get("status") == status]


def _build(spec: MethodSpec, config: Any, config_dict: dict[str, Any]) -> Any:
    """The method's implementation, built once before anything runs: a bad value is refused here, once,
    not as a failure of every pair."""
    try:
        return spec.build(config)
    except TexmorphError:
        raise
    except Exception as e:
        raise TexmorphError(
            f"method {spec.id!r} cannot be built with config {config_dict}: {type(e).__name__}: {e}"
        ) from e


def _run_pairs(run: _Run, ray: RayOptions | None, show_progress: bool) -> None:
    """Every pair asked for that has no status yet: skipped if the method cannot take it, else run, here
    or on Ray; each status is recorded as it comes, under one progress bar of frames."""
    from tqdm.auto import tqdm

    bar = tqdm(
        total=sum(run.frames.values()),
        initial=sum(run.frames[p] for p in run.resumed),
        unit="frame",
        desc=f"{run.spec.id} on {run.split.id}",
        disable=not show_progress,
        dynamic_ncols=True,
    )
    todo = []
    for pid in run.wanted:
        if pid in run.statuses:
            continue
        reason = cannot_run(run.spec, run.split.pair(pid))
        if reason:
            run.statuses[pid] = {"status": "skipped", "reason": reason}
            bar.update(run.frames[pid])
            continue
        todo.append(pid)

    def record(pid: str, st: dict[str, Any]) -> None:
        if st.get("status") == "error":
            bar.write(f"pair {pid} failed: {st['error']}")
        run.record(pid, st)

    try:
        if ray is None:
            _run_here(run, todo, bar, record)
        else:
            root = run.folder.root
            run_on_ray(ray, run.spec, run.config, type(run.impl), run.split, todo, root, bar, run.frames, record)
    finally:
        bar.close()


def _run_here(run: _Run, todo: list[str], bar: Any, record: Any) -> None:
    """The pairs one after another in this process. A fresh implementation per pair (the first is the one
    built to check the config): what a method computed for one pair cannot reach the next, so a pair
    scores the same alone, after others, resumed or on a Ray worker."""
    impl = run.impl
    for pid in todo:
        bar.set_postfix_str(f"{pid}: prepare")
        rendered = [0]

        def tick(msg: str, rendered: list[int] = rendered) -> None:
            rendered[0] += 1
            bar.set_postfix_str(f"rendering {msg}", refresh=False)  # drawn by the update
            bar.update(1)

        def note(msg: str, pid: str = pid) -> None:
            bar.set_postfix_str(f"{pid}: {msg}")

        st, _ = run_pair(run.spec, run.config, run.split, pid, run.folder.root, impl, note=note, tick=tick)
        impl = None
        bar.update(run.frames[pid] - rendered[0])
        record(pid, st)


def pair_seconds(status: dict[str, Any]) -> float:
    """A finished pair's cost in seconds: what this run measured (``status["seconds"]``) plus the work it
    resumed from its work folder, as the method's report says that work took (``reused_seconds``, e.g.
    SemMorph3D's networks trained before an interruption), so that a resumed pair costs what it would
    have cost in one go. A ``reused_seconds`` that is not a number in [0, 30 days] adds nothing, and the sum
    stays within the 30 days a predictions file may state (:data:`texmorph.validate.MAX_SECONDS_PER_PAIR`)."""
    report = status.get("report")
    reused = report.get("reused_seconds") if isinstance(report, dict) else None
    if isinstance(reused, bool) or not isinstance(reused, (int, float)) or not 0 <= reused <= MAX_SECONDS_PER_PAIR:
        reused = 0.0
    return min(float(status["seconds"]) + float(reused), MAX_SECONDS_PER_PAIR)


def _score(run: _Run, metrics: list[MetricSpec], digests: Any, show_progress: bool, write_results_file: bool) -> Scored:
    """The run's predictions scored, its results written and its pictures drawn, by `texmorph score`'s code
    told what the run knows (failed and skipped pairs, costs, config, the score cache)."""
    from tqdm.auto import tqdm

    ok = run.with_status("ok")
    st = run.statuses
    facts = RunFacts(
        pairs=run.wanted,
        ok=ok,
        costs={p: PairCost(pair_seconds(st[p]), st[p].get("peak_memory_mb"), st[p].get("device", "")) for p in ok},
        errors={p: st[p]["error"] for p in run.with_status("error")},
        skipped={p: st[p]["reason"] for p in run.with_status("skipped")},
        manifest=run.manifest(),
        config=run.config_dict,
        reports={p: st[p]["report"] for p in ok if "report" in st[p]},
        cache=ScoreCache(run.folder.scores),
        digests=digests,
    )
    root = run.folder.root
    sbar = tqdm(total=len(ok), unit="pair", desc="scoring", disable=not show_progress, dynamic_ncols=True)
    try:
        return score_folder(
            run.folder.predictions,
            run.split,
            metrics,
            root / "results.json" if write_results_file else None,
            run.folder.sheets,
            run=facts,
            keep_previous=True,
            progress=lambda i, n, pid: _tell(sbar, i, pid),
        )
    finally:
        sbar.close()


def _tell(bar: Any, done: int, message: str) -> None:
    """Move a tqdm bar to ``done`` and show ``message`` (the scoring's progress callback)."""
    bar.update(done - bar.n)
    bar.set_postfix_str(message)


def _hardware() -> str:
    import platform

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{os.cpu_count()}x {cpu}"
