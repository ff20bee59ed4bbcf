"""8-bit PNG input/output with the checks a submission needs.

Frames and ground truth are 8-bit sRGB PNG, RGBA with straight alpha (or RGB with a
declared background). Pillow reads and writes them (it ships with scikit-image's
dependencies, decodes every PNG colour type and reports the mode and bit depth, which
the validator needs to reject 16-bit and palette files).
"""

from __future__ import annotations

import os
import struct
import tempfile
from pathlib import Path

import numpy as np

from .errors import TexmorphError

__all__ = [
    "read_rgba",
    "write_rgba",
    "png_size",
    "inspect_png",
    "PNG_SIGNATURE",
    "atomic_write_bytes",
    "to_uint8",
    "rgb_to_rgba",
]

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def to_uint8(img: np.ndarray) -> np.ndarray:
    """Float [0, 1] -> uint8 with round-half-to-even, clipped."""
    return np.clip(np.rint(np.asarray(img, dtype=np.float64) * 255.0), 0, 255).astype(np.uint8)


def rgb_to_rgba(rgb: np.ndarray, background: tuple[float, float, float]) -> np.ndarray:
    """Alpha for an RGB frame with a declared background (metrics.md): 1 where any channel
    differs from the background by more than 8/255, else 0. ``rgb`` is float [H, W, 3]."""
    bg = np.asarray(background, dtype=np.float64).reshape(1, 1, 3)
    diff = np.abs(np.rint(rgb * 255.0) - np.rint(bg * 255.0)).max(axis=-1)
    alpha = (diff > 8).astype(rgb.dtype)
    return np.concatenate([rgb, alpha[..., None]], axis=-1)


def png_size(path: str | Path) -> tuple[int, int]:
    """(width, height) from the PNG header, without decoding."""
    with open(path, "rb") as f:
        head = f.read(24)
    if len(head) < 24 or head[:8] != PNG_SIGNATURE or head[12:16] != b"IHDR":
        raise TexmorphError(f"{path}: not a PNG file")
    w, h = struct.unpack(">II", head[16:24])
    return int(w), int(h)


def inspect_png(path: str | Path, expected_size: tuple[int, int] | None = None) -> tuple[str | None, dict]:
    """Decode a PNG fully and describe it. Returns ``(problem, info)``; ``problem`` is None
    for an 8-bit RGB/RGBA PNG, else a sentence saying what is wrong with the file.

    With ``expected_size`` (W, H), a header that declares another size is refused *before*
    decoding: a few hundred bytes can declare a 100000 x 100000 image (a decompression bomb).
    """
    from PIL import Image

    path = Path(path)
    with open(path, "rb") as f:
        head = f.read(33)
    if head[:8] != PNG_SIGNATURE:
        return f"not a PNG file (first bytes {head[:8]!r})", {}
    if len(head) < 33 or head[12:16] != b"IHDR":
        return "PNG header (IHDR) is missing or cut short", {}
    # The header, read directly: Pillow silently reduces 16-bit RGBA to 8 bits.
    bit_depth, colour_type = head[24], head[25]
    info = {
        "width": struct.unpack(">I", head[16:20])[0],
        "height": struct.unpack(">I", head[20:24])[0],
        "bit_depth": bit_depth,
        "colour_type": colour_type,
    }
    if expected_size is not None and (info["width"], info["height"]) != tuple(expected_size):
        return (
            f"size {info['width']}x{info['height']} (from the PNG header, not decoded), expected "
            f"{expected_size[0]}x{expected_size[1]}"
        ), info
    if bit_depth == 16:
        return "16-bit PNG; frames must be 8-bit per channel", info
    if colour_type == 3:
        return "palette PNG; frames must be 8-bit RGBA (or RGB)", info
    if colour_type not in (2, 6) or bit_depth != 8:
        kind = {0: "grayscale", 4: "grayscale+alpha"}.get(colour_type, f"colour type {colour_type}")
        return f"{kind} PNG ({bit_depth}-bit); frames must be 8-bit RGBA (or RGB with a declared background)", info
    try:
        with Image.open(path) as im:
            im.load()  # a truncated file fails here
            info["mode"] = im.mode
    except Exception as e:  # Pillow raises several types for corrupt data
        return f"PNG cannot be decoded ({type(e).__name__}: {e})", info
    return None, info


def read_rgba(
    path: str | Path, background: tuple[float, float, float] | None = None, dtype: type = np.float32
) -> np.ndarray:
    """Read an 8-bit RGB(A) PNG as float ``[H, W, 4]`` in [0, 1] (float32 unless ``dtype``).

    An RGB file gets its alpha from ``background`` (see :func:`rgb_to_rgba`); without a
    background an RGB file is opaque.
    """
    from PIL import Image

    with Image.open(path) as im:
        im.load()
        if im.mode not in ("RGBA", "RGB"):
            raise TexmorphError(f"{path}: expected an 8-bit RGBA or RGB PNG, got mode {im.mode!r}")
        arr = np.asarray(im, dtype=dtype) / dtype(255.0)
    if arr.shape[-1] == 3:
        if background is None:
            arr = np.concatenate([arr, np.ones_like(arr[..., :1])], axis=-1)
        else:
            arr = rgb_to_rgba(arr, background).astype(dtype)
    return arr


def follow_umask(path: str | Path, folder: bool = False) -> None:
    """Give ``path`` the mode a plain ``open`` / ``mkdir`` would (0666 / 0777 less the umask).

    ``tempfile.mkstemp`` and ``mkdtemp`` create 0600 files and 0700 folders, which, renamed
    into place, would keep a shared data folder or shared results unreadable by colleagues.
    """
    mask = os.umask(0)
    os.umask(mask)
    os.chmod(path, (0o777 if folder else 0o666) & ~mask)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write to a temporary name in the same folder, then rename: readers never see half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        follow_umask(tmp)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_rgba(path: str | Path, img: np.ndarray) -> None:
    """Write float ``[H, W, 4]`` (or uint8) straight-alpha sRGB as an 8-bit RGBA PNG, atomically."""
    import io

    from PIL import Image

    arr = np.asarray(img)
    if arr.ndim != 3 or arr.shape[-1] not in (3, 4):
        raise TexmorphError(f"write_rgba: image must have shape [H, W, 4] or [H, W, 3], got {list(arr.shape)}")
    if arr.dtype != np.uint8:
        arr = to_uint8(arr)
    buf = io.BytesIO()
    Image.fromarray(arr, mode="RGBA" if arr.shape[-1] == 4 else "RGB").save(buf, format="PNG", compress_level=6)
    atomic_write_bytes(path, buf.getvalue())
