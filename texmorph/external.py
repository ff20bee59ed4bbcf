"""External methods: a program in its own environment, run behind the Method interface.

A method that is research code with its own Python, CUDA and weights is declared by a small
TOML file instead of a Python class (docs/external_methods.md)::

    id = "my-morph"
    name = "My morph"
    version = "1"
    track = "image-pair"                 # or "multiview"
    description = "what it does, one line"
    granularity = "pair"                 # or "view" (image-pair: one run per evaluation camera)

    [config]                             # the method's options: typed defaults, `--set KEY=VALUE`
    ease = "linear"

    [env]                                # a virtualenv texmorph builds once and caches
    requirements = ["numpy", "pillow"]

    [run]                                # or python = "/path/to/python" / venv = "../envs/x" instead of [env]
    command = ["{python}", "{spec_dir}/morph.py", "--task", "{task}", "--ease", "{config.ease}"]
    timeout_s = 600
    env = { OMP_NUM_THREADS = "2" }

The ``[config]`` table is the method's science: its values are the run's config (recorded,
hashed, labelling table rows) and reach the program in ``task.json`` and through the
``{config}`` / ``{config.KEY}`` placeholders. Everything else (the spec file, the command, the
interpreter, the environment variables, the time-out) is plumbing: recorded as provenance
(``method.package``, ``method.provenance``), never part of the config or its hash, and never as
an absolute local path.

For each pair (or view), texmorph copies exactly the files the method's track allows into
``<work>/input`` (the ``texmorph export`` layout of one pair: ``source/`` and ``target/``
for multiview methods, ``eval/cameras.json`` always, ``eval/source|target/<camera>.png``
for image-pair methods), writes ``task.json`` (times, resolution, background, cameras, config,
absolute folders), and runs ``command`` as an argument list (never through a shell) with its
placeholders filled in by absolute paths. The program runs under ``_supervise.py``: in a session
of its own, below a child subreaper that kills every process the program started (also one that
called ``setsid()``) when the program exits, at its time-out, on Ctrl-C and SIGTERM, and when
texmorph itself dies. Its environment has none of texmorph's data paths (``TEXMORPH_*``), its
output goes to ``<work>/log.txt`` (capped), and ``<output>/<camera>/<k>.png`` is read back (k
indexes the task's times, three digits). A program that fails, hangs or writes too little fails
its pair only, with the tail of its log in the results. Frames are then validated and scored by
the same code as every other method.

Conda environments and containers go into ``command`` itself (``["conda", "run", "-n",
"env", "python", ...]``, ``["docker", "run", "--rm", "-v", "{input}:{input}", ...]``).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import keyword
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any, Callable, Mapping, cast

import numpy as np

from .errors import TexmorphError, check_id
from .method import INPUTS, PROVENANCE, TRACKS, MethodInputs, MethodSpec

__all__ = [
    "load_method_file",
    "method_files",
    "ExternalMethod",
    "ExternalSpec",
    "ExternalProgram",
    "Environment",
    "install_environment",
    "environment_dir",
    "check_timeout",
    "ENV_METHOD_FILES",
    "TASK_FORMAT_VERSION",
    "LOG_HEAD_BYTES",
    "LOG_TAIL_BYTES",
]

#: os.pathsep-separated TOML files or folders of them, registered like installed methods
ENV_METHOD_FILES = "TEXMORPH_METHOD_FILES"
TASK_FORMAT_VERSION = 1
_TOP = {
    "id",
    "name",
    "version",
    "track",
    "description",
    "granularity",
    "inputs",
    "url",
    "paper",
    "license",
    "run",
    "config",
    "env",
}
_RUN = {"command", "python", "venv", "timeout_s", "env"}
_ENV = {"python", "requirements", "requirements_file"}
_DEFAULT_INPUTS = {"image-pair": ("endpoints",), "multiview": ("source_views", "target_views")}
#: config fields the adapter adds itself (plumbing, settable with --set); a [config] key may not take these names
_RESERVED = ("timeout_s",)
_CONFIG_KEY = re.compile(r"^[a-z_][a-z0-9_]*$")
_CONFIG_PLACEHOLDER = re.compile(r"\{config\.([^{}]*)\}")
#: what the program's environment never gets: texmorph's own interpreter settings and data paths
_DROPPED_ENV = ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")
_DROPPED_PREFIX = "TEXMORPH_"
#: log.txt keeps the first LOG_HEAD_BYTES and the last LOG_TAIL_BYTES of a program's output
LOG_HEAD_BYTES = 4 << 20
LOG_TAIL_BYTES = 1 << 20
#: what an error message (and so results.json and the terminal) quotes of the log
_TAIL_LINES, _TAIL_LINE_CHARS, _TAIL_CHARS = 20, 300, 3000
_SUPERVISOR = Path(__file__).with_name("_supervise.py")


@dataclasses.dataclass(frozen=True)
class Environment:
    """The ``[env]`` table: a virtualenv that texmorph creates and caches under the data folder."""

    python: str  # the interpreter that creates it (a path, or a name on PATH); "" for texmorph's own
    requirements: tuple[str, ...]  # pip requirement strings
    requirements_file: str  # absolute path of a requirements file, or ""
    key: str  # sha256 of what it is made of (the folder's name under <data>/envs/)


@dataclasses.dataclass(frozen=True)
class ExternalProgram:
    """How an external method's program runs (the spec file's ``[run]`` and ``[env]`` tables):
    provenance, never part of the method's config."""

    spec_file: str  # the TOML file, absolute
    spec_sha256: str
    command: tuple[str, ...]
    python: str = ""  # {python} from [run] python / venv, absolute ("" without, or with [env])
    granularity: str = "pair"  # "pair" | "view"
    env: tuple[tuple[str, str], ...] = ()  # environment variables added to the program's
    environment: Environment | None = None  # [env]


