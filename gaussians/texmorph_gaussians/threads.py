"""How many threads the compiled kernels use, apart from torch's own.

The CPU rasterizer's kernels (:mod:`.rendering.tiles`), the fused projection's caller and the
stereo sweep share their work out to Python threads (the kernels release the GIL), as many as
:func:`kernel_threads` says: ``torch.get_num_threads()`` unless :func:`serial_torch_ops` holds.

A fit's step at 128 x 128 is some hundreds of small PyTorch operations around the kernels.
Spread over two threads, each waits for the other (libgomp's workers spin after every
operation, on the cores the kernels' threads need), and the step is slower than at one: 42
against 32 ms for the dog of ``mini`` on two cores. :func:`.fitting.fit` runs its steps under
:func:`serial_torch_ops`: torch at one thread, the kernels at the count torch had
(benchmarks/logs/fit-speed-2026-12-21.md).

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
from typing import Iterator

import torch

__all__ = ["kernel_threads", "serial_torch_ops"]

_HELD: list[int] = []  # the kernels' thread counts set by the serial_torch_ops blocks being run, innermost last


def kernel_threads() -> int:
    """The number of threads the compiled kernels share their work out to."""
    return _HELD[-1] if _HELD else max(1, torch.get_num_threads())


@contextlib.contextmanager
def serial_torch_ops() -> Iterator[None]:
    """Run the block with torch's intra-op threads at 1 and the compiled kernels at
    :func:`kernel_threads` (torch's count before the block); both restored on exit. Usable
    as a decorator. It sets process-wide state: other threads' torch operations run serially
    meanwhile."""
    before = torch.get_num_threads()
    _HELD.append(kernel_threads())
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(before)
        _HELD.pop()
