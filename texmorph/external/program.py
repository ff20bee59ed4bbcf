"""The adapter that runs an external method's program behind the Method interface: per pair (or view) its
inputs copied, ``task.json`` written, the command run under the supervisor, the frames read back."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Mapping, cast

import numpy as np

from ..errors import TexmorphError
from ..method import MethodInputs, MethodSpec
from .environment import install_environment
from .process import LOG_HEAD_BYTES, LOG_TAIL_BYTES, SUPERVISOR, clean_env, sigterm_raises, stop, tail
from .spec import CONFIG_PLACEHOLDER, ExternalProgram, ExternalSpec

__all__ = ["ExternalMethod", "TASK_FORMAT_VERSION"]

TASK_FORMAT_VERSION = 1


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
        return f"Log tail ({where}):\n{tail(log)}"

    def _call(self, argv: list[str], run_dir: Path) -> None:
        env = clean_env(dict(self.program.env))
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
            str(SUPERVISOR),
            "--log",
            str(log),
            "--head",
            str(LOG_HEAD_BYTES),
            "--tail",
            str(LOG_TAIL_BYTES),
            "--",
            *argv,
        ]
        with sigterm_raises(), open(log, "ab") as err:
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
                stop(proc)
                raise TexmorphError(
                    f"method {self.spec.id!r}: the program timed out after {self.config.timeout_s:g} s "
                    f"(timeout_s in {spec_name}, or --set timeout_s=...) and was killed, with every "
                    f"process it started. {self._log_tail(log)}"
                ) from None
            except BaseException:  # Ctrl-C, SIGTERM: no orphan keeps running
                stop(proc)
                raise
        if rc != 0:
            raise TexmorphError(
                f"method {self.spec.id!r}: the program exited with status {rc} after "
                f"{time.perf_counter() - t0:.1f} s. {self._log_tail(log)}"
            )

    # -- the Method interface ------------------------------------------------------------
    def render(self, camera: Any, t: float) -> np.ndarray:
        from ..imageio import read_rgba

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
    arg = CONFIG_PLACEHOLDER.sub(lambda m: _as_arg(config[m.group(1)]), arg)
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