@dataclasses.dataclass(frozen=True)
class ExternalSpec(MethodSpec):
    """The spec of a method declared by a TOML file: a :class:`MethodSpec` with the program."""

    program: ExternalProgram | None = None

    def record(self) -> dict[str, Any]:
        """The method record; ``package`` names the program (the TOML's name and version, the
        spec file's name and sha256), not texmorph, whose adapter runs it."""
        rec = super().record()
        prog = self.program
        rec["package"] = {
            "name": self.name,
            "version": self.version,
            "spec_file": Path(prog.spec_file).name if prog else "",
            "spec_sha256": prog.spec_sha256 if prog else "",
        }
        return rec


def method_files(env: str | None = None) -> list[Path]:
    """The TOML files named by ``$TEXMORPH_METHOD_FILES`` (folders contribute their ``*.toml``)."""
    raw = os.environ.get(ENV_METHOD_FILES, "") if env is None else env
    out: list[Path] = []
    for part in raw.split(os.pathsep):
        if not part.strip():
            continue
        p = Path(part).expanduser()
        out.extend(sorted(p.glob("*.toml")) if p.is_dir() else [p])
    return out


def check_timeout(value: Any, where: str) -> float:
    """A time-out in seconds: a finite number > 0 (the TOML reader and ``--set`` both check it)."""
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value <= 0:
        raise TexmorphError(f"{where}timeout_s must be a positive, finite number of seconds, got {value!r}")
    return float(value)


