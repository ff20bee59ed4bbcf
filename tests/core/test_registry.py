"""Plugins through entry points; cheap imports; import boundaries."""

import errno
import json
import subprocess
import sys
from pathlib import Path

import pytest

from texmorph_testing import texmorph_cli
from texmorph import TexmorphError, UnknownIdError
from texmorph.registry import registry

HEAVY = ["torch", "mitsuba", "drjit", "pycolmap", "cv2", "skimage", "colour", "trimesh"]


def test_builtins_are_registered_through_entry_points():
    assert {"crossfade", "cut"} <= set(registry.methods.all())
    assert {"test", "mini"} <= set(registry.splits.all())
    ids = set(registry.metrics.all())
    assert {
        "mse_ssim",
        "delta_e",
        "delta_e_max",
        "delta_e_2000",
        "delta_e_unmatched",
        "ei",
        "ei_silhouette",
        "endpoint_psnr",
        "endpoint_ssim",
        "endpoint_delta_e",
        "ghosting",
        "seconds",
        "peak_memory_mb",
    } <= ids
    assert "crossfade = texmorph_methods.crossfade:spec" in registry.methods.origin("crossfade")


def test_every_metric_is_one_complete_record():
    for spec in registry.metrics.all().values():
        rec = spec.record()
        # a direction, or none for a reference figure of the pair (s_AB), which says so
        assert rec["version"] and rec["aggregation"] in ("mean", "min")
        assert isinstance(rec["higher_is_better"], bool) or (rec["higher_is_better"] is None and rec["reference"])
    minima = {m for m, s in registry.metrics.all().items() if s.aggregation == "min"}
    assert minima == {"coverage_min", "endpoint_margin", "detail_retention_min"}


def test_unknown_and_duplicate_ids():
    with pytest.raises(UnknownIdError, match="Did you mean: crossfade"):
        registry.method("crosfade")
    with pytest.raises(TexmorphError, match="duplicate method id 'crossfade'"):
        registry.methods.add(registry.method("crossfade"))


def test_import_and_listing_load_no_heavy_module():
    code = (
        "import sys, texmorph, texmorph.cli, io, contextlib\n"
        "from texmorph.registry import registry\n"
        "for w in ('methods', 'metrics', 'splits'):\n"
        "    with contextlib.redirect_stdout(io.StringIO()):\n"
        "        texmorph.cli.main(['ls', w])\n"
        f"print([m for m in {HEAVY!r} if m in sys.modules])\n"
        "print(sorted(m for m in sys.modules\n"
        "             if m.startswith(('texmorph_leaderboard', 'texmorph_gaussians.commands'))))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    # nor the plugin commands' modules: a built-in command loads no plugin command
    assert out.stdout.split("\n")[:2] == ["[]", "[]"], out.stdout + out.stderr


def _fake_dist(tmp_path: Path, entries: str) -> Path:
    d = tmp_path / "site"
    info = d / "fakeplugin-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: fakeplugin\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(entries)
    return d


def test_broken_plugin_is_listed_as_broken_not_crashing(tmp_path):
    site = _fake_dist(
        tmp_path, "[texmorph.methods]\nghost = no_such_module_xyz:spec\ndupe = texmorph_methods.cut:spec\n"
    )
    r = texmorph_cli("ls", "methods", "--json", env={"PYTHONPATH": str(site)})
    assert r.returncode == 0, r.stderr
    rows = {row["id"]: row for row in json.loads(r.stdout)}
    assert rows["crossfade"]["status"] == "ok"
    assert rows["ghost"]["status"].startswith("broken") and "no_such_module_xyz" in rows["ghost"]["status"]
    assert "duplicate method id 'cut'" in rows["dupe"]["status"]
    r = texmorph_cli("eval", "--method", "ghost", "--split", "test", env={"PYTHONPATH": str(site)})
    assert r.returncode == 2 and "installed but broken" in r.stderr


def test_a_third_party_method_plugs_in_like_a_builtin(tmp_path):
    site = _fake_dist(tmp_path, "[texmorph.methods]\nmy-blend = my_blend_plugin:spec\n")
    (site / "my_blend_plugin.py").write_text(
        "from texmorph import MethodSpec\n"
        "spec = MethodSpec(id='my-blend', name='Mine', version='0.1', description='third-party test',\n"
        "                  track='image-pair', implementation='texmorph_methods.image_pair:CrossFade',\n"
        "                  inputs=('endpoints',),\n"
        "                  config=__import__('texmorph_methods.crossfade', fromlist=['x']).CrossFadeConfig)\n"
    )
    r = texmorph_cli("ls", "methods", env={"PYTHONPATH": str(site)})
    assert r.returncode == 0 and "my-blend" in r.stdout and "third-party test" in r.stdout


def test_import_boundaries_hold():
    exe = Path(sys.executable).with_name("lint-imports")
    # import-linter is a test dependency (pyproject's [test] extra): missing, it is a broken setup, not a skip
    assert exe.exists(), f"{exe} not found: import-linter is a test dependency (pip install -e '.[test]')"
    root = Path(__file__).resolve().parents[2]
    r = subprocess.run([str(exe), "--config", str(root / "pyproject.toml")], capture_output=True, text=True, cwd=root)
    assert r.returncode == 0, r.stdout + r.stderr


def test_no_module_imports_another_modules_private_names():
    """A name that starts with ``_`` is private to its module (docs/architecture.md): no package module
    or benchmark imports one from another module (the package's own tests may)."""
    import ast

    root = Path(__file__).resolve().parents[2]
    found = []
    for folder in ("texmorph", "methods", "metrics", "datasets", "leaderboard", "gaussians", "benchmarks"):
        for path in sorted((root / folder).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(), str(path))):
                if isinstance(node, ast.ImportFrom):
                    found += [
                        f"{path.relative_to(root)}:{node.lineno} imports {a.name} from {node.module or '.'}"
                        for a in node.names
                        if a.name.startswith("_") and not a.name.startswith("__") and a.name != "_supervise"
                    ]
    assert not found, "\n".join(found)


