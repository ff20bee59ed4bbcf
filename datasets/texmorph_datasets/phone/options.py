"""Options of the phone-capture loader (one frozen dataclass, a comment per field)."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from texmorph.errors import TexmorphError

__all__ = ["SfMOptions"]

_CAMERA_MODELS = ("SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV", "FULL_OPENCV")
_CAMERA_MODES = ("auto", "single", "per_image")
_MATCHERS = ("auto", "exhaustive", "sequential")
_UP = ("cameras", "orbit_plane")


@dataclass(frozen=True)
class SfMOptions:
    """How photos become a posed, normalised capture (see docs/phone_captures.md).

    The defaults register 48/48 photos of the MicroPasts axe (with its masks) with a median
    camera-centre error of about 0.2% of the orbit radius. What mattered there, measured:
    masking the features (without masks the turntable and its colour chart, which do not
    turn over with the object, make a rigid but wrong model), a camera model with few
    distortion parameters (OPENCV registered 2/48) and keeping the photos' full resolution
    for SIFT (the object covers ~10% of each photo; 1024 px split the model in two).

    >>> SfMOptions().camera_model
    'SIMPLE_RADIAL'
    >>> SfMOptions(resolution=256).resolution
    256
    """

    # --- feature extraction ---------------------------------------------------------
    # COLMAP camera model fitted per camera. SIMPLE_RADIAL (f, cx, cy, k) is robust for a
    # long lens on an object that fills a small part of the frame; OPENCV's 8 parameters
    # over-fit the first pair there (2/48 registered on the axe).
    camera_model: str = "SIMPLE_RADIAL"
    # Which photos share intrinsics: "auto" groups them by EXIF camera and focal length
    # (COLMAP's default), "single" forces one camera, "per_image" gives each photo its own
    # (only for zooming captures: far less constrained).
    camera_mode: str = "auto"
    # Long side, in pixels, at which SIFT runs (-1: the photo's own size). Downscaling a
    # 1296 px axe photo to 1024 lost enough object features to split the model in two.
    max_image_size: int = -1
    # Cap on SIFT features per photo; on a white background the peak threshold, not this
    # cap, limits the count (the axe gets ~1500 per photo inside its mask).
    max_num_features: int = 8192
    # SIFT difference-of-Gaussian peak threshold (COLMAP default 0.02 / 3). Lower finds
    # more features on low-contrast surfaces (weathered bronze), at some extraction time.
    peak_threshold: float = 0.02 / 3
    # Affine-covariant SIFT and domain-size pooling: more robust to strong viewpoint
    # change, about 2-3x slower extraction; off by default (not needed on the axe).
    estimate_affine_shape: bool = False
    domain_size_pooling: bool = False
    # Use the masks (given or computed in a first pass) to drop features on the background
    # during extraction. Essential for turntable captures, where the background does not
    # move with the object; harmless for walk-around captures.
    mask_features: bool = True

    # --- matching -------------------------------------------------------------------
    # "exhaustive" matches every pair (best for <= ~150 photos taken in any order),
    # "sequential" only each photo with its `sequential_overlap` successors (videos,
    # long walks), "auto" picks exhaustive up to 150 photos.
    matcher: str = "auto"
    sequential_overlap: int = 10
    # Re-match each verified pair guided by its epipolar geometry: more inliers per pair,
    # slower matching.
    guided_matching: bool = False
    # Minimum number of geometrically verified matches for a pair to count (COLMAP 15).
    min_num_inliers: int = 15

    # --- incremental mapping --------------------------------------------------------
    # Inliers the initial pair needs (COLMAP 100), and a new image needs to register
    # (COLMAP 30). Lower values register more photos of weakly textured objects, at the
    # risk of wrong poses.
    init_min_num_inliers: int = 100
    abs_pose_min_num_inliers: int = 30
    # Minimum triangulation angle (degrees) of the initial pair (COLMAP 16). Long lenses
    # at a short orbit step may need less.
    init_min_tri_angle: float = 16.0
    # Smallest model COLMAP keeps, and whether it may start further models when the
    # first stops growing (the largest is used).
    min_model_size: int = 10
    multiple_models: bool = True
    # Seed of COLMAP's random number generators (RANSAC, mapper), for repeatable runs.
    seed: int = 0
    # Threads for extraction, matching and mapping (-1: all cores).
    num_threads: int = -1

    # --- quality gate ---------------------------------------------------------------
    # Fraction of the photos that must register; below it a RegistrationError names the
    # unregistered photos and the options to try. Above it but below 1, a warning.
    min_registered_fraction: float = 0.8
    # When fewer than all photos register, try the documented ladder of relaxed options
    # (texmorph_datasets.phone.sfm.LADDER: mapper thresholds, then more SIFT features, then
    # affine-covariant features), cheapest first, and keep the best model; what each step
    # gave is recorded in the capture's metadata (registration.ladder).
    ladder: bool = True
    # The ladder stops at the first step that registers at least this fraction of the
    # photos. On the skull, 0.95 stops after the mapper step (64/66 in 12 s more); 1.0 goes
    # on through re-extraction with more and affine features for one more photo (65/66,
    # about 15 more minutes on 2 cores).
    ladder_until: float = 0.95

    # --- computed masks (when none are given) ----------------------------------------
    # Make the per-view GrabCut masks agree across views: a voted visual hull of them (a
    # voxel stays when inside the masks of at least `mask_hull_vote` of the views that see
    # it, or when it holds a sparse object point), and each view's mask refined by GrabCut
    # against the hull's silhouette, `mask_hull_rounds` times (phone/hull.py). On the axe:
    # IoU against its hand-made masks mean 0.949 -> 0.968, worst view 0.714 -> 0.940 (one
    # round: 0.969 / 0.933; vote 0.9: worst 0.90; 1.0, the strict hull: 0.83). On the skull
    # the second round restores the shadowed back of the cranium that one round still cuts.
    mask_hull: bool = True
    mask_hull_vote: float = 0.95
    mask_hull_rounds: int = 2

    # --- normalisation and output ---------------------------------------------------
    # How +Z is found: "cameras" = the mean of the cameras' up vectors (a photographer
    # holds the camera upright; right for walk-around and single-orbit turntable captures),
    # "orbit_plane" = the normal of the best-fit plane of the camera centres (one orbit
    # whose camera is not upright), with its sign taken from the mean up vector.
    up: str = "cameras"
    # A sparse point belongs to the object when it projects inside the mask in at least
    # this fraction of the views that see it in frame (a silhouette holds every object
    # point, occluded or not: the visual-hull test).
    mask_inlier_fraction: float = 0.9
    # Percentile of the object points' distances from the centre that is scaled to
    # `object_radius` (the rest of the unit sphere is margin for surface the sparse points
    # miss).
    radius_percentile: float = 99.0
    object_radius: float = 0.85
    # Long side of the written images in pixels (aspect kept); 0 keeps the photo size.
    resolution: int = 384
    # Every `test_every`-th registered view (sorted by name, starting with the first: the
    # LLFF convention) goes to transforms_test.json; 0 writes no test views.
    test_every: int = 8

    def __post_init__(self) -> None:
        def choice(name: str, allowed: tuple[str, ...]) -> None:
            if getattr(self, name) not in allowed:
                raise TexmorphError(f"SfMOptions.{name} = {getattr(self, name)!r}; expected one of {list(allowed)}")

        choice("camera_model", _CAMERA_MODELS)
        choice("camera_mode", _CAMERA_MODES)
        choice("matcher", _MATCHERS)
        choice("up", _UP)
        for name, lo, hi in (
            ("min_registered_fraction", 0.0, 1.0),
            ("mask_inlier_fraction", 0.0, 1.0),
            ("ladder_until", 0.0, 1.0),
            ("mask_hull_vote", 0.5, 1.0),
            ("radius_percentile", 50.0, 100.0),
            ("object_radius", 0.01, 1.0),
            ("peak_threshold", 1e-6, 1.0),
        ):
            v = getattr(self, name)
            if not lo <= v <= hi:
                raise TexmorphError(f"SfMOptions.{name} = {v!r}; expected a value in [{lo}, {hi}]")
        if self.resolution < 0 or (0 < self.resolution < 16):
            raise TexmorphError(f"SfMOptions.resolution = {self.resolution}; expected 0 (photo size) or >= 16")
        if self.mask_hull_rounds < 1:
            raise TexmorphError(
                f"SfMOptions.mask_hull_rounds = {self.mask_hull_rounds}; expected >= 1 "
                "(mask_hull=False turns the refinement off)"
            )
        if self.test_every < 0 or self.test_every == 1:
            raise TexmorphError(f"SfMOptions.test_every = {self.test_every}; expected 0 (no test views) or >= 2")

    def to_json(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}