def load_method_file(path: str | Path) -> ExternalSpec:
    """A :class:`MethodSpec` from an external method's TOML file; every error names the file,
    the field and what is allowed."""
    import tomllib

    path = Path(path).expanduser().resolve()
    if not path.is_file():
        raise TexmorphError(f"external method file {path} does not exist")
    raw = path.read_bytes()
    try:
        doc = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise TexmorphError(f"{path}: not valid TOML ({e})") from None

    def need(d: Mapping[str, Any], key: str, typ: type, where: str = "") -> Any:
        if key not in d:
            raise TexmorphError(f"{path}: missing {where}{key!r}")
        if not isinstance(d[key], typ):
            raise TexmorphError(f"{path}: {where}{key!r} must be a {typ.__name__}, got {type(d[key]).__name__}")
        return d[key]

    unknown = sorted(set(doc) - _TOP)
    if unknown:
        raise TexmorphError(f"{path}: unknown keys {unknown}; allowed: {sorted(_TOP)}")
    run = need(doc, "run", dict)
    unknown = sorted(set(run) - _RUN)
    if unknown:
        raise TexmorphError(f"{path}: unknown keys in [run] {unknown}; allowed: {sorted(_RUN)}")
    mid = check_id("method", need(doc, "id", str))
    track = need(doc, "track", str)
    if track not in TRACKS:
        raise TexmorphError(f"{path}: track must be one of {list(TRACKS)}, got {track!r}")
    granularity = doc.get("granularity", "pair")
    if granularity not in ("pair", "view") or (granularity == "view" and track != "image-pair"):
        raise TexmorphError(
            f"{path}: granularity must be 'pair' or (image-pair methods only) 'view', "
            f"got {granularity!r} for a {track} method"
        )
    command = need(run, "command", list, "[run] ")
    if not command or not all(isinstance(a, str) for a in command):
        raise TexmorphError(
            f"{path}: [run] command must be a non-empty list of strings (an argument list; no "
            'shell), e.g. ["{python}", "{spec_dir}/morph.py", "--task", "{task}"]'
        )
    given = [k for k in ("python", "venv") if k in run] + (["[env]"] if "env" in doc else [])
    if len(given) > 1:
        raise TexmorphError(f"{path}: give one of [run] python, [run] venv and an [env] table, got {given}")
    python = ""
    if "python" in run:
        python = _interpreter(path.parent, need(run, "python", str, "[run] "))
    elif "venv" in run:
        python = str(_resolve(path.parent, need(run, "venv", str, "[run] ")) / "bin" / "python")
    environment = _read_env(path, doc["env"]) if "env" in doc else None
    if "{python}" in " ".join(command) and not python and environment is None:
        raise TexmorphError(
            f"{path}: [run] command uses {{python}} but gives no interpreter: add an [env] table "
            "(texmorph builds the environment), or [run] python or venv"
        )
    timeout = check_timeout(run.get("timeout_s", 3600), f"{path}: [run] ")
    env = run.get("env", {})
    if not isinstance(env, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in env.items()):
        raise TexmorphError(f"{path}: [run] env must be a table of strings")
    ours = sorted(k for k in env if k.startswith(_DROPPED_PREFIX) or k in _DROPPED_ENV)
    if ours:
        raise TexmorphError(
            f"{path}: [run] env may not set {ours}: a program does not get texmorph's data paths "
            "or interpreter settings"
        )
    inputs = tuple(doc.get("inputs", _DEFAULT_INPUTS[track]))
    bad = [i for i in inputs if i not in INPUTS]
    if bad:
        raise TexmorphError(f"{path}: unknown inputs {bad}; known: {list(INPUTS)}")
    science = _read_config(path, doc.get("config", {}))
    for name in _CONFIG_PLACEHOLDER.findall(" ".join(command)):
        if name not in science:
            raise TexmorphError(
                f"{path}: [run] command uses {{config.{name}}}, but [config] has no {name!r}; "
                f"[config] keys: {sorted(science) or '(none)'}"
            )

    fields: list[tuple[str, str, Any]] = [(k, typ, dataclasses.field(default=v)) for k, (typ, v) in science.items()]
    fields.append(("timeout_s", "float", dataclasses.field(default=timeout, metadata={PROVENANCE: True})))
    config = dataclasses.make_dataclass(
        f"ExternalConfig_{mid.replace('-', '_')}",
        fields,
        frozen=True,
        namespace={"__post_init__": _check_config, "_method_id": mid},
    )
    config.__module__ = __name__
    program = ExternalProgram(
        spec_file=str(path),
        spec_sha256=hashlib.sha256(raw).hexdigest(),
        command=tuple(command),
        python=python,
        granularity=granularity,
        env=tuple(sorted(env.items())),
        environment=environment,
    )
    return ExternalSpec(
        id=mid,
        name=str(doc.get("name", mid)),
        version=str(doc.get("version", "1")),
        description=str(doc.get("description", f"external program ({path.name})")),
        track=track,
        implementation="texmorph.external:ExternalMethod",
        inputs=inputs,
        outputs=("rgba",),
        config=config,
        url=str(doc.get("url", "")),
        paper=str(doc.get("paper", "")),
        license=str(doc.get("license", "")),
        program=program,
    )


