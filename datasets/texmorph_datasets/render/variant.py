"""Choose a Mitsuba variant without ever crashing the process.

``llvm_ad_rgb`` is ~8x faster than ``scalar_rgb`` on CPU but needs an LLVM shared
library (16 or newer). Dr.Jit *aborts the whole process* (no Python exception) when it
meets an unsupported LLVM (e.g. 15), so every candidate library is tried in a child
process (``sys.executable -c ...`` that sets the variant and renders a tiny scene). The
first library that works is exported as ``DRJIT_LIBLLVM_PATH`` before Mitsuba is
imported here. The answer is cached for the process and on disk (keyed by the Python
executable and the Mitsuba / Dr.Jit versions and the library path).

``TEXMORPH_MITSUBA_VARIANT`` forces a variant (``scalar_rgb``, ``llvm_ad_rgb``, ...).
"""

from __future__ import annotations

import glob
import json
import os
import re
import subprocess
import sys
from dataclasses import asdict, dataclass
from pathlib import Path

from texmorph.errors import TexmorphError

__all__ = ["VariantChoice", "llvm_candidates", "probe_llvm", "choose_variant", "use_choice", "activate", "ENV_VARIANT"]

ENV_VARIANT = "TEXMORPH_MITSUBA_VARIANT"
ENV_LLVM = "DRJIT_LIBLLVM_PATH"
MIN_LLVM = 16

_PROBE = r"""
import sys
import mitsuba as mi
mi.set_variant(sys.argv[1])
scene = mi.load_dict({
    "type": "scene",
    "shape": {"type": "sphere"},
    "light": {"type": "constant"},
    "integrator": {"type": "path", "hide_emitters": True},
    "sensor": {"type": "perspective", "fov": 60,
               "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 4], target=[0, 0, 0], up=[0, 1, 0]),
               "film": {"type": "hdrfilm", "width": 8, "height": 8, "pixel_format": "rgba"}},
})
import numpy as np
img = np.array(mi.render(scene, spp=4))
assert img.shape == (8, 8, 4) and np.isfinite(img).all() and img[4, 4, 3] > 0.5, img.shape
print("TEXMORPH_PROBE_OK", mi.__version__)
"""


@dataclass(frozen=True)
class VariantChoice:
    variant: str
    llvm_path: str | None  # the DRJIT_LIBLLVM_PATH that worked (None: Dr.Jit's own search)
    reason: str


_CHOICE: VariantChoice | None = None


def _llvm_major(path: str) -> int | None:
    m = re.search(r"libLLVM[-.]?(?:so\.)?(\d+)", os.path.basename(path)) or re.search(r"llvm-(\d+)", path)
    return int(m.group(1)) if m else None


def llvm_candidates() -> list[str | None]:
    """Libraries to try, best first: ``$DRJIT_LIBLLVM_PATH``, system LLVM 19..16, then
    ``None`` (let Dr.Jit search). Libraries older than LLVM 16 are skipped."""
    found: list[str] = []
    env = os.environ.get(ENV_LLVM)
    if env:
        found.append(env)
    found += ["/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1", "/usr/lib/x86_64-linux-gnu/libLLVM-19.so"]
    libs = glob.glob("/usr/lib/x86_64-linux-gnu/libLLVM*.so*") + glob.glob("/usr/lib/llvm-*/lib/libLLVM*.so*")
    pattern = sorted(libs, key=lambda p: (-(_llvm_major(p) or 0), p))
    found += pattern
    out: list[str | None] = []
    for p in found:
        major = _llvm_major(p)
        if p in out or not os.path.isfile(p) or (major is not None and major < MIN_LLVM and p != env):
            continue
        out.append(p)
    return out + [None]


def probe_llvm(path: str | None, variant: str = "llvm_ad_rgb", timeout: float = 300.0) -> tuple[bool, str]:
    """Try ``variant`` with ``DRJIT_LIBLLVM_PATH=path`` in a child process: (works, detail)."""
    env = dict(os.environ)
    env.pop(ENV_LLVM, None)
    if path is not None:
        env[ENV_LLVM] = path
    try:
        r = subprocess.run(
            [sys.executable, "-c", _PROBE, variant], env=env, capture_output=True, text=True, timeout=timeout
        )
    except subprocess.TimeoutExpired:
        return False, f"timed out after {timeout:.0f} s"
    if r.returncode == 0 and "TEXMORPH_PROBE_OK" in r.stdout:
        return True, "ok"
    tail = (r.stderr or r.stdout).strip().splitlines()[-1:] or [""]
    return False, f"exit status {r.returncode}: {tail[0][:200]}"


