"""How many threads the compiled kernels use, apart from torch's own.

The CPU rasterizer's kernels (:mod:`.rendering.tiles`), the fused projection's caller and the
stereo sweep share their work out to Python threads (the kernels release the GIL), as many as
:func:`kernel_threads` says: ``torch.get_num_threads()`` unless :func:`serial_torch_ops` holds.

A fit's step at 128 x 128 is some hundreds of small PyTorch operations around the kernels.
Spread over two threads, each waits for the other (libgomp's workers spin after every
operation, on the cores the kernels' threads need), and the step is slower than at one: 42
against 32 ms for the dog of ``mini`` on two cores. :func:`.fitting.fit` runs under
:func:`serial_torch_ops`: torch at one thread, the kernels at the count torch had; and
:func:`.fitting.fit_endpoints` runs two fits side by side, each with one thread
(benchmarks/logs/fit-speed-2026-12-21.md).

Some of torch's CPU operators are not repeatable at more than one thread: the backward of an
index (``x[..., j, :]``, an ``index_put`` that accumulates) adds into its output with atomic
float additions from every thread once it has 32768 elements, in whatever order the threads
arrive, and SemMorph3D's training at two threads ended 5.450 and 5.495 from the same inputs in
two processes. :func:`deterministic_torch_ops` runs a block with torch's deterministic
algorithms (on the CPU: those additions in one thread, in order); the training runs under it.

>>> import torch
>>> n = kernel_threads()
>>> with serial_torch_ops():
...     torch.get_num_threads(), kernel_threads() == n
(1, True)
>>> kernel_threads() == torch.get_num_threads()
True
"""

from __future__ import annotations

import contextlib
import threading
from typing import Iterator

import torch

__all__ = ["kernel_threads", "serial_torch_ops", "deterministic_torch_ops"]

_LOCAL = threading.local()  # .held: the kernels' counts of this thread's serial_torch_ops blocks, innermost last


def _held() -> list[int]:
    if not hasattr(_LOCAL, "held"):
        _LOCAL.held = []
    return _LOCAL.held


def kernel_threads() -> int:
    """The number of threads the compiled kernels called from this thread share their work out to."""
    held = _held()
    return held[-1] if held else max(1, torch.get_num_threads())


@contextlib.contextmanager
def serial_torch_ops(kernels: int | None = None) -> Iterator[None]:
    """Run the block with torch's intra-op threads at 1 and the compiled kernels it calls at
    ``kernels`` threads (default :func:`kernel_threads`, i.e. torch's count before the block);
    both restored on exit. Usable as a decorator. Torch's count is the process's: other
    threads' torch operations run serially meanwhile too; the kernels' count is this thread's."""
    if kernels is not None and kernels < 1:
        raise ValueError(f"serial_torch_ops: kernels must be >= 1, got {kernels}")
    before = torch.get_num_threads()
    held = _held()
    held.append(kernel_threads() if kernels is None else int(kernels))
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)
        held.pop()


@contextlib.contextmanager
def deterministic_torch_ops() -> Iterator[None]:
    """Run the block with ``torch.use_deterministic_algorithms(True)`` (an operator with no
    deterministic implementation raises), restored on exit; usable as a decorator. Meant for
    CPU work: on CUDA it also needs ``CUBLAS_WORKSPACE_CONFIG`` set before any matrix product.
    The setting is the process's, not the thread's.

    >>> with deterministic_torch_ops():
    ...     torch.are_deterministic_algorithms_enabled()
    True
    """
    before = torch.are_deterministic_algorithms_enabled()
    warn_only = torch.is_deterministic_algorithms_warn_only_enabled()
    torch.use_deterministic_algorithms(True)
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(before, warn_only=warn_only)
