"""Mutation testing of the metrics (and the scoring path): does the suite notice a changed number?

    .venv/bin/python benchmarks/mutation.py [--files metrics/texmorph_metrics/*.py] [--limit N] [--jobs 2]

Run by hand, not in CI. It copies the checkout to a temporary folder, and for each mutant
(one small change of one source line: a numeric literal nudged, a comparison, arithmetic or
boolean operator swapped, a `max`/`min` exchanged) runs the metric tests against the copy
(`pytest -x -q` on tests/metrics and tests/core/test_scoring.py),
with `PYTHONPATH` pointing at the copy so the editable install is not touched. A mutant is
*killed* when a test fails, *survives* when all pass, *timeout* when the run takes more
than 10x the clean run. Prints the share killed per file and every survivor (file, line,
the change), and writes them to benchmarks/logs/mutation-<date>.md.

A hand-rolled mutator (Python's ast, ~100 lines) rather than mutmut or cosmic-ray: both
rewrite the package in place or need their own runner layout, and this one's operators
are exactly the ones that change a documented number.
"""

from __future__ import annotations

import argparse
import ast
import concurrent.futures as cf
import os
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
_SWAP = {ast.Lt: ast.LtE, ast.LtE: ast.Lt, ast.Gt: ast.GtE, ast.GtE: ast.Gt, ast.Eq: ast.NotEq, ast.NotEq: ast.Eq,
         ast.Add: ast.Sub, ast.Sub: ast.Add, ast.Mult: ast.Div, ast.Div: ast.Mult, ast.And: ast.Or, ast.Or: ast.And}


@dataclass(frozen=True)
class Mutant:
    file: str
    line: int
    col: int
    what: str
    kind: str  # "const" | "op" | "call"


def _docstring_lines(tree: ast.AST) -> set[int]:
    out: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.FunctionDef, ast.ClassDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) and \
                    isinstance(first.value.value, str):
                out.update(range(first.lineno, first.end_lineno + 1))
    return out


def mutants_of(path: Path) -> list[Mutant]:
    tree = ast.parse(path.read_text())
    skip = _docstring_lines(tree)
    rel = str(path.relative_to(ROOT))
    out = []
    for node in ast.walk(tree):
        line = getattr(node, "lineno", 0)
        if line in skip:
            continue
        if isinstance(node, ast.Constant) and type(node.value) in (int, float) and not isinstance(node.value, bool):
            new = node.value + 1 if isinstance(node.value, int) else (node.value * 1.1 if node.value else 0.1)
            out.append(Mutant(rel, line, node.col_offset, f"{node.value!r} -> {new!r}", "const"))
        elif isinstance(node, (ast.BinOp, ast.BoolOp)) and type(node.op) in _SWAP:
            out.append(Mutant(rel, line, node.col_offset, f"{type(node.op).__name__} -> "
                              f"{_SWAP[type(node.op)].__name__}", "op"))
        elif isinstance(node, ast.Compare) and len(node.ops) == 1 and type(node.ops[0]) in _SWAP:
            out.append(Mutant(rel, line, node.col_offset, f"{type(node.ops[0]).__name__} -> "
                              f"{_SWAP[type(node.ops[0])].__name__}", "op"))
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id in ("max", "min"):
            out.append(Mutant(rel, line, node.col_offset, f"{node.func.id} -> "
                              f"{'min' if node.func.id == 'max' else 'max'}", "call"))
    return out


class _Apply(ast.NodeTransformer):
    def __init__(self, m: Mutant):
        self.m = m

    def _here(self, node) -> bool:
        return getattr(node, "lineno", -1) == self.m.line and getattr(node, "col_offset", -1) == self.m.col

    def visit_Constant(self, node):
        if self._here(node) and self.m.kind == "const" and type(node.value) in (int, float):
            v = node.value
            return ast.copy_location(ast.Constant(v + 1 if isinstance(v, int) else (v * 1.1 if v else 0.1)), node)
        return node

    def visit_BinOp(self, node):
        self.generic_visit(node)
        if self._here(node) and self.m.kind == "op" and type(node.op) in _SWAP:
            node.op = _SWAP[type(node.op)]()
        return node

    def visit_BoolOp(self, node):
        self.generic_visit(node)
        if self._here(node) and self.m.kind == "op" and type(node.op) in _SWAP:
            node.op = _SWAP[type(node.op)]()
        return node

    def visit_Compare(self, node):
        self.generic_visit(node)
        if self._here(node) and self.m.kind == "op" and len(node.ops) == 1 and type(node.ops[0]) in _SWAP:
            node.ops = [_SWAP[type(node.ops[0])]()]
        return node

    def visit_Call(self, node):
        self.generic_visit(node)
        if self._here(node) and self.m.kind == "call" and isinstance(node.func, ast.Name):
            node.func = ast.copy_location(ast.Name("min" if node.func.id == "max" else "max", ast.Load()), node.func)
        return node