def test_plugin_commands_route_through_entry_points():
    r = texmorph_cli("--help")
    listed = r.stdout.split()
    for name in ("fit", "leaderboard", "site", "study", "study-score"):  # the plugin packages' commands
        assert name in listed, r.stdout
    assert "paper-style table of every results.json" in r.stdout  # their help lines, from their CommandSpec
    r = texmorph_cli("fit", "--help")  # it parses its own arguments
    assert r.returncode == 0 and "usage: texmorph fit" in r.stdout
    r = texmorph_cli("leaderboard", "--help")  # its options are in the core's parser
    assert r.returncode == 0 and "usage: texmorph leaderboard" in r.stdout and "--compare A B" in r.stdout
    r = texmorph_cli("site", "runs")  # an argparse usage error, as for a built-in command
    assert r.returncode == 2 and "the following arguments are required: --out" in r.stderr


def test_a_third_party_command_plugs_in_like_the_leaderboard(tmp_path):
    site = _fake_dist(
        tmp_path, "[texmorph.commands]\nhello = my_hello_plugin:HELLO\nghost = no_such_module_xyz:COMMAND\n"
    )
    (site / "my_hello_plugin.py").write_text(
        "from texmorph.cli.plugins import CommandSpec\n"
        "from texmorph.errors import TexmorphError\n"
        "def run(args):\n"
        "    if args.name == 'nobody':\n"
        "        raise TexmorphError('nobody to greet')\n"
        "    print('hello', args.name)\n"
        "    return 0\n"
        "HELLO = CommandSpec(help='greets a name', run='my_hello_plugin:run',\n"
        "                    arguments=lambda p: p.add_argument('name'))\n"
    )
    env = {"PYTHONPATH": str(site)}
    r = texmorph_cli("--help", env=env)
    assert "greets a name" in r.stdout and "broken: command 'ghost'" in r.stdout
    r = texmorph_cli("hello", "world", env=env)
    assert r.returncode == 0 and r.stdout.strip() == "hello world", r.stderr
    r = texmorph_cli("hello", "nobody", env=env)  # its errors get the CLI's exit codes
    assert r.returncode == 2 and "texmorph hello: error: nobody to greet" in r.stderr
    r = texmorph_cli("ghost", env=env)
    assert r.returncode == 2 and "cannot be loaded" in r.stderr and "no_such_module_xyz" in r.stderr


def test_the_core_loads_no_plugin_package_by_name():
    """import-linter sees imports, not ``importlib.import_module("texmorph_...")``: the core finds
    plugins through entry points only, so no module of it names a plugin package to import."""
    import re

    root = Path(__file__).resolve().parents[2] / "texmorph"
    plugin = re.compile(r"""import_module\(\s*["']texmorph_|__import__\(\s*["']texmorph_""")
    found = [f"{p.relative_to(root)}" for p in root.rglob("*.py") if plugin.search(p.read_text())]
    assert found == []


