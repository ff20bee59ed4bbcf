"""External methods: a program in its own environment, run behind the Method interface.

A method that is research code with its own Python, CUDA and weights is declared by a small
TOML file instead of a Python class (docs/external_methods.md)::

    id = "my-morph"
    name = "My morph"
    version = "1"
    track = "image-pair"                 # or "multiview"
    description = "what it does, one line"
    granularity = "pair"                 # or "view" (image-pair: one run per evaluation camera)

    [run]
    python = "../envs/mymorph/bin/python"   # or venv = "../envs/mymorph"; relative to this file
    command = ["{python}", "{spec_dir}/morph.py", "--task", "{task}"]
    timeout_s = 600
    env = { OMP_NUM_THREADS = "2" }

For each pair (or view), texmorph copies exactly the files the method's track allows into
``<work>/input`` (the ``texmorph export`` layout of one pair: ``source/`` and ``target/``
for multiview methods, ``eval/cameras.json`` always, ``eval/source|target/<camera>.png``
for image-pair methods), writes ``task.json`` (times, resolution, background, cameras,
folders), runs ``command`` as an argument list (never through a shell) with the
placeholders ``{python}``, ``{task}``, ``{input}``, ``{output}`` and ``{spec_dir}``
filled in, in a fresh session (so a timeout kills the whole process group), with stdout
and stderr in ``<work>/log.txt``, and reads ``<output>/<camera>/<k>.png`` back (k indexes
the task's times, three digits). A program that fails, hangs or writes too little fails
its pair only, with the tail of its log in the results. Frames are then validated and
scored by the same code as every other method.

Conda environments and containers go into ``command`` itself (``["conda", "run", "-n",
"env", "python", ...]``, ``["docker", "run", "--rm", "-v", "{input}:{input}", ...]``).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import signal
import subprocess
import time
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .errors import TexmorphError, check_id
from .method import INPUTS, TRACKS, MethodInputs, MethodSpec

__all__ = ["load_method_file", "method_files", "ExternalMethod", "ENV_METHOD_FILES", "TASK_FORMAT_VERSION"]

#: os.pathsep-separated TOML files or folders of them, registered like installed methods
ENV_METHOD_FILES = "TEXMORPH_METHOD_FILES"
TASK_FORMAT_VERSION = 1
_TOP = {"id", "name", "version", "track", "description", "granularity", "inputs", "url", "paper", "license", "run"}
_RUN = {"command", "python", "venv", "timeout_s", "env"}
_PLACEHOLDERS = ("{python}", "{task}", "{input}", "{output}", "{spec_dir}")
_DEFAULT_INPUTS = {"image-pair": ("endpoints",), "multiview": ("source_views", "target_views")}
_LOG_TAIL_LINES = 20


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


def load_method_file(path: str | Path) -> MethodSpec:
    """A :class:`MethodSpec` from an external method's TOML file; every error names the file,
    the field and what is allowed."""
    import tomllib

    path = Path(path).expanduser().resolve()
    if not path.is_file():
        raise TexmorphError(f"external method file {path} does not exist")
    try:
        doc = tomllib.loads(path.read_text(encoding="utf-8"))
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
        raise TexmorphError(f"{path}: granularity must be 'pair' or (image-pair methods only) 'view', "
                            f"got {granularity!r} for a {track} method")
    command = need(run, "command", list, "[run] ")
    if not command or not all(isinstance(a, str) for a in command):
        raise TexmorphError(f"{path}: [run] command must be a non-empty list of strings (an argument list; no "
                            "shell), e.g. [\"{python}\", \"{spec_dir}/morph.py\", \"--task\", \"{task}\"]")
    if "python" in run and "venv" in run:
        raise TexmorphError(f"{path}: [run] gives both python and venv; give one")
    python = ""
    if "python" in run:
        python = str(_resolve(path.parent, need(run, "python", str, "[run] ")))
    elif "venv" in run:
        python = str(_resolve(path.parent, need(run, "venv", str, "[run] ")) / "bin" / "python")
    if "{python}" in " ".join(command) and not python:
        raise TexmorphError(f"{path}: [run] command uses {{python}} but neither python nor venv is given")
    timeout = run.get("timeout_s", 3600)
    if not isinstance(timeout, (int, float)) or isinstance(timeout, bool) or timeout <= 0:
        raise TexmorphError(f"{path}: [run] timeout_s must be a positive number of seconds, got {timeout!r}")
    env = run.get("env", {})
    if not isinstance(env, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in env.items()):
        raise TexmorphError(f"{path}: [run] env must be a table of strings")
    inputs = tuple(doc.get("inputs", _DEFAULT_INPUTS[track]))
    bad = [i for i in inputs if i not in INPUTS]
    if bad:
        raise TexmorphError(f"{path}: unknown inputs {bad}; known: {list(INPUTS)}")

    config = dataclasses.make_dataclass(
        f"ExternalConfig_{mid.replace('-', '_')}",
        [("spec_file", str, dataclasses.field(default=str(path))),
         ("command", tuple, dataclasses.field(default=tuple(command))),
         ("python", str, dataclasses.field(default=python)),
         ("timeout_s", float, dataclasses.field(default=float(timeout))),
         ("granularity", str, dataclasses.field(default=granularity)),
         ("env", tuple, dataclasses.field(default=tuple(sorted(env.items()))))],
        frozen=True)
    config.__module__ = __name__
    return MethodSpec(id=mid, name=str(doc.get("name", mid)), version=str(doc.get("version", "1")),
                      description=str(doc.get("description", f"external program ({path.name})")), track=track,
                      implementation="texmorph.external:ExternalMethod", inputs=inputs, outputs=("rgba",),
                      config=config, url=str(doc.get("url", "")), paper=str(doc.get("paper", "")),
                      license=str(doc.get("license", "")))


def _resolve(base: Path, p: str) -> Path:
    q = Path(p).expanduser()
    return q if q.is_absolute() else (base / q)


def _copy(src: Path, dst: Path) -> None:
    """Copies, never links: the program must not be able to change the split (or the object cache)."""
    dst.parent.mkdir(parents=True, exist_ok=True)
    if src.is_dir():
        shutil.copytree(src, dst, dirs_exist_ok=True)
    else:
        shutil.copy2(src, dst)


class ExternalMethod:
    """Runs an external method's program (see the module docstring)."""

    def __init__(self, spec: MethodSpec, config: Any):
        self.spec, self.config = spec, config
        self._inputs: MethodInputs | None = None
        self._work: Path | None = None
        self._frames: dict[tuple[str, float], Path] = {}
        self._runs = 0

    # -- preparing and running -------------------------------------------------------
    def prepare(self, inputs: MethodInputs, workdir: Path, progress: Any) -> None:
        self._inputs, self._work = inputs, Path(workdir)
        self._frames.clear()
        if inputs.times:
            self._run(tuple(inputs.times), progress)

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
        cams = {c: inp.cameras[c].to_json() for c in cameras}
        (root / "eval").mkdir(parents=True, exist_ok=True)
        (root / "eval" / "cameras.json").write_text(json.dumps({"camera_convention": "opengl", "cameras": cams},
                                                               indent=1))
        for c in cameras:
            if c in inp.endpoints:
                ga, gb = inp.endpoints[c]
                _copy(Path(ga), root / "eval" / "source" / f"{c}.png")
                _copy(Path(gb), root / "eval" / "target" / f"{c}.png")

    def _run(self, times: tuple[float, ...], progress: Any = None) -> None:
        inp, work = self._inputs, self._work
        if inp is None or work is None:
            raise TexmorphError(f"method {self.spec.id!r}: render before prepare")
        cams = list(inp.cameras)
        groups = [[c] for c in cams] if self.config.granularity == "view" else [cams]
        for group in groups:
            self._runs += 1
            run_dir = work / f"run-{self._runs:03d}"
            self._write_input(run_dir / "input", group)
            out = run_dir / "output"
            out.mkdir(parents=True, exist_ok=True)
            task = {"format": "texmorph-task", "format_version": TASK_FORMAT_VERSION, "pair": inp.pair_id,
                    "track": self.spec.track, "times": list(times), "resolution": list(inp.resolution),
                    "background": list(inp.background), "cameras": group,
                    "input": str(run_dir / "input"), "output": str(out),
                    "frames": "<output>/<camera>/<k>.png, k = 000 .. len(times) - 1: 8-bit RGBA PNG, straight alpha"}
            (run_dir / "task.json").write_text(json.dumps(task, indent=1))
            fill = {"{python}": self.config.python, "{task}": str(run_dir / "task.json"),
                    "{input}": str(run_dir / "input"), "{output}": str(out),
                    "{spec_dir}": str(Path(self.config.spec_file).parent)}
            argv = [_fill(a, fill) for a in self.config.command]
            if progress:
                progress(0, 1, f"running {Path(argv[0]).name} ({', '.join(group) if len(group) < 3 else f'{len(group)} cameras'})")
            self._call(argv, run_dir)
            for c in group:
                for k, t in enumerate(times):
                    f = out / c / f"{k:03d}.png"
                    if not f.is_file():
                        raise TexmorphError(
                            f"method {self.spec.id!r}: the program exited without writing {f.relative_to(run_dir)} "
                            f"(camera {c}, t = {t}); it must write <output>/<camera>/<k>.png for every camera and "
                            f"k = 000 .. {len(times) - 1:03d}. Log tail:\n{_tail(run_dir / 'log.txt')}")
                    self._frames[c, float(t)] = f

    def _call(self, argv: list[str], run_dir: Path) -> None:
        env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")}
        env.update(dict(self.config.env))
        log = run_dir / "log.txt"
        t0 = time.perf_counter()
        with open(log, "wb") as fh:
            fh.write(f"$ {' '.join(argv)}\n".encode())
            fh.flush()
            try:
                proc = subprocess.Popen(argv, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                        cwd=run_dir, env=env, start_new_session=True)
            except OSError as e:
                raise TexmorphError(f"method {self.spec.id!r}: cannot start {argv[0]!r} ({e.strerror}); check "
                                    f"[run] command and python/venv in {self.config.spec_file}") from None
            try:
                rc = proc.wait(timeout=self.config.timeout_s)
            except subprocess.TimeoutExpired:
                _kill_group(proc)
                raise TexmorphError(f"method {self.spec.id!r}: the program timed out after {self.config.timeout_s:g} s "
                                    f"(timeout_s in {self.config.spec_file}) and was killed. Log tail:\n{_tail(log)}")
            except BaseException:  # Ctrl-C: no orphan keeps running
                _kill_group(proc)
                raise
        if rc != 0:
            raise TexmorphError(f"method {self.spec.id!r}: the program exited with status {rc} after "
                                f"{time.perf_counter() - t0:.1f} s. Log tail ({log}):\n{_tail(log)}")

    # -- the Method interface ------------------------------------------------------------
    def render(self, camera: Any, t: float) -> np.ndarray:
        from .imageio import read_rgba

        inp = self._inputs
        if inp is None:
            raise TexmorphError(f"method {self.spec.id!r}: render before prepare")
        cid = inp.camera_id(camera)
        if not cid:
            raise TexmorphError(f"method {self.spec.id!r} is an external program: it renders at the evaluation "
                                f"cameras {sorted(inp.cameras)}, got camera {camera.id or '(no id)'!r}")
        key = (cid, float(t))
        if key not in self._frames:
            self._run((float(t),))  # a time the task did not list (e.g. test-method's t = 0.37)
        return read_rgba(self._frames[key], dtype=np.float64)

    def summary(self) -> dict[str, Any]:
        return {"program_runs": self._runs}


def _fill(arg: str, fill: Mapping[str, str]) -> str:
    for k, v in fill.items():
        arg = arg.replace(k, v)
    return arg


def _kill_group(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        pass


def _tail(log: Path, n: int = _LOG_TAIL_LINES) -> str:
    try:
        lines = log.read_text(errors="replace").splitlines()
    except OSError:
        return "(no log)"
    return "\n".join(lines[-n:]) or "(empty log)"
