"""The front door tells the truth: the README's and docs' split tables against the registry,
and every `texmorph VERB --flag` they name against that verb's `--help` (issue #34)."""

from __future__ import annotations

import importlib
import importlib.util
import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").glob("*.md"))

#: what the split tables are compared with: the registered SplitSpec and its recipe, printed by a
#: fresh interpreter (the recipes read ../shared/assets when they are imported)
_SPLIT_FACTS = r"""
import importlib
import importlib.util
import json
from texmorph.registry import registry
from texmorph_datasets import recipes
out = {}
for sid, recipe in (("test", recipes.TEST_RECIPE), ("mini", recipes.MINI_RECIPE),
                    ("mini-yaw", recipes.MINI_YAW_RECIPE), ("full", recipes.FULL_RECIPE)):
    spec = registry.split(sid)
    kinds = [p.kind for p in recipe.pairs] + (["phone"] if sid == "full" and recipes.phone_root() is not None else [])
    objects = list(dict.fromkeys(o for p in recipe.pairs for o in (p.source, p.target)))
    out[sid] = {"version": spec.version, "pairs": spec.pairs, "groups": len(spec.groups),
                "categories": len(spec.categories), "resolution": "%dx%d" % tuple(spec.resolution), "K": spec.K,
                "input": recipe.n_input, "ring": recipe.n_eval,
                "companions": recipe.n_eval if recipe.eval_companion_deg else 0,
                "procedural": kinds.count("synthetic"), "scan": kinds.count("scan"), "phone": kinds.count("phone"),
                "objects": len(objects), "objects_procedural": sum(o.kind == "synthetic" for o in objects),
                "objects_scan": sum(o.kind == "scan" for o in objects)}
print(json.dumps(out))
"""