def _check_config(self: Any) -> None:
    """``__post_init__`` of an external method's config: what ``--set`` may not make of it."""
    check_timeout(self.timeout_s, f"method {self._method_id!r}: ")


def _read_config(path: Path, table: Any) -> dict[str, tuple[str, Any]]:
    """The ``[config]`` table as ``{key: (type, default)}``: bool, int, float (finite), str, or a
    list of one of those (a tuple)."""
    if not isinstance(table, dict):
        raise TexmorphError(f"{path}: config must be a table ([config] KEY = VALUE), got {type(table).__name__}")
    out: dict[str, tuple[str, Any]] = {}
    for key, value in table.items():
        if not _CONFIG_KEY.match(key) or keyword.iskeyword(key) or key in _RESERVED:
            raise TexmorphError(
                f"{path}: [config] key {key!r} must match [a-z_][a-z0-9_]*, not be a Python keyword "
                f"and not be one of {list(_RESERVED)} (set in [run])"
            )
        typ = _scalar_type(value)
        if typ is None and isinstance(value, list):
            kinds = {_scalar_type(v) for v in value}
            if kinds <= {"int", "float"} and kinds:
                kinds = {"float"} if "float" in kinds else {"int"}
                value = [float(v) for v in value] if kinds == {"float"} else value
            if len(kinds) <= 1 and None not in kinds:
                typ, value = f"tuple[{next(iter(kinds), 'str')}, ...]", tuple(value)
        if typ is None:
            raise TexmorphError(
                f"{path}: [config] {key} = {value!r}: a value must be a bool, an integer, a finite "
                "float, a string or a list of one of those"
            )
        out[key] = (typ, value)
    return out


def _scalar_type(value: Any) -> str | None:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "int"
    if isinstance(value, float):
        return "float" if math.isfinite(value) else None
    if isinstance(value, str):
        return "str"
    return None


def _read_env(path: Path, table: Any) -> Environment:
    """The ``[env]`` table, with the key that names its folder: a hash of the interpreter asked
    for, the requirements and the requirements file's content."""
    if not isinstance(table, dict):
        raise TexmorphError(f"{path}: env must be a table ([env] python / requirements / requirements_file)")
    unknown = sorted(set(table) - _ENV)
    if unknown:
        raise TexmorphError(f"{path}: unknown keys in [env] {unknown}; allowed: {sorted(_ENV)}")
    python = table.get("python", "")
    if not isinstance(python, str):
        raise TexmorphError(
            f"{path}: [env] python must be a string (an interpreter's path or name, e.g. 'python3.11'), got {python!r}"
        )
    reqs = table.get("requirements", [])
    if not isinstance(reqs, list) or not all(isinstance(r, str) and r.strip() for r in reqs):
        raise TexmorphError(f"{path}: [env] requirements must be a list of pip requirement strings, got {reqs!r}")
    req_file, req_text = "", None
    if "requirements_file" in table:
        if not isinstance(table["requirements_file"], str):
            raise TexmorphError(f"{path}: [env] requirements_file must be a path (relative to this file)")
        f = _resolve(path.parent, table["requirements_file"])
        if not f.is_file():
            raise TexmorphError(f"{path}: [env] requirements_file {f} does not exist")
        req_file, req_text = str(f), f.read_text(encoding="utf-8", errors="replace")
    creator = _interpreter(path.parent, python) if python else ""
    blob = json.dumps(
        {
            "python": python or f"texmorph's python {sys.version_info[0]}.{sys.version_info[1]}",
            "requirements": list(reqs),
            "requirements_file": req_text,
        },
        sort_keys=True,
    )
    return Environment(
        python=creator,
        requirements=tuple(reqs),
        requirements_file=req_file,
        key=hashlib.sha256(blob.encode()).hexdigest(),
    )


def _resolve(base: Path, p: str) -> Path:
    q = Path(p).expanduser()
    return q if q.is_absolute() else (base / q)


def _interpreter(base: Path, p: str) -> str:
    """A path (relative to the spec's folder) as an absolute path; a bare name (``python3.11``)
    as it is, for PATH."""
    return p if "/" not in p else str(_resolve(base, p))


