"""Mutation testing of the metrics (and the scoring path): does the suite notice a changed number?

    .venv/bin/python benchmarks/mutation.py [--files metrics/texmorph_metrics/*.py] [--limit N] [--jobs 2]
        [--full] [--only FILE:LINE[:COL] ...] [--log PATH] [--list]

Run by hand, not in CI. It copies the checkout to a temporary folder, and for each mutant
(one small change of one source line: a numeric literal nudged, a comparison, arithmetic or
boolean operator swapped, a `max`/`min` exchanged) runs the tests of the mutated file against
the copy (`pytest -x -q`), with `PYTHONPATH` pointing at the copy so the editable install is
not touched. Which tests: ``TESTS_FOR`` maps a source file to the test files that exercise it
(a few seconds a mutant on a quiet machine, instead of ~20-45 s); a file it does not list, or every file with
``--full``, gets the whole list ``TESTS`` (tests/metrics and tests/core/test_scoring.py).
(consistency.py's list leaves out its slow calibration test: re-run its survivors with
``--full``). Before mutating, each distinct test list is run once on the unmutated copy and
must pass. A mutant is *killed* when a test fails, *survives* when all pass, *timeout* when
the run takes more than 10x its test list's clean run + 30 s, and at least 300 s (the
machine is shared: beside a benchmark a run can take 20x its quiet time, and a timeout
counts as killed). Each mutant changes exactly one AST node (checked). ``--only`` runs just
the mutants at those places (to re-check survivors). Prints the share killed per file and
every survivor (file, line, column, the change), and writes them, with the tests of each file, to
benchmarks/logs/mutation-<date>.md (or ``--log``; an existing log of that day is never
overwritten: the next free name mutation-<date>b.md, c, ... is used).

A hand-rolled mutator (Python's ast, ~100 lines) rather than mutmut or cosmic-ray: both
rewrite the package in place or need their own runner layout, and this one's operators
are exactly the ones that change a documented number.
"""

from __future__ import annotations

import argparse
import ast
import concurrent.futures as cf
import os
import shlex
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
# the metric tests and the scoring path; not the degenerate corpus, which renders the `test`
# split on every run (30 s) and adds no check of a documented number the metric tests lack
TESTS = ["tests/metrics", "tests/core/test_scoring.py"]
# The test files (pytest arguments) that exercise each source file: those that import it, directly or through the
# metric that uses it, test_metrics_specs.py where it calls the metric's compute function, and
# test_scoring.py where the scorer calls it. The most specific file comes
# first, so `pytest -x` stops early on most mutants. A source file not listed runs TESTS.
_M, _CORE = "tests/metrics/test_metrics_", "tests/core/test_scoring.py"
TESTS_FOR = {
    # delta_e and its series; the PNG round-trip invariance; the scorer calls delta_e
    "metrics/texmorph_metrics/colour.py": [
        f"{_M}colour.py",
        f"{_M}series.py",
        f"{_M}invariance.py",
        f"{_M}specs.py",
        _CORE,
    ],
    # SSIM itself, then the metrics built on it: MSE-SSIM (structure, series), endpoint_ssim (fidelity)
    "metrics/texmorph_metrics/_ssim.py": [
        f"{_M}ssim.py",
        f"{_M}structure.py",
        f"{_M}series.py",
        f"{_M}fidelity.py",
        f"{_M}invariance.py",
        f"{_M}specs.py",
        _CORE,
    ],
    # chamfer_endpoints, part_transfer (nothing else imports geometry3d; test_metrics_specs skips them)
    "metrics/texmorph_metrics/geometry3d.py": [f"{_M}geometry.py", _CORE],
    # the surface samples and chamfer distances geometry3d's metrics (and the methods' benches) use
    "texmorph/surface.py": [f"{_M}geometry.py", _CORE],
    # tsed, without its slow calibration test (it renders the `test` split: 9 s quiet, a minute
    # under load, on every surviving mutant); re-run the survivors with --full, which includes it
    "metrics/texmorph_metrics/consistency.py": ["-m", "not slow", f"{_M}consistency.py", f"{_M}specs.py", _CORE],
    # the scoring path: per-pair scoring and aggregation (test_scoring), and what the runner
    # builds on it (the score cache, predictions hashes, aggregate_by, resume: test_runner; eval's
    # and score's one scoring tail, texmorph.scorefolder: test_score_folder)
    "texmorph/scoring.py": [
        _CORE,
        "tests/core/test_runner.py",
        "tests/core/test_validate.py",
        "tests/core/test_score_folder.py",
    ],
}
_SWAP = {
    ast.Lt: ast.LtE,
    ast.LtE: ast.Lt,
    ast.Gt: ast.GtE,
    ast.GtE: ast.Gt,
    ast.Eq: ast.NotEq,
    ast.NotEq: ast.Eq,
    ast.Add: ast.Sub,
    ast.Sub: ast.Add,
    ast.Mult: ast.Div,
    ast.Div: ast.Mult,
    ast.And: ast.Or,
    ast.Or: ast.And,
}