def test_a_need_the_scope_cannot_provide_is_an_error_not_a_silent_call():
    from texmorph.errors import TexmorphError
    from texmorph.metric import MetricSpec

    with pytest.raises(TexmorphError, match=r"a view-scope metric can only need .*\['cost'\] come with scope='pair'"):
        MetricSpec(
            id="x", version="1", higher_is_better=False, description="d", compute="m:f", needs=("frames", "cost")
        )
    MetricSpec(
        id="x", version="1", higher_is_better=False, description="d", compute="m:f", scope="pair", needs=("cost",)
    )


def test_only_a_reference_figure_has_no_direction():
    from texmorph.errors import TexmorphError
    from texmorph.metric import MetricSpec

    with pytest.raises(TexmorphError, match=r"higher_is_better must be True or False \(None only with reference=True"):
        MetricSpec(id="x", version="1", higher_is_better=None, description="d", compute="m:f")
    with pytest.raises(TexmorphError, match="a reference figure .* has no direction"):
        MetricSpec(id="x", version="1", higher_is_better=True, description="d", compute="m:f", reference=True)
    rec = MetricSpec(
        id="x", version="1", higher_is_better=None, description="d", compute="m:f", reference=True
    ).record()
    assert rec["higher_is_better"] is None and rec["reference"] is True


def test_flow_morph_reproduces_the_endpoints_and_moves_the_silhouette(test_split, tmp_path):
    """The 2D baseline on real renders: exact endpoints, a middle frame whose silhouette lies
    between A's and B's (covered area near the mean), and less ghosting than the cross-fade."""
    import numpy as np

    from texmorph.imageio import read_rgba
    from texmorph.method import MethodInputs

    pair = test_split.pair("apple-orange")
    morph, cross = registry.method("flow-morph").build(), registry.method("crossfade").build()
    inputs = MethodInputs.for_pair(
        registry.method("flow-morph"), pair, test_split.resolution, test_split.background, stage=tmp_path / "inputs"
    )
    for m in (morph, cross):
        m.prepare(inputs, None, None)
    cam = pair.cameras["ring-00"]
    ga = read_rgba(pair.gt_source["ring-00"], dtype=np.float64)
    gb = read_rgba(pair.gt_target["ring-00"], dtype=np.float64)
    np.testing.assert_array_equal(morph.render(cam, 0.0), ga)
    np.testing.assert_array_equal(morph.render(cam, 1.0), gb)
    mid, fade = morph.render(cam, 0.5), cross.render(cam, 0.5)
    assert mid.shape == ga.shape and np.isfinite(mid).all() and 0 <= mid.min() and mid.max() <= 1
    area = mid[..., 3].sum() / (0.5 * (ga[..., 3].sum() + gb[..., 3].sum()))
    assert 0.85 < area < 1.15
    semi = lambda img: float(((img[..., 3] > 0.1) & (img[..., 3] < 0.9)).mean())  # noqa: E731
    assert semi(mid) < semi(fade)
    assert np.array_equal(morph.render(cam, 0.5), mid)  # deterministic


def test_an_internal_error_has_its_own_exit_code_and_a_crash_log(tmp_path, monkeypatch, capsys):
    import re

    from texmorph import cli

    def boom(args):
        raise RuntimeError("boom in a command")

    monkeypatch.setenv("TEXMORPH_HOME", str(tmp_path))
    monkeypatch.setitem(cli.COMMANDS, "ls", boom)
    assert cli.main(["ls", "methods"]) == cli.EXIT_INTERNAL == 3
    err = capsys.readouterr().err
    assert "texmorph ls: internal error: RuntimeError: boom in a command" in err and len(err.splitlines()) == 2
    log = re.search(r"the traceback is in (\S+);", err).group(1)
    text = open(log).read()
    assert "$ texmorph ls methods" in text and "Traceback" in text and "boom in a command" in text


@pytest.mark.parametrize(
    "err, code, says",
    [
        (OSError(errno.ENOSPC, "No space left on device", "/data/x.png"), 3, "Free some space"),
        (OSError(errno.EIO, "Input/output error", "/data/x.png"), 3, "internal error: OSError"),
        (OSError(errno.EACCES, "Permission denied", "/data/x.png"), 2, "Choose a writable data folder"),
    ],
)
def test_an_os_error_exits_with_a_documented_code_not_a_traceback(tmp_path, monkeypatch, capsys, err, code, says):
    # a full disk or an I/O error is not a failed pair (1) nor the user's input (2): it exits 3 with one line
    from texmorph import cli

    def fails(args):
        raise err

    monkeypatch.setenv("TEXMORPH_HOME", str(tmp_path))
    monkeypatch.setitem(cli.COMMANDS, "ls", fails)
    assert cli.main(["ls", "methods"]) == code
    out = capsys.readouterr().err
    assert says in out and "/data/x.png" in out and "Traceback" not in out
