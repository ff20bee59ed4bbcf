"""An external program for the adapter's process and environment tests (standard library only).

    spawn_program.py TASK MODE [ARG ...]

``cut``: writes the frames of a hard cut by copying the endpoint images (image-pair task).
``daemon-hang``: starts a daemon that leaves the process group (fork, setsid, fork), then hangs.
``daemon-exit``: starts the same daemon, writes the cut's frames and exits 0.
``env``: writes its environment, task, folder and arguments to $REPORT (JSON), then the cut's frames.
``spam``: prints one line of $SPAM_BYTES bytes (default 20 MB) and exits 1.
Every process writes its pid to $PIDS (one a line) when that is set.
"""

import json
import os
import shutil
import sys
import time
from pathlib import Path


def note_pid() -> None:
    if os.environ.get("PIDS"):
        with open(os.environ["PIDS"], "a") as f:
            f.write(f"{os.getpid()}\n")


def daemon() -> None:
    """A grandchild in a session of its own: a process group kill does not reach it."""
    if os.fork() == 0:
        os.setsid()
        if os.fork() == 0:
            note_pid()
            time.sleep(600)
            os._exit(0)
        os._exit(0)
    os.wait()


def cut(task: dict) -> None:
    inp, out = Path(task["input"]), Path(task["output"])
    for cam in task["cameras"]:
        (out / cam).mkdir(parents=True, exist_ok=True)
        for k, t in enumerate(task["times"]):
            side = "source" if t < 0.5 else "target"
            shutil.copyfile(inp / "eval" / side / f"{cam}.png", out / cam / f"{k:03d}.png")


def main() -> int:
    task = json.loads(Path(sys.argv[1]).read_text())
    mode = sys.argv[2]
    note_pid()
    print(f"spawn_program: {mode}, pair {task['pair']}", flush=True)
    if mode == "daemon-hang":
        daemon()
        time.sleep(600)
    if mode == "daemon-exit":
        daemon()
    if mode == "env":
        Path(os.environ["REPORT"]).write_text(
            json.dumps({"environ": dict(os.environ), "task": task, "cwd": os.getcwd(), "argv": sys.argv})
        )
    if mode == "spam":
        sys.stdout.write("y" * int(os.environ.get("SPAM_BYTES", 20_000_000)) + "\n")
        return 1
    cut(task)
    return 0


if __name__ == "__main__":
    sys.exit(main())