def _copy(src: Path, dst: Path) -> None:
    """Copies, never links: the program must not be able to change the split (or the object cache)."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    if src.is_dir():
        shutil.copytree(src, dst, dirs_exist_ok=True)
    else:
        shutil.copy2(src, dst)


# -- environments ([env]) -------------------------------------------------------------------


def environment_dir(env: Environment, data: Path | None = None) -> Path:
    """Where the environment of ``env`` lives: ``<data>/envs/<key[:16]>`` (shared by every
    method file that declares the same environment)."""
    from .home import data_dir

    return data_dir(data) / "envs" / env.key[:16]


def install_environment(
    spec: ExternalSpec, data: Path | None = None, force: bool = False, say: Callable[[str], None] | None = None
) -> Path:
    """The interpreter of ``spec``'s ``[env]`` environment, created first when it is not there
    (``python -m venv``, then ``pip install`` of the requirements, logged to ``install.log``
    in its folder), or again with ``force``. Concurrent calls wait for one another."""
    import fcntl

    prog = spec.program
    if prog is None or prog.environment is None:
        raise TexmorphError(f"method {spec.id!r} declares no [env] table; texmorph builds no environment for it")
    env = prog.environment
    say = say or (lambda msg: print(msg, file=sys.stderr, flush=True))
    root = environment_dir(env, data)
    marker, python = root / "texmorph-env.json", root / "bin" / "python"
    root.parent.mkdir(parents=True, exist_ok=True)
    with open(root.parent / f"{root.name}.lock", "a") as lock:
        fcntl.flock(lock.fileno(), fcntl.LOCK_EX)
        if marker.is_file() and python.exists() and not force:
            return python
        if root.exists():
            shutil.rmtree(root)
        t0 = time.perf_counter()
        creator = env.python or sys.executable
        n = len(env.requirements) + (1 if env.requirements_file else 0)
        say(
            f"method {spec.id!r}: creating its environment in {root} ({Path(creator).name} -m venv"
            f"{', then pip' if n else ''}; once, then reused)"
        )
        log = root.parent / f"{root.name}.install.log"
        try:
            _run_logged(
                [creator, "-m", "venv", str(root)],
                log,
                Path(prog.spec_file).parent,
                "w",
                f"method {spec.id!r}: cannot create a virtualenv with {creator!r}",
            )
            pip = [str(python), "-m", "pip", "install", "--disable-pip-version-check", "--no-input"]
            if env.requirements_file:
                pip += ["-r", env.requirements_file]
            if n:
                what = [
                    *env.requirements,
                    *([f"-r {Path(env.requirements_file).name}"] if env.requirements_file else []),
                ]
                say(f"method {spec.id!r}: pip install {' '.join(what)} (log: {log})")
                _run_logged(
                    [*pip, *env.requirements],
                    log,
                    Path(prog.spec_file).parent,
                    "a",
                    f"method {spec.id!r}: installing the requirements of [env] failed",
                )
        except BaseException:
            shutil.rmtree(root, ignore_errors=True)
            raise
        shutil.copyfile(log, root / "install.log")
        log.unlink()
        marker.write_text(
            json.dumps(
                {
                    "format": "texmorph-environment",
                    "key": env.key,
                    "python": env.python or sys.executable,
                    "requirements": list(env.requirements),
                    "requirements_file": env.requirements_file,
                    "spec_file": prog.spec_file,
                    "seconds": round(time.perf_counter() - t0, 1),
                },
                indent=1,
            )
            + "\n"
        )
        say(f"method {spec.id!r}: environment ready in {time.perf_counter() - t0:.1f} s")
    return python


def _run_logged(argv: list[str], log: Path, cwd: Path, mode: str, what: str) -> None:
    """Run an installation step with its output appended to ``log``; a failure says what failed
    and quotes the log's tail."""
    with open(log, mode + "b") as fh:
        fh.write(f"$ {' '.join(argv)}\n".encode())
        fh.flush()
        try:
            rc = subprocess.run(
                argv, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, cwd=cwd, env=_clean_env()
            ).returncode
        except OSError as e:
            raise TexmorphError(f"{what}: {e.strerror}") from None
    if rc != 0:
        raise TexmorphError(f"{what} (exit status {rc}). Log tail ({log}):\n{_tail(log)}")


