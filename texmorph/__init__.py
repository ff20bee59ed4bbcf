"""texmorph: the open benchmark for textured 3D morphing.

Importing this package is cheap: it loads neither torch, mitsuba, pycolmap nor cv2.
"""

from __future__ import annotations

__version__ = "0.1.0"

from .errors import TexmorphError, UnknownIdError  # noqa: E402
from .metric import MetricSpec, PairCost, PairData, ViewData  # noqa: E402
from .method import Method, MethodInputs, MethodSpec, NoConfig, Resources  # noqa: E402
from .splitspec import SplitSpec  # noqa: E402
from .types import DEFAULT_TIMES, Camera, Capture, Pair, Split  # noqa: E402

__all__ = [
    "__version__",
    "TexmorphError",
    "UnknownIdError",
    "MetricSpec",
    "ViewData",
    "PairData",
    "PairCost",
    "Method",
    "MethodInputs",
    "MethodSpec",
    "NoConfig",
    "Resources",
    "SplitSpec",
    "Camera",
    "Capture",
    "Pair",
    "Split",
    "DEFAULT_TIMES",
]