def _run_tests(copy: Path, timeout: float) -> str:
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(str(copy / p) for p in
                                                       (".", "metrics", "methods", "datasets", "leaderboard", "tests")),
               OMP_NUM_THREADS="1", PYTHONDONTWRITEBYTECODE="1")
    try:
        r = subprocess.run([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider", *TESTS], cwd=copy,
                           env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return "timeout"
    return "survived" if r.returncode == 0 else "killed"


def _worker(mutants: list[Mutant], timeout: float, results: dict) -> None:
    with tempfile.TemporaryDirectory(prefix="texmorph-mut-") as tmp:
        copy = Path(tmp) / "repo"
        shutil.copytree(ROOT, copy, ignore=shutil.ignore_patterns(".venv", ".git", "__pycache__", ".pytest_cache",
                                                                  "mutants", ".pytest_artifacts"))
        for m in mutants:
            src = copy / m.file
            original = src.read_text()
            tree = _Apply(m).visit(ast.parse(original))
            src.write_text(ast.unparse(ast.fix_missing_locations(tree)))
            results[m] = _run_tests(copy, timeout)
            src.write_text(original)
            print(f"{results[m]:9s} {m.file}:{m.line} {m.what}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--files", nargs="*", default=sorted(str(p.relative_to(ROOT)) for p in
                                                          (ROOT / "metrics" / "texmorph_metrics").glob("*.py")
                                                          if p.name not in ("__init__.py", "specs.py")))
    ap.add_argument("--limit", type=int, default=0, help="at most this many mutants (0: all)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--list", action="store_true", help="count the mutants per file and exit")
    args = ap.parse_args()
    mutants = [m for f in args.files for m in mutants_of(ROOT / f)]
    if args.list:
        for f in args.files:
            print(f"{sum(m.file == f for m in mutants):5d}  {f}")
        print(f"{len(mutants):5d}  in all")
        return
    if args.limit:
        mutants = mutants[:args.limit]
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / "repo"
        shutil.copytree(ROOT, copy, ignore=shutil.ignore_patterns(".venv", ".git", "__pycache__", ".pytest_cache",
                                                                  ".pytest_artifacts"))
        t_clean = time.perf_counter()
        status = _run_tests(copy, 3600)
        t_clean = time.perf_counter() - t_clean
    if status != "survived":
        sys.exit("the clean suite fails on the copy: fix that first")
    print(f"{len(mutants)} mutants over {len(args.files)} files; clean run {t_clean:.1f} s", flush=True)
    results: dict[Mutant, str] = {}
    chunks = [mutants[i::args.jobs] for i in range(args.jobs)]
    with cf.ThreadPoolExecutor(args.jobs) as ex:
        list(ex.map(lambda ch: _worker(ch, 10 * t_clean + 30, results), chunks))
    lines = [f"# Mutation testing, {time.strftime('%Y-%m-%d')}", "",
             f"{len(mutants)} mutants, {time.perf_counter() - t0:.0f} s; tests: {', '.join(TESTS)}", "",
             "| file | mutants | killed | survived | timeout | killed % |", "|---|---|---|---|---|---|"]
    for f in args.files:
        ms = [m for m in mutants if m.file == f]
        if not ms:
            continue
        k = sum(results[m] == "killed" for m in ms)
        s = sum(results[m] == "survived" for m in ms)
        to = sum(results[m] == "timeout" for m in ms)
        lines.append(f"| {f} | {len(ms)} | {k} | {s} | {to} | {100 * (k + to) / len(ms):.0f} |")
    k_all = sum(v in ("killed", "timeout") for v in results.values())
    lines += ["", f"**{100 * k_all / max(len(results), 1):.1f} % killed** ({k_all} of {len(results)})", "",
              "Survivors:", ""]
    lines += [f"- `{m.file}:{m.line}` {m.what}" for m in mutants if results.get(m) == "survived"]
    text = "\n".join(lines) + "\n"
    print(text)
    log = ROOT / "benchmarks" / "logs" / f"mutation-{time.strftime('%Y-%m-%d')}.md"
    log.parent.mkdir(parents=True, exist_ok=True)
    log.write_text(text)


if __name__ == "__main__":
    main()