def _clean_env(extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """texmorph's environment without its interpreter settings and data paths (``TEXMORPH_*``):
    a program must not find the split or the caches through it."""
    env = {k: v for k, v in os.environ.items() if k not in _DROPPED_ENV and not k.startswith(_DROPPED_PREFIX)}
    venv = os.environ.get("VIRTUAL_ENV")
    if venv and "PATH" in env:  # an activated texmorph venv: its python is not the program's
        env["PATH"] = os.pathsep.join(p for p in env["PATH"].split(os.pathsep) if Path(p) != Path(venv) / "bin")
    env.update(extra or {})
    return env


# -- the adapter ----------------------------------------------------------------------------


class ExternalMethod:
    """Runs an external method's program (see the module docstring)."""

    def __init__(self, spec: MethodSpec, config: Any):
        prog = getattr(spec, "program", None)
        if not isinstance(prog, ExternalProgram):
            raise TexmorphError(
                f"method {spec.id!r}: texmorph.external:ExternalMethod runs specs read by "
                "texmorph.external.load_method_file (they carry the program)"
            )
        self.spec, self.config, self.program = spec, config, prog
        self._inputs: MethodInputs | None = None
        self._work: Path | None = None
        self._frames: dict[tuple[str, float], Path] = {}
        self._extra: dict[str, Any] = {}  # cameras asked for that are not evaluation cameras (multiview)
        self._runs = 0
        # [env]: built on first use (eval, test-method), before any pair runs
        self._python = (
            str(install_environment(cast(ExternalSpec, spec))) if prog.environment is not None else prog.python
        )  # a spec that carries a program is load_method_file's ExternalSpec

    # -- preparing and running -------------------------------------------------------
    def prepare(self, inputs: MethodInputs, workdir: Path, progress: Any) -> None:
        self._inputs, self._work = inputs, Path(workdir).resolve()  # the program runs elsewhere: absolute paths
        self._frames.clear()
        self._extra.clear()
        if inputs.times:
            self._run(tuple(inputs.times), progress=progress)

    def _science(self) -> dict[str, Any]:
        """The config as the program gets it (task.json, ``{config}``): its science, as JSON."""
        return json.loads(json.dumps(self.spec.config_dict(self.config)))

    def _write_input(self, root: Path, cameras: list[str]) -> None:
        inp = self._inputs
        assert inp is not None
        if root.exists():
            shutil.rmtree(root)
        root.mkdir(parents=True)
        if inp.source is not None:
            _copy(Path(inp.source.root), root / "source")
        if inp.target is not None:
            _copy(Path(inp.target.root), root / "target")
        cams = {c: (inp.cameras[c] if c in inp.cameras else self._extra[c]).to_json() for c in cameras}
        (root / "eval").mkdir(parents=True, exist_ok=True)
        (root / "eval" / "cameras.json").write_text(
            json.dumps({"camera_convention": "opengl", "cameras": cams}, indent=1)
        )
        for c in cameras:
            if c in inp.endpoints:
                ga, gb = inp.endpoints[c]
                _copy(Path(ga), root / "eval" / "source" / f"{c}.png")
                _copy(Path(gb), root / "eval" / "target" / f"{c}.png")

    def _run(self, times: tuple[float, ...], cameras: list[str] | None = None, progress: Any = None) -> None:
        inp, work = self._inputs, self._work
        if inp is None or work is None:
            raise TexmorphError(f"method {self.spec.id!r}: render before prepare")
        cams = cameras or list(inp.cameras)
        groups = [[c] for c in cams] if self.program.granularity == "view" else [cams]
        science = self._science()
        for group in groups:
            self._runs += 1
            run_dir = work / f"run-{self._runs:03d}"
            self._write_input(run_dir / "input", group)
            out = run_dir / "output"
            out.mkdir(parents=True, exist_ok=True)
            task = {
                "format": "texmorph-task",
                "format_version": TASK_FORMAT_VERSION,
                "pair": inp.pair_id,
                "track": self.spec.track,
                "times": list(times),
                "resolution": list(inp.resolution),
                "background": list(inp.background),
                "cameras": group,
                "config": science,
                "input": str(run_dir / "input"),
                "output": str(out),
                "frames": "<output>/<camera>/<k>.png, k = 000 .. len(times) - 1: 8-bit RGBA PNG, straight alpha",
            }
            (run_dir / "task.json").write_text(json.dumps(task, indent=1))
            fill = {
                "{python}": self._python,
                "{task}": str(run_dir / "task.json"),
                "{input}": str(run_dir / "input"),
                "{output}": str(out),
                "{spec_dir}": str(Path(self.program.spec_file).parent),
                "{config}": json.dumps(science, sort_keys=True),
            }
            argv = [_fill(a, fill, science) for a in self.program.command]
            if progress:
                where = ", ".join(group) if len(group) < 3 else f"{len(group)} cameras"
                progress(0, 1, f"running {Path(argv[0]).name} ({where})")
            self._call(argv, run_dir)
            for c in group:
                for k, t in enumerate(times):
                    f = out / c / f"{k:03d}.png"
                    if not f.is_file():
                        raise TexmorphError(
                            f"method {self.spec.id!r}: the program exited without writing {f.relative_to(run_dir)} "
                            f"(camera {c}, t = {t}); it must write <output>/<camera>/<k>.png for every camera and "
                            f"k = 000 .. {len(times) - 1:03d}. {self._log_tail(run_dir / 'log.txt')}"
                        )
                    self._frames[c, float(t)] = f

    def _log_tail(self, log: Path) -> str:
        """'Log tail (<log relative to the run folder>): ...', capped: it goes into results.json."""
        work = self._work
        try:
            where = log.relative_to(work.parent.parent) if work is not None else log.name
        except ValueError:
            where = log.name
        return f"Log tail ({where}):\n{_tail(log)}"

    def _call(self, argv: list[str], run_dir: Path) -> None:
        env = _clean_env(dict(self.program.env))
        env["PWD"] = str(run_dir)  # not the folder texmorph was started in (it may be the split's)
        env.pop("OLDPWD", None)
        spec_name = Path(self.program.spec_file).name
        exe = str(run_dir / argv[0]) if "/" in argv[0] else shutil.which(argv[0], path=env.get("PATH"))
        if not exe or not os.access(exe, os.X_OK) or os.path.isdir(exe):
            raise TexmorphError(
                f"method {self.spec.id!r}: cannot start {argv[0]!r} (No such file or directory, or "
                f"not executable); check [run] command and python/venv in {spec_name}"
            )
        log = run_dir / "log.txt"
        t0 = time.perf_counter()
        with open(log, "wb") as fh:
            fh.write(f"$ {' '.join(argv)}\n".encode())
        sup = [
            sys.executable,
            "-I",
            str(_SUPERVISOR),
            "--log",
            str(log),
            "--head",
            str(LOG_HEAD_BYTES),
            "--tail",
            str(LOG_TAIL_BYTES),
            "--",
            *argv,
        ]
        with _sigterm_raises(), open(log, "ab") as err:
            proc = subprocess.Popen(
                sup,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL,
                stderr=err,
                cwd=run_dir,
                env=env,
                start_new_session=True,
            )
            try:
                rc = proc.wait(timeout=self.config.timeout_s)
            except subprocess.TimeoutExpired:
                _stop(proc)
                raise TexmorphError(
                    f"method {self.spec.id!r}: the program timed out after {self.config.timeout_s:g} s "
                    f"(timeout_s in {spec_name}, or --set timeout_s=...) and was killed, with every "
                    f"process it started. {self._log_tail(log)}"
                ) from None
            except BaseException:  # Ctrl-C, SIGTERM: no orphan keeps running
                _stop(proc)
                raise
        if rc != 0:
            raise TexmorphError(
                f"method {self.spec.id!r}: the program exited with status {rc} after "
                f"{time.perf_counter() - t0:.1f} s. {self._log_tail(log)}"
            )

    # -- the Method interface ------------------------------------------------------------
    def render(self, camera: Any, t: float) -> np.ndarray:
        from .imageio import read_rgba

        inp = self._inputs
        if inp is None:
            raise TexmorphError(f"method {self.spec.id!r}: render before prepare")
        cid = inp.camera_id(camera) or next((c for c, cam in self._extra.items() if cam == camera.with_id(c)), "")
        if not cid:
            if self.spec.track != "multiview":
                raise TexmorphError(
                    f"method {self.spec.id!r} is an external image-pair program: it renders at the "
                    f"evaluation cameras {sorted(inp.cameras)} (where the endpoint images are), got "
                    f"camera {camera.id or '(no id)'!r}"
                )
            cid = f"extra-{len(self._extra):03d}"  # a multiview method renders anywhere: one more run
            self._extra[cid] = camera.with_id(cid)
        key = (cid, float(t))
        if key not in self._frames:
            self._run((float(t),), [cid])  # a time or camera the task did not list (e.g. test-method's t = 0.37)
        return read_rgba(self._frames[key], dtype=np.float64)

    def summary(self) -> dict[str, Any]:
        return {"program_runs": self._runs}


def _fill(arg: str, fill: Mapping[str, str], config: Mapping[str, Any]) -> str:
    arg = _CONFIG_PLACEHOLDER.sub(lambda m: _as_arg(config[m.group(1)]), arg)
    for k, v in fill.items():
        arg = arg.replace(k, v)
    return arg


def _as_arg(value: Any) -> str:
    """A config value as one command-line argument: true/false, numbers as Python prints them,
    lists comma-separated."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return ",".join(_as_arg(v) for v in value)
    return str(value)


def _stop(proc: subprocess.Popen) -> None:
    """Stop the supervisor (it kills the program and everything below it, then exits); SIGKILL
    its group if it does not exit within 10 s."""
    try:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=10)
        return
    except (ProcessLookupError, subprocess.TimeoutExpired):
        pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=10)


class _Terminated(SystemExit):
    """SIGTERM while a program ran: raised in the main thread so that the program is stopped on
    the way out; texmorph then exits with status 143."""


@contextlib.contextmanager
def _sigterm_raises() -> Any:
    """For the duration of the block, SIGTERM raises :class:`_Terminated` (main thread only; a
    SIGTERM that is ignored stays ignored). A handler that was installed before runs afterwards."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    prev = signal.getsignal(signal.SIGTERM)
    if prev in (signal.SIG_IGN, None):
        yield
        return

    def on_sigterm(signum: int, frame: Any) -> None:
        raise _Terminated(128 + signum)

    signal.signal(signal.SIGTERM, on_sigterm)
    try:
        yield
    except _Terminated:
        print(
            "texmorph: terminated (SIGTERM); the external program and every process it started were stopped",
            file=sys.stderr,
        )
        signal.signal(signal.SIGTERM, prev)
        if callable(prev):
            prev(signal.SIGTERM, None)
        raise
    finally:
        signal.signal(signal.SIGTERM, prev)


def _tail(log: Path, n: int = _TAIL_LINES) -> str:
    """The last ``n`` lines of ``log``, each cut to a few hundred characters and all to a few
    thousand (a program may print one 20 MB line); says so when it cut."""
    try:
        size = log.stat().st_size
        with open(log, "rb") as f:
            f.seek(max(0, size - 64 * 1024))
            text = f.read().decode("utf-8", errors="replace")
    except OSError:
        return "(no log)"
    lines = text.splitlines()
    cut = False
    if size > 64 * 1024 and lines:
        lines[0] = "[...] " + lines[0]
        cut = True
    lines = lines[-n:]
    half = _TAIL_LINE_CHARS // 2
    out = []
    for line in lines:
        if len(line) > _TAIL_LINE_CHARS:
            line = f"{line[:half]} [... {len(line) - 2 * half} characters cut ...] {line[-half:]}"
            cut = True
        out.append(line)
    joined = "\n".join(out)
    if len(joined) > _TAIL_CHARS:
        joined = "[...]" + joined[-_TAIL_CHARS:]
        cut = True
    if not joined:
        return "(empty log)"
    return joined + (
        f"\n(log tail cut to {n} lines of at most {_TAIL_LINE_CHARS} characters, "
        f"{_TAIL_CHARS} in all; log.txt has {size} bytes)"
        if cut
        else ""
    )
