"""The builders of the built-in splits (``test``, ``mini``, ``mini-yaw``, ``full``), which their
records in :mod:`texmorph_datasets.recipes` name: each renders its recipe through
:func:`~texmorph_datasets.builder.build_synthetic_split`; ``full`` adds its real photo pair."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from .builder import build_synthetic_split
from .custom import add_phone_pairs
from .recipes import MINI_RECIPE, MINI_YAW_RECIPE, PHONE_ASSETS, PHONE_PAIR, TEST_RECIPE, full_recipe, phone_root

__all__ = ["build_test", "build_mini", "build_mini_yaw", "build_full"]


def build_test(out: Path, progress: Callable[[float, float, str], None]) -> None:
    build_synthetic_split(TEST_RECIPE, Path(out), progress)


def build_mini(out: Path, progress: Callable[[float, float, str], None]) -> None:
    build_synthetic_split(MINI_RECIPE, Path(out), progress)


def build_mini_yaw(out: Path, progress: Callable[[float, float, str], None]) -> None:
    build_synthetic_split(MINI_YAW_RECIPE, Path(out), progress)


def build_full(out: Path, progress: Callable[[float, float, str], None]) -> None:
    build_synthetic_split(full_recipe(), Path(out), progress)
    root = phone_root()
    if root is not None:
        _add_phone_pair(Path(out), root, progress)


def _add_phone_pair(out: Path, root: Path, progress: Callable[[float, float, str], None]) -> None:
    """``full``'s real photo pair: the MicroPasts axe (its hand-made masks) -> the plaster skull
    (computed masks), through the phone-capture loader; scored like any phone pair, on each
    capture's held-out photos at its endpoint (docs/phone_captures.md, "Scoring phone pairs")."""
    import shutil

    from .phone import load_photo_capture

    tmp = out / ".phone"
    axe_dir, skull_dir = (root / n for n in PHONE_ASSETS)
    caps = []
    for name, photos, masks, category in (
        ("phone-axe", axe_dir, axe_dir / "masks", "axe"),
        ("phone-skull", skull_dir, None, "skull"),
    ):
        caps.append(
            load_photo_capture(
                photos / "images",
                tmp / name,
                masks=masks if masks and masks.is_dir() else None,
                progress=lambda d, n, m, name=name: progress(d, n, f"{name}: {m}"),
                meta={"category": category, "object": name},
            )
        )
    entry = {"id": PHONE_PAIR, "group": "phone", "source": {"id": "phone-axe"}, "target": {"id": "phone-skull"}}
    add_phone_pairs(out, [(entry, caps[0], caps[1])], full_recipe().resolution)
    shutil.rmtree(tmp, ignore_errors=True)