@dataclass(frozen=True)
class Mutant:
    file: str
    line: int
    col: int
    what: str
    kind: str  # "const" | "op" | "call"
    # the node's class and end: a BoolOp or a chained BinOp starts where its first operand does
    # (`a != 2 or b`, `2 * r + 1`), so the start alone would mutate both nodes at once
    node: str = ""
    end: tuple[int, int] = (0, 0)


def _docstring_lines(tree: ast.AST) -> set[int]:
    out: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if (
                isinstance(first, ast.Expr)
                and isinstance(first.value, ast.Constant)
                and isinstance(first.value.value, str)
            ):
                out.update(range(first.lineno, first.end_lineno + 1))
    return out


def mutants_of(path: Path) -> list[Mutant]:
    tree = ast.parse(path.read_text())
    skip = _docstring_lines(tree)
    rel = str(path.relative_to(ROOT))
    out = []

    def mutant(node: ast.AST, what: str, kind: str) -> Mutant:
        return Mutant(
            rel, node.lineno, node.col_offset, what, kind, type(node).__name__, (node.end_lineno, node.end_col_offset)
        )

    for node in ast.walk(tree):
        line = getattr(node, "lineno", 0)
        if line in skip:
            continue
        if isinstance(node, ast.Constant) and type(node.value) in (int, float) and not isinstance(node.value, bool):
            new = node.value + 1 if isinstance(node.value, int) else (node.value * 1.1 if node.value else 0.1)
            out.append(mutant(node, f"{node.value!r} -> {new!r}", "const"))
        elif isinstance(node, (ast.BinOp, ast.BoolOp)) and type(node.op) in _SWAP:
            out.append(mutant(node, f"{type(node.op).__name__} -> {_SWAP[type(node.op)].__name__}", "op"))
        elif isinstance(node, ast.Compare) and len(node.ops) == 1 and type(node.ops[0]) in _SWAP:
            out.append(mutant(node, f"{type(node.ops[0]).__name__} -> {_SWAP[type(node.ops[0])].__name__}", "op"))
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in ("max", "min"):
            out.append(mutant(node, f"{node.func.id} -> {'min' if node.func.id == 'max' else 'max'}", "call"))
    return out


class _Apply(ast.NodeTransformer):
    """Applies one mutant; ``applied`` counts the nodes changed (exactly one, see ``mutate``)."""

    def __init__(self, m: Mutant):
        self.m = m
        self.applied = 0

    def _here(self, node, kind: str) -> bool:
        here = (
            self.m.kind == kind
            and getattr(node, "lineno", -1) == self.m.line
            and getattr(node, "col_offset", -1) == self.m.col
            and type(node).__name__ == self.m.node
            and (getattr(node, "end_lineno", -1), getattr(node, "end_col_offset", -1)) == self.m.end
        )
        self.applied += here
        return here

    def visit_Constant(self, node):
        if type(node.value) in (int, float) and self._here(node, "const"):
            v = node.value
            return ast.copy_location(ast.Constant(v + 1 if isinstance(v, int) else (v * 1.1 if v else 0.1)), node)
        return node

    def visit_BinOp(self, node):
        self.generic_visit(node)
        if type(node.op) in _SWAP and self._here(node, "op"):
            node.op = _SWAP[type(node.op)]()
        return node

    def visit_BoolOp(self, node):
        self.generic_visit(node)
        if type(node.op) in _SWAP and self._here(node, "op"):
            node.op = _SWAP[type(node.op)]()
        return node

    def visit_Compare(self, node):
        self.generic_visit(node)
        if len(node.ops) == 1 and type(node.ops[0]) in _SWAP and self._here(node, "op"):
            node.ops = [_SWAP[type(node.ops[0])]()]
        return node

    def visit_Call(self, node):
        self.generic_visit(node)
        if isinstance(node.func, ast.Name) and self._here(node, "call"):
            node.func = ast.copy_location(ast.Name("min" if node.func.id == "max" else "max", ast.Load()), node.func)
        return node


