"""Several runs of one method as one study: seeds (``texmorph eval --seeds``) and config grids
(``texmorph eval --sweep``).

Layout (docs/formats.md, "`texmorph eval` run folders"), under ``OUT/<method>/<split>/``:

    run.json, results.json       --seeds: the study's identity (its config without the seed) and its
                                 one results file (format 2: every seed's values, their means, the CIs)
    seed-<s>/                    --seeds: the run folder of seed s (predictions, pairs, sheets, .scores;
                                 no results file of its own)
    <config hash>/               --sweep: one run folder per config of the grid (or, with --seeds, one
                                 study folder as above), its results.json one table row
    sweep.json                   --sweep: which values each config folder holds

Every run resumes as a plain ``texmorph eval`` does: the same command again reuses what finished.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping, Sequence

from .errors import TexmorphError
from .executor import RayOptions
from .method import MethodSpec
from .metric import MetricSpec
from .runfolder import RunLock, config_hash, run_dir, run_science, write_json
from .runner import EvalOutcome, evaluate
from .types import Split

__all__ = [
    "SEED_FIELD",
    "evaluate_seeds",
    "evaluate_sweep",
    "parse_seeds",
    "parse_sweep",
    "check_seed_field",
    "SweepRun",
]

#: The config field a method's seed is, where it has one.
SEED_FIELD = "seed"


def _fields(spec: MethodSpec) -> list[str]:
    return [f.name for f in dataclasses.fields(spec.config)] if dataclasses.is_dataclass(spec.config) else []


def parse_seeds(text: str) -> list[int]:
    """``"0,1,2"`` -> ``[0, 1, 2]``: distinct integers, in the order given."""
    items = [x.strip() for x in str(text).split(",") if x.strip()]
    seeds = []
    for x in items:
        try:
            seeds.append(int(x))
        except ValueError:
            raise TexmorphError(f"--seeds takes comma-separated integers, e.g. --seeds 0,1,2; got {text!r}") from None
    if not seeds:
        raise TexmorphError(f"--seeds names no seed: give comma-separated integers, e.g. --seeds 0,1,2; got {text!r}")
    dup = sorted({s for s in seeds if seeds.count(s) > 1})
    if dup:
        raise TexmorphError(f"--seeds repeats {dup}: each seed runs once")
    return seeds


def _split_values(text: str) -> list[str]:
    """Comma-separated values, commas inside brackets or quotes kept (``[1,2],[3,4]`` is two values)."""
    out, depth, quote, cur = [], 0, "", ""
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[(":
            depth += 1
        elif ch in "])":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append(cur.strip())
            cur = ""
            continue
        cur += ch
    out.append(cur.strip())
    return out


def parse_sweep(items: Sequence[str]) -> list[tuple[str, list[str]]]:
    """``["lam=1,10", "k=a,b"]`` -> ``[("lam", ["1", "10"]), ("k", ["a", "b"])]``. A value that holds
    commas itself (a tuple or list field) is written in brackets: ``--sweep size=[1,2],[3,4]``."""
    out: list[tuple[str, list[str]]] = []
    for it in items:
        if "=" not in it:
            raise TexmorphError(f"--sweep expects KEY=V1,V2,..., got {it!r}")
        key, text = (x.strip() for x in it.split("=", 1))
        values = _split_values(text)
        if not key or not values or any(v == "" for v in values):
            raise TexmorphError(
                f"--sweep {it!r}: give a config field and comma-separated values, e.g. --sweep lambda_geo=0,1,10"
            )
        if len(set(values)) < len(values):
            raise TexmorphError(f"--sweep {it!r} repeats a value")
        if key in [k for k, _ in out]:
            raise TexmorphError(f"--sweep names {key!r} twice; give its values in one --sweep {key}=V1,V2,...")
        out.append((key, values))
    return out


def check_seed_field(spec: MethodSpec) -> None:
    fields = _fields(spec)
    if SEED_FIELD not in fields:
        raise TexmorphError(
            f"method {spec.id!r} has no config field {SEED_FIELD!r}, so --seeds cannot vary anything (its "
            f"options: {', '.join(fields) or '(none)'}). A method without one is deterministic given its "
            "config: run it once, without --seeds"
        )


def evaluate_seeds(
    spec: MethodSpec,
    split: Split,
    out: str | Path,
    metrics: list[MetricSpec],
    seeds: Sequence[int],
    config_overrides: Mapping[str, Any] | None = None,
    force: bool = False,
    show_progress: bool = True,
    pairs: list[str] | None = None,
    ray: RayOptions | None = None,
    root: Path | None = None,
) -> EvalOutcome:
    """Run ``spec`` once per seed (its config's ``seed`` field set to each), each in ``root/seed-<s>/``
    (default root ``out/<method>/<split>``), and write the one results file of all of them into
    ``root/results.json`` (:func:`texmorph.results.combine_seeds`).

    Resumable: each seed's folder resumes as a plain run does, and asking for more seeds later reuses
    the seeds that finished. A root that holds a run of another config (the seed aside), another method
    or split, or a plain single run, is refused (``force`` discards it).
    """
    from .results import combine_seeds, write_results

    check_seed_field(spec)
    overrides = dict(config_overrides or {})
    if SEED_FIELD in overrides:
        raise TexmorphError(f"--set {SEED_FIELD}=... and --seeds both set the seed; give the seeds with --seeds only")
    seeds = list(seeds)
    if not seeds:
        raise TexmorphError("--seeds names no seed")
    root = Path(root) if root is not None else run_dir(Path(out), spec.id, split.id)
    identity = _seeds_identity(spec, split, overrides, seeds)
    with RunLock(root):
        _claim_study(root, identity, force)
        runs: dict[str, dict[str, Any]] = {}
        folders: dict[str, str] = {}
        sheets: list[Path] = []
        resumed: list[str] = []
        for s in seeds:
            seed_root = root / f"seed-{s}"
            outcome = evaluate(
                spec,
                split,
                out,
                metrics,
                {**overrides, SEED_FIELD: str(s)},
                force=force,
                show_progress=show_progress,
                pairs=pairs,
                ray=ray,
                root=seed_root,
                write_results_file=False,
            )
            runs[str(s)] = outcome.results
            folders[str(s)] = seed_root.name
            sheets += outcome.sheets
            resumed += [f"seed {s}: {p}" for p in outcome.resumed]
        doc = combine_seeds(split, runs, metrics, folders)
        res_path = root / "results.json"
        status = write_results(res_path, doc, keep_previous=True)
    return EvalOutcome(doc, res_path, sheets, list(doc["pairs_failed"]), resumed, status)


def _seeds_identity(spec: MethodSpec, split: Split, overrides: dict[str, Any], seeds: list[int]) -> dict[str, Any]:
    """The ``run.json`` of a seed study: a run's identity with the config without its seed, and the seeds."""
    config = spec.make_config(overrides)
    science = {
        k: v for k, v in json.loads(json.dumps(spec.config_dict(config), default=str)).items() if k != SEED_FIELD
    }
    return {
        "study": "seeds",
        "method": spec.record(),
        "config": science,
        "config_hash": config_hash(spec, science),
        "split": {"id": split.id, "sha256": split.sha256},
        "seeds": seeds,
    }


def _claim_study(root: Path, identity: dict[str, Any], force: bool) -> None:
    """Make ``root`` hold the seed study ``identity``: refuse a folder that holds a single run or a study of
    another method, config or split, or with ``force`` discard it (its seeds' folders too); then write
    ``run.json``."""
    ident_path = root / "run.json"
    if ident_path.is_file():
        try:
            old = json.loads(ident_path.read_text())
        except (ValueError, UnicodeDecodeError):
            old = {"damaged": str(ident_path)}
        if run_science(old) != run_science(identity) or old.get("study") != "seeds":
            if not force:
                what = (
                    "a single run (no --seeds)"
                    if isinstance(old, dict) and old.get("study") != "seeds" and "damaged" not in old
                    else "a run of another method, config or split"
                )
                raise TexmorphError(
                    f"{root} holds {what}: old config hash {old.get('config_hash')}, new "
                    f"{identity['config_hash']} (the seed aside). Use --out for a separate "
                    "run, or --force to discard the old one"
                )
            for sub in ("predictions", "pairs", ".scores", "results.json"):
                p = root / sub
                shutil.rmtree(p, ignore_errors=True) if p.is_dir() else p.unlink(missing_ok=True)
            for old_seed in root.glob("seed-*"):
                shutil.rmtree(old_seed, ignore_errors=True)
    write_json(ident_path, identity)


@dataclass(frozen=True)
class SweepRun:
    """One config of a sweep: the values it sets, its folder, what its run gave."""

    values: Mapping[str, str]
    folder: Path
    outcome: EvalOutcome


def evaluate_sweep(
    spec: MethodSpec,
    split: Split,
    out: str | Path,
    metrics: list[MetricSpec],
    sweep: Sequence[tuple[str, Sequence[str]]],
    config_overrides: Mapping[str, Any] | None = None,
    seeds: Sequence[int] | None = None,
    force: bool = False,
    show_progress: bool = True,
    pairs: list[str] | None = None,
    ray: RayOptions | None = None,
) -> list[SweepRun]:
    """Run ``spec`` on every config of the grid ``sweep`` (``[(field, [value, ...]), ...]``, their
    product, the first field varying slowest) over ``config_overrides``, each in
    ``out/<method>/<split>/<config hash>/`` (with ``seeds``, a multi-seed study there), and record the
    grid in ``sweep.json`` beside them. Every config is checked before anything runs."""
    overrides = dict(config_overrides or {})
    fields = _fields(spec)
    for key, _ in sweep:
        if key not in fields:
            raise TexmorphError(
                f"--sweep {key}=...: method {spec.id!r} has no option {key!r}; options: {', '.join(fields) or '(none)'}"
            )
        if key in overrides:
            raise TexmorphError(f"{key!r} is both set (--set) and swept (--sweep); give it once")
        if seeds is not None and key == SEED_FIELD:
            raise TexmorphError(
                f"--sweep {SEED_FIELD}=... and --seeds both vary the seed: --seeds gives one row "
                f"with a CI over the seeds, --sweep {SEED_FIELD}=... a row per seed; choose one"
            )
    if seeds is not None:
        check_seed_field(spec)
    base = run_dir(Path(out), spec.id, split.id)
    grid: list[tuple[dict[str, str], Path]] = []
    seen: dict[str, dict[str, str]] = {}
    for combo in itertools.product(*[[(k, v) for v in vals] for k, vals in sweep]):
        values = dict(combo)
        config = spec.make_config({**overrides, **values})  # a bad value fails here, before anything runs
        science = json.loads(json.dumps(spec.config_dict(config), default=str))
        if seeds is not None:
            science.pop(SEED_FIELD, None)
        digest = config_hash(spec, science)
        if digest in seen:
            raise TexmorphError(f"--sweep values {seen[digest]} and {values} give the same config of {spec.id!r}")
        seen[digest] = values
        grid.append((values, base / digest))
    done: list[SweepRun] = []
    for values, folder in grid:
        ov = {**overrides, **values}
        if seeds is not None:
            outcome = evaluate_seeds(
                spec,
                split,
                out,
                metrics,
                seeds,
                ov,
                force=force,
                show_progress=show_progress,
                pairs=pairs,
                ray=ray,
                root=folder,
            )
        else:
            outcome = evaluate(
                spec,
                split,
                out,
                metrics,
                ov,
                force=force,
                show_progress=show_progress,
                pairs=pairs,
                ray=ray,
                root=folder,
            )
        done.append(SweepRun(values, folder, outcome))
        _record_sweep(base, spec, split, folder.name, values)
    return done


def _record_sweep(base: Path, spec: MethodSpec, split: Split, folder: str, values: Mapping[str, str]) -> None:
    """Add one config folder to ``base/sweep.json`` (kept across sweeps: every folder a sweep made)."""
    path = base / "sweep.json"
    try:
        doc = json.loads(path.read_text()) if path.is_file() else {}
    except (ValueError, UnicodeDecodeError):
        doc = {}
    if not isinstance(doc, dict) or doc.get("format") != "texmorph-sweep" or not isinstance(doc.get("runs"), dict):
        doc = {}
    doc = {
        "format": "texmorph-sweep",
        "format_version": 1,
        "method": spec.id,
        "split": split.id,
        "runs": {**(doc.get("runs") or {}), folder: dict(values)},
    }
    write_json(path, doc)
