"""The floating-point state a computation runs under, pinned in every thread it uses.

Whether a CPU flushes denormal numbers to zero (x86 MXCSR's FTZ and DAZ bits, AArch64
FPCR.FZ) is a per-thread setting that changes results in the last bits, and those bits
grow over two thousand optimisation steps into a different fit (dog-s0: 38.76 against
38.92 dB). ``torch.set_flush_denormal`` sets it only in the calling thread, torch has no
getter, and threads created later inherit the creating thread's state, so what a fit sees
depends on what ran before it in the process: SemMorph3D's training turns flushing on, and
every fit after the first pair of ``texmorph eval`` ran with it on in the main thread.

:func:`pinned_float_state` sets one state for the duration of a block in the calling
thread and in torch's OpenMP worker threads (reached through libgomp's own entry point),
and restores what each had on exit; the rasterizer's tile threads take their caller's
state at every render (:func:`flushes_denormals` in the caller, ``set_thread_state`` in
the thread). The fits and SemMorph3D's training run under it.

>>> with pinned_float_state(flush_denormal=False):
...     flushes_denormals()
False
"""

from __future__ import annotations

import contextlib
import ctypes
import threading
from typing import Iterator

import numpy as np

__all__ = ["flushes_denormals", "set_thread_state", "worker_states", "pinned_float_state"]

#: the smallest positive float32 denormal: flushed (FTZ) or read as zero (DAZ) by a flushing thread
_TINY = np.array([1], dtype=np.int32).view(np.float32)


def flushes_denormals() -> bool:
    """Whether the calling thread flushes denormal float32 numbers to zero (measured: a
    denormal times one is zero there; torch has no getter)."""
    return float(_TINY[0] * np.float32(1.0)) == 0.0


def set_thread_state(flush_denormal: bool) -> None:
    """Set the calling thread's denormal handling (a no-op where the CPU cannot flush)."""
    import torch

    torch.set_flush_denormal(bool(flush_denormal))


class _OpenMP:
    """torch's OpenMP runtime, found among the loaded libraries: ``GOMP_parallel`` runs a
    function once in each thread of the calling thread's team, which is the team torch's
    parallel operators use (libgomp keeps one pool of threads per calling thread)."""

    _CB = ctypes.CFUNCTYPE(None, ctypes.c_void_p)
    _lib: ctypes.CDLL | None = None
    _searched = False
    _lock = threading.Lock()

    @classmethod
    def lib(cls) -> ctypes.CDLL | None:
        with cls._lock:
            if not cls._searched:
                cls._searched = True
                cls._lib = cls._find()
        return cls._lib

    @classmethod
    def _find(cls) -> ctypes.CDLL | None:
        import torch  # noqa: F401  (loads the OpenMP runtime torch links to)

        try:
            with open("/proc/self/maps") as f:
                paths = sorted(
                    {line.split()[-1] for line in f if "libgomp" in line or "libiomp" in line or "libomp" in line}
                )
        except OSError:  # not Linux: no way to reach the workers
            return None
        for path in paths:
            try:
                lib = ctypes.CDLL(path)
                lib.GOMP_parallel.argtypes = [cls._CB, ctypes.c_void_p, ctypes.c_uint, ctypes.c_uint]
                lib.GOMP_parallel.restype = None
                lib.omp_get_thread_num.restype = ctypes.c_int
            except (OSError, AttributeError):
                continue
            return lib
        return None

    @classmethod
    def thread_number(cls) -> int:
        lib = cls.lib()
        return int(lib.omp_get_thread_num()) if lib is not None else 0

    @classmethod
    def run(cls, fn) -> dict[int, object] | None:
        """``fn()`` in every thread of torch's team (``torch.get_num_threads()`` of them, the
        calling thread as number 0); the results by thread number, or None without OpenMP."""
        import torch

        lib = cls.lib()
        if lib is None:
            return None
        out: dict[int, object] = {}
        errors: list[BaseException] = []

        def body(_: object) -> None:
            try:
                out[lib.omp_get_thread_num()] = fn()
            except BaseException as e:  # noqa: BLE001 - raised below, in the caller
                errors.append(e)

        cb = cls._CB(body)
        lib.GOMP_parallel(cb, None, max(1, torch.get_num_threads()), 0)
        if errors:
            raise errors[0]
        return out


def worker_states() -> list[bool] | None:
    """Whether each of torch's OpenMP threads flushes denormals (thread 0 is the caller), or
    None where the OpenMP runtime cannot be reached."""
    got = _OpenMP.run(flushes_denormals)
    return None if got is None else [bool(got[k]) for k in sorted(got)]


@contextlib.contextmanager
def pinned_float_state(flush_denormal: bool = False) -> Iterator[None]:
    """Run the block with denormals flushed (``True``) or kept (``False``, IEEE arithmetic,
    a fresh process's state) in the calling thread and torch's OpenMP threads; on exit each
    gets back the state it had. Usable as a decorator.

    Where the OpenMP runtime cannot be reached (not Linux, another threading back end) only
    the calling thread is pinned.
    """
    before = flushes_denormals()
    pool_before = _OpenMP.run(flushes_denormals)
    flag = bool(flush_denormal)
    if _OpenMP.run(lambda: set_thread_state(flag)) is None:
        set_thread_state(flag)
    try:
        yield
    finally:
        if pool_before is not None:  # each worker back to its own state (a new one: the caller's)
            _OpenMP.run(lambda: set_thread_state(bool(pool_before.get(_OpenMP.thread_number(), before))))
        set_thread_state(before)
