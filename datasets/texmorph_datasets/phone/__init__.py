"""Phone (real photo) captures: pycolmap SfM on the CPU, masks, normalisation, capture folder.

The entry point is :func:`load_photo_capture`; see docs/phone_captures.md. pycolmap and
OpenCV are imported only when a function needs them.
"""

from .capture import load_photo_capture, object_seeds
from .geometry import Similarity, object_point_mask, texmorph_camera, undistort_points
from .masks import compute_masks, grabcut_mask, mask_iou, match_masks, read_mask
from .model import Reconstruction, RegistrationError, View, load_colmap_model
from .options import SfMOptions
from .sfm import reconstruct

__all__ = [
    "load_photo_capture",
    "reconstruct",
    "load_colmap_model",
    "SfMOptions",
    "Reconstruction",
    "View",
    "RegistrationError",
    "Similarity",
    "texmorph_camera",
    "undistort_points",
    "object_point_mask",
    "object_seeds",
    "match_masks",
    "read_mask",
    "compute_masks",
    "grabcut_mask",
    "mask_iou",
]