def _cache_file() -> Path:
    from texmorph.splits import data_dir

    return data_dir() / "cache" / "mitsuba-variant.json"


def _cache_key() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        vers = f"mitsuba {version('mitsuba')}, drjit {version('drjit')}"
    except PackageNotFoundError:
        vers = "mitsuba ?"
    return f"{sys.executable} | {vers} | {os.environ.get(ENV_LLVM, '')}"


def _read_disk_cache() -> VariantChoice | None:
    try:
        d = json.loads(_cache_file().read_text())
        if d.get("key") != _cache_key():
            return None
        c = VariantChoice(**d["choice"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    if c.llvm_path is not None and not os.path.isfile(c.llvm_path):
        return None
    return c


def _write_disk_cache(c: VariantChoice) -> None:
    try:
        from texmorph.imageio import atomic_write_bytes

        atomic_write_bytes(_cache_file(), json.dumps({"key": _cache_key(), "choice": asdict(c)}, indent=2).encode())
    except OSError:
        pass  # a read-only home only costs a probe next time


def _find_llvm(variant: str) -> VariantChoice | None:
    tried = []
    for path in llvm_candidates():
        ok, detail = probe_llvm(path, variant)
        if ok:
            return VariantChoice(variant, path, f"{variant} works with {path or 'the default LLVM search'}")
        tried.append(f"{path or 'default search'}: {detail}")
    return VariantChoice("scalar_rgb", None, "no usable LLVM (>= 16) found; tried " + "; ".join(tried))


def choose_variant(refresh: bool = False) -> VariantChoice:
    """The variant to use: ``$TEXMORPH_MITSUBA_VARIANT``, else the (cached) probe result."""
    global _CHOICE
    forced = os.environ.get(ENV_VARIANT, "").strip()
    if _CHOICE is not None and not refresh and (not forced or _CHOICE.variant == forced):
        return _CHOICE
    if forced:
        if forced.startswith("llvm"):
            c = _find_llvm(forced)
            if c is None or c.variant != forced:
                raise TexmorphError(
                    f"{ENV_VARIANT}={forced} but no LLVM library works with it: "
                    f"{c.reason if c else ''}. Install LLVM >= {MIN_LLVM} or set "
                    f"{ENV_VARIANT}=scalar_rgb"
                )
        else:
            c = VariantChoice(forced, None, f"forced by {ENV_VARIANT}")
    else:
        c = None if refresh else _read_disk_cache()
        if c is None:
            c = _find_llvm("llvm_ad_rgb")
            _write_disk_cache(c)
    _CHOICE = c
    return c


def use_choice(choice: VariantChoice) -> None:
    """Adopt a choice made elsewhere (a render worker reuses its parent's): no probe, no disk cache."""
    global _CHOICE
    _CHOICE = choice


def activate(variant: str = "") -> str:
    """Import Mitsuba with ``variant`` (``""`` = :func:`choose_variant`) set; returns it.

    For an LLVM variant the probed library is exported as ``DRJIT_LIBLLVM_PATH`` first.
    """
    if not variant or variant.startswith("llvm"):
        choice = choose_variant()
        if variant and choice.variant != variant:
            ok_choice = _find_llvm(variant)
            if ok_choice is None or ok_choice.variant != variant:
                raise TexmorphError(f"Mitsuba variant {variant!r} is not usable here: {choice.reason}")
            choice = ok_choice
        if choice.llvm_path is not None:  # read when Dr.Jit first initialises its LLVM backend
            os.environ[ENV_LLVM] = choice.llvm_path
        variant = choice.variant
    import mitsuba as mi

    if variant not in mi.variants():
        raise TexmorphError(f"Mitsuba variant {variant!r} is not available; available: {', '.join(mi.variants())}")
    if mi.variant() != variant:
        mi.set_variant(variant)
    return variant
