"""Runs one external program so that nothing it starts outlives it (see texmorph.external).

    python -I _supervise.py --log LOG --head BYTES --tail BYTES -- ARGV...

texmorph starts this script in a session of its own, with the program's environment and working
folder. It uses the standard library only and imports nothing from texmorph.

* On Linux it is a child subreaper (``PR_SET_CHILD_SUBREAPER``): every descendant of the program,
  also one that called ``setsid()`` or forked twice to leave its process group, is re-parented to
  it instead of to init, so that it can find them all (walking ``/proc``) and kill them.
* It gets SIGTERM when texmorph dies, by any signal, SIGKILL included (``PR_SET_PDEATHSIG``); the
  program gets SIGKILL when this script dies.
* When the program exits, and on SIGTERM, SIGINT or SIGHUP (texmorph's time-out, an interrupt),
  it kills the program's process group and every process below it, then exits with the program's
  status (128 + N when the program died of signal N; 128 + N when it was itself stopped by N).
* It copies the program's stdout and stderr into LOG, keeping the first ``--head`` and the last
  ``--tail`` bytes of a longer output, with a line that says how much was left out.
"""

from __future__ import annotations

import ctypes
import os
import select
import signal
import sys
import time

PR_SET_PDEATHSIG = 1
PR_SET_CHILD_SUBREAPER = 36


def _prctl(option: int, value: int) -> bool:
    """``prctl(option, value)``; False where there is no prctl (not Linux) or it fails."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return (
            libc.prctl(
                ctypes.c_int(option), ctypes.c_ulong(value), ctypes.c_ulong(0), ctypes.c_ulong(0), ctypes.c_ulong(0)
            )
            == 0
        )
    except (OSError, AttributeError):
        return False


def _descendants(root: int) -> list[int]:
    """Live (not zombie) processes below ``root``, from /proc (empty where there is no /proc)."""
    children: dict[int, list[int]] = {}
    live: set[int] = set()
    try:
        names = os.listdir("/proc")
    except OSError:
        return []
    for name in names:
        if not name.isdigit():
            continue
        try:
            with open(f"/proc/{name}/stat", "rb") as f:
                data = f.read()
            fields = data[data.rindex(b")") + 2 :].split()
            state, ppid = fields[0], int(fields[1])
        except (OSError, ValueError, IndexError):
            continue
        children.setdefault(ppid, []).append(int(name))
        if state not in (b"Z", b"X"):
            live.add(int(name))
    out, todo = [], [root]
    while todo:
        for c in children.get(todo.pop(), []):
            out.append(c)
            todo.append(c)
    return [p for p in out if p in live]


def _reap(program: int, status: list[int]) -> bool:
    """Reap every exited child; records the program's wait status. False when no child is left."""
    while True:
        try:
            pid, st = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return False
        if pid == 0:
            return True
        if pid == program:
            status.append(st)


def _kill_all(program: int, status: list[int], subreaper: bool) -> int:
    """SIGKILL the program's group and everything below this process until nothing is left
    (for at most 10 s); returns how many processes other than the program were killed."""
    me, killed = os.getpid(), set()
    for _ in range(1000):
        if not status or not subreaper:  # an unreaped program's pid cannot be reused: its group is safe to kill
            try:
                os.killpg(program, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        live = _descendants(me)
        for p in live:
            try:
                os.kill(p, signal.SIGKILL)
                if p != program:
                    killed.add(p)
            except (ProcessLookupError, PermissionError):
                pass
        _reap(program, status)
        if not live and status:
            break
        time.sleep(0.01)
    return len(killed)


class _CappedLog:
    """The first ``head`` bytes as they come, then a rolling window of the last ``tail`` bytes."""

    def __init__(self, path: str, head: int, tail: int):
        self.f = open(path, "ab", buffering=0)
        self.head, self.tail = head, tail
        self.written = self.dropped = 0
        self.window = bytearray()

    def write(self, data: bytes) -> None:
        room = max(0, self.head - self.written)
        if room:
            self.f.write(data[:room])
            self.written += min(room, len(data))
            data = data[room:]
        if data:
            self.window += data
            if len(self.window) > self.tail:
                cut = len(self.window) - self.tail
                self.dropped += cut
                del self.window[:cut]

    def note(self, line: str) -> None:
        self.window += f"\ntexmorph: {line}\n".encode()

    def close(self) -> None:
        if self.dropped:
            total = self.written + self.dropped + len(self.window)
            self.f.write(
                f"\n[texmorph: the program's output was {total} bytes; "
                f"the log keeps the first {self.written} and the last {len(self.window)}, "
                f"{self.dropped} bytes in between were left out]\n".encode()
            )
        self.f.write(bytes(self.window))
        self.f.close()


def main(argv: list[str]) -> int:
    if "--" not in argv:
        print("usage: _supervise.py --log LOG --head BYTES --tail BYTES -- ARGV...", file=sys.stderr)
        return 2
    opts, cmd = argv[: argv.index("--")], argv[argv.index("--") + 1 :]
    kw = dict(zip(opts[0::2], opts[1::2]))
    log = _CappedLog(kw["--log"], int(kw["--head"]), int(kw["--tail"]))
    parent = os.getppid()
    subreaper = _prctl(PR_SET_CHILD_SUBREAPER, 1)
    _prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    stop: list[int] = []
    for s in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
        signal.signal(s, lambda signum, frame: stop.append(signum))
    if os.getppid() != parent:  # texmorph died before the death signal was armed
        stop.append(signal.SIGTERM)
    r, w = os.pipe()
    me = os.getpid()
    program = os.fork()
    if program == 0:
        try:
            os.close(r)
            os.setpgid(0, 0)
            _prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
            if os.getppid() != me:
                os._exit(137)
            for s in (signal.SIGTERM, signal.SIGINT, signal.SIGHUP):
                signal.signal(s, signal.SIG_DFL)
            null = os.open(os.devnull, os.O_RDONLY)
            os.dup2(null, 0)
            os.dup2(w, 1)
            os.dup2(w, 2)
            os.close(w)
            os.execvp(cmd[0], cmd)
        except OSError as e:
            os.write(2, f"texmorph: cannot start {cmd[0]!r}: {e.strerror}\n".encode())
        os._exit(127)
    os.close(w)
    status: list[int] = []
    reading = True
    while not stop and not status:
        if reading:
            try:
                ready, _, _ = select.select([r], [], [], 0.1)
            except InterruptedError:
                ready = []
            if ready:
                data = os.read(r, 1 << 16)
                if data:
                    log.write(data)
                else:
                    reading = False
        else:
            time.sleep(0.1)
        _reap(program, status)
    stopped = stop[0] if stop and not status else 0
    left = _kill_all(program, status, subreaper)
    if reading:  # what the killed processes wrote last; every writer is gone, so EOF comes
        while select.select([r], [], [], 1.0)[0]:
            data = os.read(r, 1 << 16)
            if not data:
                break
            log.write(data)
    if stopped:
        log.note(
            f"stopped by signal {stopped} ({signal.Signals(stopped).name}): the program and every process "
            "it started were killed"
        )
        code = 128 + stopped
    elif status and os.WIFSIGNALED(status[0]):
        sig = os.WTERMSIG(status[0])
        log.note(f"the program was killed by signal {sig} ({signal.Signals(sig).name})")
        code = 128 + sig
    else:
        code = os.WEXITSTATUS(status[0]) if status else 1
    if left and not stopped:
        log.note(f"the program exited and left {left} process(es) running; they were killed")
    log.close()
    return code


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