def _split_facts(assets: Path) -> dict:
    from texmorph_datasets.recipes import ENV_ASSETS

    env = {**__import__("os").environ, ENV_ASSETS: str(assets)}
    r = subprocess.run([sys.executable, "-c", _SPLIT_FACTS], capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


@pytest.fixture(scope="module")
def split_facts(tmp_path_factory) -> dict[str, dict]:
    """The facts with every shared asset present (what the docs describe) and with none."""
    from texmorph_datasets.recipes import PHONE_ASSETS, SCAN_ASSETS

    full = tmp_path_factory.mktemp("assets")
    for name in SCAN_ASSETS:
        (full / name).mkdir()
    for name in PHONE_ASSETS:
        (full / name / "images").mkdir(parents=True)
    return {"assets": _split_facts(full), "none": _split_facts(tmp_path_factory.mktemp("no-assets"))}


def _tables(text: str) -> list[list[dict[str, str]]]:
    """Every Markdown table of ``text`` as rows of {header: cell} (``\\|`` inside a cell kept)."""
    tables, lines = [], text.splitlines()
    for i, line in enumerate(lines[:-1]):
        if (
            line.strip().startswith("|")
            and re.match(r"^\s*\|(\s*:?-+:?\s*\|)+\s*$", lines[i + 1])
            and (i == 0 or not lines[i - 1].strip().startswith("|"))
        ):

            def cells(row: str) -> list[str]:
                return [c.strip() for c in re.split(r"(?<!\\)\|", row.strip())[1:-1]]

            head, rows = cells(line), []
            for row in lines[i + 2 :]:
                if not row.strip().startswith("|"):
                    break
                rows.append(dict(zip(head, cells(row))))
            tables.append(rows)
    return tables


def _split_rows(path: Path) -> dict[str, dict[str, str]]:
    rows = {}
    for table in _tables(path.read_text()):
        if table and "split" in table[0] and "pairs" in table[0]:
            rows.update({r["split"].strip("`"): r for r in table})
    return rows


def _first_int(cell: str) -> int:
    m = re.match(r"\s*(\d+)", cell)
    assert m, f"no number at the start of {cell!r}"
    return int(m.group(1))


@pytest.mark.parametrize("doc", [README, ROOT / "docs" / "datasets.md"], ids=lambda p: p.name)
def test_the_split_tables_match_the_registry(doc, split_facts):
    rows = _split_rows(doc)
    facts = split_facts["assets"]
    assert set(facts) <= set(rows), f"{doc.name}: no split table row for {sorted(set(facts) - set(rows))}"
    for sid, f in facts.items():
        row, where = rows[sid], f"{doc.name}, split {sid}"
        for column in ("pairs", "groups", "categories", "resolution", "input views", "eval views"):
            assert column in row, f"{where}: the split table has no {column!r} column"
        assert _first_int(row["pairs"]) == f["pairs"], f"{where}: pairs {row['pairs']!r}, registry {f['pairs']}"
        for kind in ("procedural", "scan", "phone"):  # "56: 41 procedural + 14 scan + 1 phone"
            m = re.search(rf"(\d+) {kind}\b", row["pairs"])
            assert m is None or int(m.group(1)) == f[kind], f"{where}: {m.group(0)!r}, the recipe has {f[kind]}"
        assert _first_int(row["groups"]) == f["groups"], f"{where}: groups {row['groups']!r}, registry {f['groups']}"
        assert _first_int(row["categories"]) == f["categories"], (
            f"{where}: categories {row['categories']!r}, the registry says {f['categories']}"
        )
        assert row["resolution"] == f["resolution"], f"{where}: {row['resolution']!r}, registry {f['resolution']}"
        assert _first_int(row["input views"]) == f["input"], f"{where}: input views {row['input views']!r}"
        m = re.match(r"(\d+) ring \+ (\d+) companions", row["eval views"])
        assert m and (int(m.group(1)), int(m.group(2))) == (f["ring"], f["companions"]), (
            f"{where}: eval views {row['eval views']!r}, the recipe: {f['ring']} ring + {f['companions']} companions"
        )
        k_cell = row.get("K") or row.get("times (K)")
        assert k_cell is not None and int(re.findall(r"\d+", k_cell)[-1]) == f["K"], f"{where}: K {k_cell!r}"
        if "version" in row:
            assert row["version"] == f["version"], f"{where}: version {row['version']!r}, registry {f['version']}"


def test_the_full_split_without_assets_and_its_views_are_as_the_docs_say(split_facts):
    none, full = split_facts["none"]["full"], split_facts["assets"]["full"]
    m = re.search(
        r"without it `full` is version `([^`]+)`: (\d+) pairs, (\d+) groups, (\d+) categories",
        " ".join(README.read_text().split()),
    )
    assert m, "README: the sentence on `full` without ../shared/assets is gone"
    said = (m.group(1), int(m.group(2)), int(m.group(3)), int(m.group(4)))
    registry = (f"{none['version']}", none["pairs"], none["groups"], none["categories"])
    assert said == registry, f"README says full without assets is {said}, the registry {registry}"
    views = full["input"] + full["ring"] + full["companions"]
    claims = 0
    for doc in [README, *DOCS]:
        text = " ".join(doc.read_text().split())
        for m in re.finditer(
            r"(\d+) objects(?: \((\d+) procedural, (\d+) scans\))? x (\d+) views = ([\d,]+) views", text
        ):
            claims += 1
            n, views_said, total = int(m.group(1)), int(m.group(4)), int(m.group(5).replace(",", ""))
            assert (n, views_said, total) == (full["objects"], views, full["objects"] * views), (
                f"{doc.name}: {m.group(0)!r}; full renders {full['objects']} objects x {views} views"
            )
            if m.group(2):
                assert (int(m.group(2)), int(m.group(3))) == (full["objects_procedural"], full["objects_scan"])
    assert claims, "docs/datasets.md no longer says how many views full renders"


def test_the_gaussians_api_table_imports_from_the_package():
    """docs/gaussians.md promised names the package did not export (``fit_and_evaluate``), and the
    package exported names the page did not document."""
    import texmorph_gaussians as gaussians

    text = (ROOT / "docs" / "gaussians.md").read_text()
    api = text[text.index("## API") : text.index("## Semantics")]
    names = {m.group(1) for m in re.finditer(r"^\| `(?:texmorph_gaussians\.)?([A-Za-z_]\w*)\(", api, re.M)}
    names |= set(re.findall(r"`([a-z_]+)\(path", api))
    assert {"Gaussians", "render", "fit", "fit_cached", "fit_and_evaluate", "evaluate", "read_ply"} <= names
    missing = sorted(n for n in names if not hasattr(gaussians, n) and n != "fit_command")
    assert not missing, f"docs/gaussians.md's API table names {missing}, which texmorph_gaussians lacks"
    undocumented = sorted(n for n in gaussians.__all__ if not re.search(rf"`[^`]*\b{n}\b", text))
    assert not undocumented, f"texmorph_gaussians exports {undocumented}, which docs/gaussians.md never names"


def test_the_modules_named_in_pyproject_comments_exist():
    """pyproject.toml named ``texmorph_methods.geometry.raster``, which never existed."""
    comments = [line.split("#", 1)[1] for line in (ROOT / "pyproject.toml").read_text().splitlines() if "#" in line]
    named = {m for c in comments for m in re.findall(r"\b(texmorph(?:_[a-z]+)?(?:\.[a-z_]+)+)", c)}
    assert named, "no module named in pyproject.toml's comments (the test looks at nothing)"
    for dotted in sorted(named):
        module, _, attr = dotted.rpartition(".")
        try:
            found = importlib.util.find_spec(dotted) is not None
        except ModuleNotFoundError:  # a name inside a module: texmorph.scoring.library_threads
            found = False
        if not found and module:
            try:
                found = hasattr(importlib.import_module(module), attr)
            except ModuleNotFoundError:
                found = False
        assert found, f"pyproject.toml names {dotted}, which does not exist"


def _code_texts(text: str) -> list[str]:
    """The code of a Markdown page: inline code spans (a table's ``\\|`` read as ``|``) and the
    lines of fenced and indented blocks, a block's continuation lines (``[--x]``, ``--x``) joined."""
    out: list[tuple[str, str]] = []
    fenced = False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
        elif fenced or line.startswith("    "):
            if out and out[-1][0] == "block" and re.match(r"\s+(\[|--)", line):
                out[-1] = ("block", out[-1][1] + " " + line.strip())
            else:
                out.append(("block", line))
        else:
            spans = re.finditer(r"`([^`]*)`", line.replace("\\|", "\0"))
            out += [("span", m.group(1).replace("\0", "|")) for m in spans]
    return [t for _, t in out]


def _documented_commands() -> dict[str, dict[str, set[str]]]:
    """``{verb: {flag: {pages}}}`` of every ``texmorph VERB ... --flag`` the README and docs/ show."""
    found: dict[str, dict[str, set[str]]] = {}
    for page in [README, *DOCS]:
        for code in _code_texts(page.read_text()):
            code = re.sub(r"\s#.*$", "", code)  # a shell comment
            for m in re.finditer(r"(?:^|[\s/(])texmorph\s+([a-z][a-z-]*)(.*?)(?=[\s/]texmorph\s|&&|;|$)", code):
                flags = found.setdefault(m.group(1), {})
                flags.setdefault("", set()).add(page.name)
                for flag in re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", m.group(2)):
                    flags.setdefault(flag, set()).add(page.name)
    return found


def _help(verb: str, capsys) -> str:
    from texmorph import cli

    with pytest.raises(SystemExit) as info:
        cli.main([verb, "--help"])
    out = capsys.readouterr()
    assert info.value.code == 0, f"texmorph {verb} --help exited {info.value.code}: {out.err.strip()[-300:]}"
    return out.out


def test_every_verb_and_flag_the_docs_name_is_in_its_help(capsys):
    documented = _documented_commands()
    assert {"eval", "build", "score", "leaderboard", "site", "fit"} <= set(documented)
    wrong = []
    for verb, flags in sorted(documented.items()):
        try:
            text = _help(verb, capsys)
        except AssertionError as e:
            wrong.append(f"texmorph {verb} ({', '.join(sorted(flags['']))}): {e}")
            continue
        for flag, pages in sorted(flags.items()):
            if flag and not re.search(rf"(?<![\w-]){re.escape(flag)}(?![\w-])", text):
                wrong.append(f"texmorph {verb} {flag} ({', '.join(sorted(pages))}): not in `texmorph {verb} --help`")
    assert not wrong, "the docs name what the command line does not have:\n  " + "\n  ".join(wrong)


def _section_commands(page: Path, heading: str) -> list[list[str]]:
    """The ``texmorph ...`` lines of the fenced blocks under ``## heading`` of ``page``."""
    import shlex

    sections = {part.split("\n", 1)[0]: part for part in page.read_text().split("\n## ")}
    body = sections[heading]
    cmds = []
    for block in re.findall(r"```bash\n(.*?)```", body, re.S):
        for line in block.splitlines():
            words = shlex.split(line, comments=True)
            if words and words[0] == "texmorph":
                cmds.append(words[1:])
    assert cmds, f"{page.name}: no texmorph command under {heading!r}"
    return cmds


@pytest.mark.slow
def test_the_quick_start_runs_as_written(test_split, texmorph_home, tmp_path):
    """The quick start's first evaluation and first table, verbatim, in a fresh folder."""
    from texmorph_testing import texmorph_cli

    page = ROOT / "docs" / "quickstart.md"
    outputs = []
    for args in _section_commands(page, "First evaluation") + _section_commands(page, "First table"):
        r = texmorph_cli(*args, env={"TEXMORPH_HOME": str(texmorph_home)}, cwd=tmp_path)
        assert r.returncode == 0, (
            f"texmorph {' '.join(args)}: exit {r.returncode}\n{r.stdout[-2000:]}{r.stderr[-2000:]}"
        )
        outputs.append((args, r.stdout))
    tables = [out for args, out in outputs if args[0] == "leaderboard"]
    assert tables and all("Cross-fade" in t and "Hard cut" in t for t in tables), tables
    assert (tmp_path / "site" / "index.html").is_file()


def test_every_docs_page_is_indexed_and_every_relative_link_resolves():
    index = (ROOT / "docs" / "index.md").read_text()
    readme = README.read_text()
    for page in DOCS:
        if page.name != "index.md":
            assert f"]({page.name})" in index, f"docs/index.md does not list {page.name}"
            assert f"](docs/{page.name})" in readme, f"README.md's layout table does not link docs/{page.name}"
    broken = []
    for page in [README, *DOCS]:
        for target, anchor in re.findall(r"\]\(([^)\s#]*)(?:#([^)\s]*))?\)", page.read_text()):
            if re.match(r"[a-z]+:", target):
                continue
            path = page.parent / target if target else page
            if not path.exists():
                broken.append(f"{page.relative_to(ROOT)}: {target}")
            elif anchor and path.suffix == ".md" and anchor not in _anchors(path):
                broken.append(f"{page.relative_to(ROOT)}: {target}#{anchor} (no such heading)")
    assert not broken, "links to files or headings that do not exist:\n  " + "\n  ".join(broken)


def _anchors(page: Path) -> set[str]:
    """The heading anchors of a Markdown page, as GitHub makes them (lower case, punctuation dropped,
    spaces to hyphens)."""
    heads = re.findall(r"^#{1,6}\s+(.+?)\s*$", page.read_text(), re.M)
    return {re.sub(r"[^\w\- ]", "", h.lower()).replace(" ", "-") for h in heads}


@pytest.mark.parametrize(
    "package", ["texmorph", "texmorph_methods", "texmorph_metrics", "texmorph_datasets", "texmorph_leaderboard"]
)
def test_every_package_ships_its_type_hints(package):
    """PEP 561: a py.typed marker in the package and in pyproject.toml's package-data."""
    import importlib.resources
    import tomllib

    assert (importlib.resources.files(package) / "py.typed").is_file()
    data = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["package-data"]
    assert "py.typed" in data.get(package, []), f"pyproject.toml's package-data does not ship {package}/py.typed"
