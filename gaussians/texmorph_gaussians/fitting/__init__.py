"""The fitting: 3DGS optimisation of a :class:`~texmorph.types.Capture`, with presets, a cache,
resumable checkpoints and evaluation on held-out views.

The modules: :mod:`.config` (``FitConfig``, the presets, the hashes that key the cache),
:mod:`.train` (the training loop ``fit``), :mod:`.init` (the carving initialisation: visual hull,
stereo and photo carving, the initial Gaussians), :mod:`.stereo` (plane-sweep depths),
:mod:`.strategy` (adaptive density control), :mod:`.optim` (Adam), :mod:`.losses`, :mod:`.fused`
(the compiled SSIM and Adam update), :mod:`.views`, :mod:`.cache` (``fit_cached``, ``fit_endpoints``)
and :mod:`.evaluation` (``evaluate``, ``fit_and_evaluate``).
"""

from .cache import (
    EndpointFits,
    cache_dir_in,
    cache_path,
    fit_cached,
    fit_cached_with_hit,
    fit_endpoints,
    ply_comments_for,
)
from .config import (
    FIT_STAGES,
    FIT_VERSION,
    PRESETS,
    FitConfig,
    capture_hash,
    config_hash,
    preset,
    scaled,
    split_views,
)
from .evaluation import EvalResult, FitReport, evaluate, fit_and_evaluate
from .init import (
    STEREO_MAX_SIDE,
    InitConfig,
    hull_points,
    initial_gaussians,
    photo_carve,
    stereo_carve,
    surface_voxels,
    visual_hull,
)
from .losses import fused_ssim, psnr, ssim
from .optim import GaussianAdam, OptimConfig, trainable
from .strategy import DensifyConfig, DensityStrategy
from .train import Progress, fit
from .views import prepare_views

__all__ = [
    "fit",
    "Progress",
    "FitConfig",
    "InitConfig",
    "OptimConfig",
    "DensifyConfig",
    "PRESETS",
    "preset",
    "scaled",
    "FIT_VERSION",
    "FIT_STAGES",
    "capture_hash",
    "config_hash",
    "fit_cached",
    "fit_cached_with_hit",
    "cache_path",
    "cache_dir_in",
    "ply_comments_for",
    "fit_endpoints",
    "EndpointFits",
    "evaluate",
    "EvalResult",
    "fit_and_evaluate",
    "FitReport",
    "prepare_views",
    "split_views",
    "hull_points",
    "initial_gaussians",
    "visual_hull",
    "photo_carve",
    "stereo_carve",
    "surface_voxels",
    "STEREO_MAX_SIDE",
    "GaussianAdam",
    "trainable",
    "DensityStrategy",
    "ssim",
    "fused_ssim",
    "psnr",
]
