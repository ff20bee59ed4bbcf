"""The ``[env]`` table of an external method: a virtualenv texmorph creates once under the data folder
and reuses (shared by every method file that declares the same one)."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable

from ..errors import TexmorphError
from ..filelock import exclusive
from .process import clean_env, tail
from .spec import Environment, ExternalSpec

__all__ = ["environment_dir", "install_environment"]


def environment_dir(env: Environment, data: Path | None = None) -> Path:
    """Where the environment of ``env`` lives: ``<data>/envs/<key[:16]>`` (shared by every
    method file that declares the same environment)."""
    from ..home import data_dir

    return data_dir(data) / "envs" / env.key[:16]


def install_environment(
    spec: ExternalSpec, data: Path | None = None, force: bool = False, say: Callable[[str], None] | None = None
) -> Path:
    """The interpreter of ``spec``'s ``[env]`` environment, created first when it is not there
    (``python -m venv``, then ``pip install`` of the requirements, logged to ``install.log``
    in its folder), or again with ``force``. Concurrent calls wait for one another."""
    prog = spec.program
    if prog is None or prog.environment is None:
        raise TexmorphError(f"method {spec.id!r} declares no [env] table; texmorph builds no environment for it")
    env = prog.environment
    say = say or (lambda msg: print(msg, file=sys.stderr, flush=True))
    root = environment_dir(env, data)
    marker, python = root / "texmorph-env.json", root / "bin" / "python"
    root.parent.mkdir(parents=True, exist_ok=True)
    with exclusive(root.parent / f"{root.name}.lock"):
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
                argv, stdout=fh, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, cwd=cwd, env=clean_env()
            ).returncode
        except OSError as e:
            raise TexmorphError(f"{what}: {e.strerror}") from None
    if rc != 0:
        raise TexmorphError(f"{what} (exit status {rc}). Log tail ({log}):\n{tail(log)}")
