"""How texmorph runs an external program and an environment's installation: an environment without
texmorph's data paths, the program stopped with everything it started, a log's tail quoted in a message."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any, Mapping

__all__ = [
    "LOG_HEAD_BYTES",
    "LOG_TAIL_BYTES",
    "DROPPED_ENV",
    "DROPPED_PREFIX",
    "SUPERVISOR",
    "clean_env",
    "stop",
    "sigterm_raises",
    "tail",
]

#: what the program's environment never gets: texmorph's own interpreter settings and data paths
DROPPED_ENV = ("PYTHONPATH", "VIRTUAL_ENV", "PYTHONHOME")
DROPPED_PREFIX = "TEXMORPH_"
#: log.txt keeps the first LOG_HEAD_BYTES and the last LOG_TAIL_BYTES of a program's output
LOG_HEAD_BYTES = 4 << 20
LOG_TAIL_BYTES = 1 << 20
#: what an error message (and so results.json and the terminal) quotes of the log
_TAIL_LINES, _TAIL_LINE_CHARS, _TAIL_CHARS = 20, 300, 3000
#: the program's supervisor (texmorph/_supervise.py), run as a script of its own
SUPERVISOR = Path(__file__).parents[1] / "_supervise.py"


def clean_env(extra: Mapping[str, str] | None = None) -> dict[str, str]:
    """texmorph's environment without its interpreter settings and data paths (``TEXMORPH_*``):
    a program must not find the split or the caches through it."""
    env = {k: v for k, v in os.environ.items() if k not in DROPPED_ENV and not k.startswith(DROPPED_PREFIX)}
    venv = os.environ.get("VIRTUAL_ENV")
    if venv and "PATH" in env:  # an activated texmorph venv: its python is not the program's
        env["PATH"] = os.pathsep.join(p for p in env["PATH"].split(os.pathsep) if Path(p) != Path(venv) / "bin")
    env.update(extra or {})
    return env


def stop(proc: subprocess.Popen) -> None:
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
def sigterm_raises() -> Any:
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


def tail(log: Path, n: int = _TAIL_LINES) -> str:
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