def mutate(m: Mutant, source: str) -> str:
    """``source`` with the one change ``m``."""
    apply = _Apply(m)
    tree = apply.visit(ast.parse(source))
    if apply.applied != 1:
        raise RuntimeError(f"{m}: changed {apply.applied} nodes, not 1")
    return ast.unparse(ast.fix_missing_locations(tree))


def tests_for(file: str, full: bool = False) -> list[str]:
    """The test files run against a mutant of ``file`` (``TESTS`` when unmapped or ``full``)."""
    return TESTS if full else TESTS_FOR.get(file, TESTS)


def _run_tests(copy: Path, timeout: float, tests: list[str]) -> str:
    env = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join(
            str(copy / p) for p in (".", "metrics", "methods", "gaussians", "datasets", "leaderboard", "tests")
        ),
        OMP_NUM_THREADS="1",
        PYTHONDONTWRITEBYTECODE="1",
    )
    try:
        r = subprocess.run(
            [sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *tests],
            cwd=copy,
            env=env,
            capture_output=True,
            text=True,
            timeout=timeout,
        )
    except subprocess.TimeoutExpired:
        return "timeout"
    return "survived" if r.returncode == 0 else "killed"


def _worker(mutants: list[Mutant], timeouts: dict[str, float], full: bool, results: dict) -> None:
    with tempfile.TemporaryDirectory(prefix="texmorph-mut-") as tmp:
        copy = Path(tmp) / "repo"
        shutil.copytree(
            ROOT,
            copy,
            ignore=shutil.ignore_patterns(
                ".venv", ".git", "__pycache__", ".pytest_cache", "mutants", ".pytest_artifacts"
            ),
        )
        for m in mutants:
            src = copy / m.file
            original = src.read_text()
            src.write_text(mutate(m, original))
            results[m] = _run_tests(copy, timeouts[m.file], tests_for(m.file, full))
            src.write_text(original)
            print(f"{results[m]:9s} {m.file}:{m.line}:{m.col} {m.what}", flush=True)


def _log_path(arg: str | None) -> Path:
    """``arg``, or benchmarks/logs/mutation-<date>.md, or the first of <date>b.md, c, ... not yet there."""
    if arg:
        return Path(arg)
    logs = ROOT / "benchmarks" / "logs"
    day = time.strftime("%Y-%m-%d")
    for suffix in [""] + [chr(c) for c in range(ord("b"), ord("z") + 1)]:
        if not (path := logs / f"mutation-{day}{suffix}.md").exists():
            return path
    sys.exit(f"no free log name for {day} in {logs}: pass --log")


def _selected(m: Mutant, only: list[str]) -> bool:
    here = (f"{m.file}:{m.line}", f"{m.file}:{m.line}:{m.col}")
    return any(o in here for o in only)


def _parse_args() -> argparse.Namespace:
    """The command line: which files to mutate, how many mutants, how many jobs, where the log goes."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument(
        "--files",
        nargs="*",
        default=sorted(
            str(p.relative_to(ROOT))
            for p in (ROOT / "metrics" / "texmorph_metrics").glob("*.py")
            if p.name not in ("__init__.py", "specs.py")
        ),
    )
    ap.add_argument("--limit", type=int, default=0, help="at most this many mutants (0: all)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--full", action="store_true", help="run the whole test list TESTS for every file")
    ap.add_argument(
        "--only",
        nargs="*",
        default=[],
        metavar="FILE:LINE[:COL]",
        help="only the mutants at these places (file relative to the checkout)",
    )
    ap.add_argument(
        "--log", default=None, help="where to write the log (default: a new benchmarks/logs/mutation-<date>*.md)"
    )
    ap.add_argument("--list", action="store_true", help="count the mutants per file (each one with --only) and exit")
    return ap.parse_args()


def _print_list(args: argparse.Namespace, mutants: list[Mutant]) -> None:
    """`--list`: the mutants per file (each one with --only) and the tests each file's mutants meet."""
    if args.only:
        for m in mutants:
            print(f"{m.file}:{m.line}:{m.col} {m.what}")
    for f in args.files:
        print(f"{sum(m.file == f for m in mutants):5d}  {f}  (tests: {shlex.join(tests_for(f, args.full))})")
    print(f"{len(mutants):5d}  in all")


