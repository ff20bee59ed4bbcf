"""pycolmap's log: COLMAP's lines go to a file beside the model, not to the user's terminal."""

from __future__ import annotations

import contextlib
import os
import sys
import time
from pathlib import Path
from typing import Any, Iterator

__all__ = ["ColmapLog", "SFM_LOG"]


#: the name of the file, in a capture's ``colmap/`` folder (``reconstruct``: in its work folder),
#: that gets pycolmap's log lines and the loader's own log records
SFM_LOG = "sfm.log"


class ColmapLog:
    """pycolmap's log lines (COLMAP logs through glog, from C++, to file descriptor 2: hundreds
    of lines per capture) go to ``path`` instead of the terminal while a pycolmap call runs
    (``with log.capturing(): pycolmap...``); between the calls the terminal is the user's, for
    their progress. :meth:`note` writes a line of ours between glog's (the stage that follows).

    The file descriptor, not ``sys.stderr``, is redirected: glog writes to it directly. A
    Python callback that pycolmap calls in the middle of a call (the mapper's next-image
    callback) reports through :meth:`to_terminal`.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._saved: int | None = None  # the terminal's file descriptor while fd 2 is the log
        self._file: Any = None

    def __enter__(self) -> "ColmapLog":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "w", buffering=1)  # a new log for each run
        return self

    def __exit__(self, *exc: object) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def note(self, msg: str) -> None:
        if self._file is not None:
            self._file.write(f"texmorph {time.strftime('%Y-%m-%d %H:%M:%S')}: {msg}\n")

    @contextlib.contextmanager
    def capturing(self) -> Iterator[None]:
        """File descriptor 2 points at the log for the block (nested blocks are one)."""
        if self._saved is not None or self._file is None:
            yield
            return
        self._redirect()
        try:
            yield
        finally:
            self._restore()

    @contextlib.contextmanager
    def to_terminal(self) -> Iterator[None]:
        """The terminal back for the block, inside :meth:`capturing` (a progress report)."""
        if self._saved is None:
            yield
            return
        self._restore()
        try:
            yield
        finally:
            self._redirect()

    def _redirect(self) -> None:
        sys.stderr.flush()
        self._file.flush()
        self._saved = os.dup(2)
        os.dup2(self._file.fileno(), 2)

    def _restore(self) -> None:
        sys.stderr.flush()
        os.dup2(self._saved, 2)
        os.close(self._saved)
        self._saved = None
