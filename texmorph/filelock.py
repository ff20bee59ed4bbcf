"""An exclusive lock on a file, for caches that several processes fill: one process computes an
entry while the others wait, then read it.

>>> import tempfile, pathlib
>>> p = pathlib.Path(tempfile.mkdtemp()) / "entry.lock"
>>> with exclusive(p):
...     p.is_file()
True
"""

from __future__ import annotations

import contextlib
import fcntl
from pathlib import Path
from typing import Callable, Iterator

__all__ = ["exclusive"]


@contextlib.contextmanager
def exclusive(path: str | Path, waiting: Callable[[], None] = lambda: None) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``path`` (created if missing) for the block: blocking, after
    calling ``waiting()`` once if another process holds it; released by the kernel if the process
    dies, so a crashed holder never leaves the entry locked."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as fh:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            waiting()
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