def _clean_runs(files: list[str], full: bool) -> dict[tuple[str, ...], float]:
    """Each distinct test list once on an unmutated copy: it must pass, and its time sets the timeout."""
    clean: dict[tuple[str, ...], float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / "repo"
        shutil.copytree(
            ROOT,
            copy,
            ignore=shutil.ignore_patterns(".venv", ".git", "__pycache__", ".pytest_cache", ".pytest_artifacts"),
        )
        for f in files:
            tests = tuple(tests_for(f, full))
            if tests in clean:
                continue
            t = time.perf_counter()
            status = _run_tests(copy, 3600, list(tests))
            clean[tests] = time.perf_counter() - t
            if status != "survived":
                sys.exit(f"the clean tests of {f} fail on the copy ({shlex.join(tests)}): fix that first")
            print(f"clean run {clean[tests]:5.1f} s: {shlex.join(tests)}", flush=True)
    return clean


def _report(
    args: argparse.Namespace,
    mutants: list[Mutant],
    files: list[str],
    clean: dict[tuple[str, ...], float],
    results: dict[Mutant, str],
    seconds: float,
    jobs: int,
) -> str:
    """The log: the tests each file's mutants met, killed / survived / timeout per file, the survivors."""
    lines = [
        f"# Mutation testing, {time.strftime('%Y-%m-%d')}",
        "",
        f"{len(mutants)} mutants, {seconds:.0f} s, {jobs} job(s)"
        + (f"; only {' '.join(args.only)}" if args.only else ""),
        "",
        "Tests run against each mutant (`pytest -x`), and their clean run:",
        "",
    ]
    lines += [
        f"- `{f}`: `{shlex.join(tests_for(f, args.full))}` ({clean[tuple(tests_for(f, args.full))]:.1f} s)"
        for f in files
    ]
    lines += ["", "| file | mutants | killed | survived | timeout | killed % |", "|---|---|---|---|---|---|"]
    for f in files:
        ms = [m for m in mutants if m.file == f]
        k = sum(results[m] == "killed" for m in ms)
        s = sum(results[m] == "survived" for m in ms)
        to = sum(results[m] == "timeout" for m in ms)
        lines.append(f"| {f} | {len(ms)} | {k} | {s} | {to} | {100 * (k + to) / len(ms):.0f} |")
    k_all = sum(v in ("killed", "timeout") for v in results.values())
    lines += [
        "",
        f"**{100 * k_all / max(len(results), 1):.1f} % killed** ({k_all} of {len(results)})",
        "",
        "Survivors:",
        "",
    ]
    lines += [f"- `{m.file}:{m.line}` (col {m.col}) {m.what}" for m in mutants if results.get(m) == "survived"]
    return "\n".join(lines) + "\n"


def main() -> None:
    args = _parse_args()
    mutants = [m for f in args.files for m in mutants_of(ROOT / f)]
    if args.only:
        mutants = [m for m in mutants if _selected(m, args.only)]
    if args.list:
        _print_list(args, mutants)
        return
    if args.limit:
        mutants = mutants[: args.limit]
    files = [f for f in args.files if any(m.file == f for m in mutants)]
    t0 = time.perf_counter()
    clean = _clean_runs(files, args.full)
    timeouts = {f: max(300.0, 10 * clean[tuple(tests_for(f, args.full))] + 30) for f in files}
    print(f"{len(mutants)} mutants over {len(files)} files", flush=True)
    results: dict[Mutant, str] = {}
    jobs = max(1, min(args.jobs, len(mutants)))
    chunks = [mutants[i::jobs] for i in range(jobs)]
    with cf.ThreadPoolExecutor(jobs) as ex:
        list(ex.map(lambda ch: _worker(ch, timeouts, args.full, results), chunks))
    text = _report(args, mutants, files, clean, results, time.perf_counter() - t0, jobs)
    print(text)
    log = _log_path(args.log)
    log.parent.mkdir(parents=True, exist_ok=True)
    log.write_text(text)
    print(f"written: {log}")


if __name__ == "__main__":
    main()
