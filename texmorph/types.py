"""Core value types: Camera, Capture, Pair, Split.

All are frozen dataclasses. Arrays inside them are read-only numpy arrays; shapes are
written beside each field. Conventions (the public contract, see docs/formats.md):

* ``Camera.c2w`` is a 4x4 camera-to-world matrix in the OpenGL / NeRF convention:
  the camera looks down its -Z axis, +Y is up, +X is right. ``Camera.opencv_c2w()``
  converts to the OpenCV convention (looks down +Z, +Y down) by flipping the camera's
  Y and Z axes.
* Intrinsics are in pixels; the pixel (i, j) (row i, column j) has its centre at
  image coordinates (x, y) = (j + 0.5, i + 0.5), so a centred principal point is
  ``(cx, cy) = (width / 2, height / 2)``.
* Images are RGBA float in [0, 1], sRGB-encoded, straight (not premultiplied) alpha,
  shape ``[H, W, 4]``.
* Objects are normalised: centred, inside the unit sphere, +Z up.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .errors import TexmorphError, UnknownIdError, check_id

__all__ = ["Camera", "Capture", "Truth", "Pair", "Split", "SPLIT_FORMAT_VERSION", "DEFAULT_TIMES", "TRUTH_FOLDER"]

#: 2: a pair's ground truth (meshes, textures, part labels, depth, normals) lives in
#: ``<pair>/truth/<role>/``, apart from the input captures ``<pair>/source|target/``, which hold
#: the input views and nothing else (docs/formats.md, "What a method may see")
SPLIT_FORMAT_VERSION = 2
#: the folder of a pair that holds the ground truth of its two objects
TRUTH_FOLDER = "truth"
#: Default evaluation times t_k = k / (K - 1), K = 11.
DEFAULT_TIMES: tuple[float, ...] = tuple(round(k / 10, 10) for k in range(11))

_GL_TO_CV = np.diag([1.0, -1.0, -1.0, 1.0])


def _readonly(a: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
    arr = np.array(a, dtype=np.float64)
    if arr.shape != shape:
        raise TexmorphError(f"{what} must have shape {list(shape)}, got {list(arr.shape)}")
    if not np.all(np.isfinite(arr)):
        raise TexmorphError(f"{what} contains non-finite values: {arr.tolist()}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class Camera:
    """A pinhole camera.

    >>> cam = Camera.from_fov(64, 64, fov_x_deg=90.0, c2w=np.eye(4))
    >>> round(cam.fx, 9), cam.cx  # 32 / tan(45 deg), within a rounding of 32
    (32.0, 32.0)
    >>> cam.project(np.array([[0.0, 0.0, -1.0]])).tolist()  # straight ahead -> image centre
    [[32.0, 32.0]]
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    c2w: np.ndarray  # [4, 4] camera-to-world, OpenGL convention
    id: str = ""  # the evaluation camera id (empty for input views)

    def __post_init__(self) -> None:
        if int(self.width) <= 0 or int(self.height) <= 0:
            raise TexmorphError(f"Camera size must be positive, got {self.width}x{self.height}")
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        for name in ("fx", "fy", "cx", "cy"):
            object.__setattr__(self, name, float(getattr(self, name)))
        if self.fx <= 0 or self.fy <= 0:
            raise TexmorphError(f"Focal lengths must be positive, got fx={self.fx}, fy={self.fy}")
        object.__setattr__(self, "c2w", _readonly(self.c2w, (4, 4), "Camera.c2w"))

    # --- constructors -------------------------------------------------------------
    @classmethod
    def from_fov(cls, width: int, height: int, fov_x_deg: float, c2w: Any, id: str = "") -> "Camera":
        """Square pixels, centred principal point, horizontal field of view in degrees."""
        fx = 0.5 * width / math.tan(0.5 * math.radians(fov_x_deg))
        return cls(width, height, fx, fx, width / 2, height / 2, c2w, id)

    @classmethod
    def look_at(
        cls,
        eye: Any,
        target: Any = (0, 0, 0),
        up: Any = (0, 0, 1),
        *,
        width: int,
        height: int,
        fov_x_deg: float,
        id: str = "",
    ) -> "Camera":
        """A camera at ``eye`` looking at ``target`` with ``up`` as the image's up direction."""
        eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
        back = eye - target  # OpenGL: the camera looks down -Z, so +Z points back
        if np.linalg.norm(back) == 0:
            raise TexmorphError("look_at: eye and target coincide")
        z = back / np.linalg.norm(back)
        x = np.cross(up, z)
        if np.linalg.norm(x) < 1e-9:  # looking along `up`: pick any perpendicular
            x = np.cross(np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.9 else np.array([1.0, 0.0, 0.0]), z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        c2w = np.eye(4)
        c2w[:3, 0], c2w[:3, 1], c2w[:3, 2], c2w[:3, 3] = x, y, z, eye
        return cls.from_fov(width, height, fov_x_deg, c2w, id)

    @classmethod
    def from_opencv(cls, K: Any, c2w_cv: Any, width: int, height: int, id: str = "") -> "Camera":
        """From a 3x3 intrinsic matrix and an OpenCV camera-to-world matrix."""
        K = np.asarray(K, dtype=np.float64)
        c2w = np.asarray(c2w_cv, dtype=np.float64) @ _GL_TO_CV
        return cls(width, height, K[0, 0], K[1, 1], K[0, 2], K[1, 2], c2w, id)

    @classmethod
    def from_nerf(
        cls,
        frame_or_meta: Mapping[str, Any],
        transform_matrix: Any,
        width: int | None = None,
        height: int | None = None,
        id: str = "",
    ) -> "Camera":
        """From NeRF-synthetic metadata: ``camera_angle_x`` or ``fl_x, fl_y, cx, cy, w, h``."""
        m = frame_or_meta
        w = int(m.get("w", width) or 0)
        h = int(m.get("h", height) or 0)
        if w <= 0 or h <= 0:
            raise TexmorphError("NeRF camera needs image size: give 'w'/'h' or the image's size")
        if "fl_x" in m:
            fx = float(m["fl_x"])
            fy = float(m.get("fl_y", fx))
            cx = float(m.get("cx", w / 2))
            cy = float(m.get("cy", h / 2))
        elif "camera_angle_x" in m:
            fx = fy = 0.5 * w / math.tan(0.5 * float(m["camera_angle_x"]))
            cx, cy = w / 2, h / 2
        else:
            raise TexmorphError(f"NeRF camera needs 'camera_angle_x' or 'fl_x' (got keys: {sorted(m)})")
        return cls(w, h, fx, fy, cx, cy, transform_matrix, id)

    # --- conversions --------------------------------------------------------------
    @property
    def K(self) -> np.ndarray:
        """[3, 3] intrinsic matrix (OpenCV layout, pixel-centre convention above)."""
        return np.array([[self.fx, 0, self.cx], [0, self.fy, self.cy], [0, 0, 1.0]])

    @property
    def position(self) -> np.ndarray:
        """[3] camera centre in world coordinates."""
        return self.c2w[:3, 3].copy()

    @property
    def fov_x_deg(self) -> float:
        return math.degrees(2 * math.atan(0.5 * self.width / self.fx))

    def opencv_c2w(self) -> np.ndarray:
        """[4, 4] camera-to-world in the OpenCV convention (camera looks down +Z, +Y down)."""
        return self.c2w @ _GL_TO_CV

    def opencv_w2c(self) -> np.ndarray:
        """[4, 4] world-to-camera in the OpenCV convention (what COLMAP and gsplat call viewmat)."""
        return np.linalg.inv(self.opencv_c2w())

    def project(self, points: np.ndarray) -> np.ndarray:
        """Project world points ``[N, 3]`` to pixel coordinates ``[N, 2]`` (x right, y down).

        The projective map: divided by the depth whatever its sign (a point behind the camera
        lands where its mirror image would), as epipolar geometry wants; :meth:`project_points`
        also gives the depths and keeps the pixels of such points finite."""
        pc = self._camera_points(points, "project")
        return np.stack([self.fx * pc[:, 0] / pc[:, 2] + self.cx, self.fy * pc[:, 1] / pc[:, 2] + self.cy], -1)

    def project_points(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel coordinates ``x``, ``y`` ``[N]`` (x right, y down) and depth ``z`` ``[N]`` (OpenCV
        camera z: > 0 in front) of world points ``[N, 3]``.

        A point at a depth <= 1e-6 (on or behind the camera plane) is divided by 1 instead,
        so that its pixel stays finite: test ``z > 0`` to keep the points in front.

        >>> cam = Camera.from_fov(64, 64, fov_x_deg=90.0, c2w=np.eye(4))
        >>> [v.tolist() for v in cam.project_points(np.array([[0.0, 0.0, -2.0]]))]
        [[32.0], [32.0], [2.0]]
        """
        pc = self._camera_points(points, "project_points")
        z = pc[:, 2]
        zs = np.where(z > 1e-6, z, 1.0)
        return self.fx * pc[:, 0] / zs + self.cx, self.fy * pc[:, 1] / zs + self.cy, z

    def _camera_points(self, points: np.ndarray, what: str) -> np.ndarray:
        """World points ``[N, 3]`` in OpenCV camera coordinates ``[N, 3]`` (float64): the one
        world-to-camera transform that both projections share."""
        pts = np.asarray(points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3:
            raise TexmorphError(f"{what}: points must have shape [N, 3], got {list(pts.shape)}")
        w2c = self.opencv_w2c()
        return pts @ w2c[:3, :3].T + w2c[:3, 3]

    def with_id(self, id: str) -> "Camera":
        return Camera(self.width, self.height, self.fx, self.fy, self.cx, self.cy, self.c2w, id)

    def to_json(self) -> dict[str, Any]:
        """NeRF-style camera record: ``w h fl_x fl_y cx cy transform_matrix``."""
        return {
            "w": self.width,
            "h": self.height,
            "fl_x": self.fx,
            "fl_y": self.fy,
            "cx": self.cx,
            "cy": self.cy,
            "transform_matrix": self.c2w.tolist(),
        }

    @classmethod
    def from_json(cls, d: Mapping[str, Any], id: str = "") -> "Camera":
        return cls.from_nerf(d, d["transform_matrix"], id=id)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Camera):
            return NotImplemented
        return (self.width, self.height, self.fx, self.fy, self.cx, self.cy, self.id) == (
            other.width,
            other.height,
            other.fx,
            other.fy,
            other.cx,
            other.cy,
            other.id,
        ) and bool(np.array_equal(self.c2w, other.c2w))

    def __hash__(self) -> int:
        return hash((self.width, self.height, self.fx, self.id, self.c2w.tobytes()))


@dataclass(frozen=True)
class Capture:
    """Posed RGBA images of one object, in the NeRF-synthetic folder layout.

    ``cameras[i]`` is the pose of ``image_paths[i]``. Images load lazily
    (:meth:`load_images`) so that listing a split costs nothing. A capture is what a
    multiview method sees of an object: its input views, their cameras and the capture's
    public metadata (category, licence; a phone capture's registration statistics), never
    its ground truth (:class:`Truth`).
    """

    root: Path
    cameras: tuple[Camera, ...]
    image_paths: tuple[Path, ...]
    meta: Mapping[str, Any] = field(default_factory=dict)  # e.g. category, source, licence

    @classmethod
    def load(cls, root: str | Path) -> "Capture":
        """Read ``transforms_train.json`` (and ``transforms_test.json`` if present) under ``root``."""
        root = Path(root)
        names = [n for n in ("transforms_train.json", "transforms_test.json") if (root / n).is_file()]
        if not names:
            raise TexmorphError(
                f"{root} is not a capture: expected transforms_train.json (NeRF-synthetic layout); "
                f"found: {sorted(p.name for p in root.iterdir()) if root.is_dir() else 'no such folder'}"
            )
        cams: list[Camera] = []
        paths: list[Path] = []
        meta: dict[str, Any] = {}
        for n in names:
            d = json.loads((root / n).read_text())
            meta.update(d.get("texmorph", {}))
            for f in d.get("frames", []):
                p = root / f["file_path"]
                if p.suffix == "":
                    p = p.with_suffix(".png")
                merged = {**d, **f}
                size = (merged.get("w"), merged.get("h"))
                if size[0] is None or size[1] is None:
                    from .imageio import png_size

                    w, h = png_size(p)
                    merged = {**merged, "w": w, "h": h}
                cams.append(Camera.from_nerf(merged, f["transform_matrix"]))
                paths.append(p)
        return cls(root, tuple(cams), tuple(paths), meta)

    def __len__(self) -> int:
        return len(self.cameras)

    def load_images(self) -> np.ndarray:
        """All images as float32 ``[N, H, W, 4]``, straight-alpha sRGB in [0, 1]."""
        from .imageio import read_rgba

        return np.stack([read_rgba(p) for p in self.image_paths])


@dataclass(frozen=True)
class Truth:
    """The ground truth of one object of a pair (``<pair>/truth/<role>/``): what scoring may
    read and a method may not, unless its spec declares it (``source_mesh``, ``source_depth``,
    ...; the tables then mark the row).

    ``depth_paths[i]`` and ``normal_paths[i]`` belong to the capture's ``image_paths[i]``
    (empty when the split was built without them); ``meta`` is everything the generator or
    loader knows of the object that the capture does not say (seed, generator, pose).
    """

    root: Path
    mesh_path: Path | None = None  # ground-truth mesh (normalised frame): mesh.obj (+ .mtl, texture) or .ply/.glb
    parts_path: Path | None = None  # per-face part labels (parts.json)
    depth_paths: tuple[Path, ...] = ()  # depth/<k>.png at the input views (16-bit, value * depth_unit)
    normal_paths: tuple[Path, ...] = ()  # normal/<k>.png at the input views (world-space, rgb = (n + 1) / 2)
    depth_unit: float = 0.0  # depth = png value * depth_unit (0 when there is no depth)
    meta: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def load(cls, root: str | Path) -> "Truth":
        """The ground truth in ``root`` (``truth.json`` and the files it names); an absent or
        empty folder is a pair without ground truth (a phone capture has no mesh)."""
        root = Path(root)
        doc: dict[str, Any] = {}
        if (root / "truth.json").is_file():
            doc = json.loads((root / "truth.json").read_text())
        mesh = next((root / m for m in ("mesh.ply", "mesh.obj", "mesh.glb") if (root / m).is_file()), None)
        parts = root / "parts.json" if (root / "parts.json").is_file() else None
        frames = doc.get("frames", [])
        depth = tuple(root / f["depth_file_path"] for f in frames if f.get("depth_file_path"))
        normals = tuple(root / f["normal_file_path"] for f in frames if f.get("normal_file_path"))
        return cls(
            root, mesh, parts, depth, normals, float(doc.get("depth_unit_scale_factor", 0.0)), doc.get("texmorph", {})
        )


@dataclass(frozen=True)
class Pair:
    """One morphing task: source object A to target object B, scored at ``cameras``."""

    id: str
    source: Capture
    target: Capture
    cameras: Mapping[str, Camera]  # evaluation cameras by id, never among the input views
    # camera id -> ground-truth image of A (endpoint t = 0) / of B (t = 1). Synthetic and scan
    # pairs have both at every camera; a phone pair has A's only at A's held-out photos, B's
    # only at B's, and none at the ring cameras.
    gt_source: Mapping[str, Path]
    gt_target: Mapping[str, Path]
    # the ground truth of A and B (meshes, part labels, depth at the input views); scoring reads
    # it, a method gets of it only what its spec declares
    source_truth: Truth | None = None
    target_truth: Truth | None = None
    category: tuple[str, str] = ("", "")  # (source category, target category)
    group: str = ""  # e.g. "tableware", or "cross" for cross-category pairs
    kind: str = "synthetic"  # synthetic | scan | phone
    # close camera pairs (a ring camera and its companion, ``ring-00``/``ring-00b``) on which the
    # 3D-consistency metric matches features; empty where the split has none (phone pairs)
    view_pairs: tuple[tuple[str, str], ...] = ()

    @property
    def camera_ids(self) -> tuple[str, ...]:
        return tuple(self.cameras)


def _view_pairs(doc: Any, cams: Mapping[str, Camera], where: Path) -> tuple[tuple[str, str], ...]:
    """``view_pairs`` of a cameras.json: a list of two distinct known camera ids each."""
    if not isinstance(doc, list):
        raise TexmorphError(f"{where}: view_pairs must be a list of [camera, camera], got {type(doc).__name__}")
    out = []
    for vp in doc:
        if not (isinstance(vp, list) and len(vp) == 2 and all(isinstance(c, str) for c in vp) and vp[0] != vp[1]):
            raise TexmorphError(f"{where}: each view pair must be two different camera ids, got {vp!r}")
        missing = [c for c in vp if c not in cams]
        if missing:
            raise TexmorphError(f"{where}: view pair {vp} names unknown cameras {missing}; cameras: {sorted(cams)}")
        out.append((vp[0], vp[1]))
    return tuple(out)


@dataclass(frozen=True)
class Split:
    """A built split: pairs, evaluation cameras, times, resolution, background.

    Loaded from a split folder (``split.json`` plus one folder per pair, the layout of
    ``texmorph export``) with :meth:`Split.load`.
    """

    id: str
    version: str
    root: Path
    pairs: tuple[Pair, ...]
    times: tuple[float, ...] = DEFAULT_TIMES
    resolution: tuple[int, int] = (128, 128)  # (width, height)
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)
    sha256: str = ""
    meta: Mapping[str, Any] = field(default_factory=dict)

    @property
    def K(self) -> int:
        return len(self.times)

    def pair(self, pair_id: str) -> Pair:
        for p in self.pairs:
            if p.id == pair_id:
                return p
        raise UnknownIdError(f"pair in split {self.id!r}", pair_id, [p.id for p in self.pairs])

    @classmethod
    def load(cls, root: str | Path) -> "Split":
        root = Path(root)
        manifest = root / "split.json"
        if not manifest.is_file():
            raise TexmorphError(f"{root} is not a split folder: {manifest} is missing")
        d = json.loads(manifest.read_text())
        if d.get("format") != "texmorph-split":
            raise TexmorphError(f"{manifest}: expected format 'texmorph-split', got {d.get('format')!r}")
        if int(d.get("format_version", 0)) > SPLIT_FORMAT_VERSION:
            raise TexmorphError(
                f"{manifest}: split format_version {d['format_version']} is newer than this texmorph "
                f"understands ({SPLIT_FORMAT_VERSION}); upgrade texmorph"
            )
        if int(d.get("format_version", 0)) < SPLIT_FORMAT_VERSION:
            raise TexmorphError(
                f"{manifest}: split format_version {d.get('format_version')} keeps the ground truth (meshes, part "
                f"labels, depth) inside the input captures, where a method could read it; this texmorph reads "
                f"format_version {SPLIT_FORMAT_VERSION}. Build it again: `texmorph build --split {d.get('id')} "
                f"--force` (or `texmorph build --pairs FILE --name {d.get('id')} --force` for a custom split)"
            )
        check_id("split", d["id"])
        pairs = []
        for pd in d["pairs"]:
            pid = check_id("pair", pd["id"])
            proot = root / pid
            cams_doc = json.loads((proot / "eval" / "cameras.json").read_text())
            cams = {check_id("camera", cid): Camera.from_json(c, id=cid) for cid, c in cams_doc["cameras"].items()}
            view_pairs = _view_pairs(cams_doc.get("view_pairs", []), cams, proot / "eval" / "cameras.json")
            pairs.append(
                Pair(
                    id=pid,
                    source=Capture.load(proot / "source"),
                    target=Capture.load(proot / "target"),
                    cameras=cams,
                    gt_source={c: f for c in cams if (f := proot / "eval" / "source" / f"{c}.png").is_file()},
                    gt_target={c: f for c in cams if (f := proot / "eval" / "target" / f"{c}.png").is_file()},
                    source_truth=Truth.load(proot / TRUTH_FOLDER / "source"),
                    target_truth=Truth.load(proot / TRUTH_FOLDER / "target"),
                    category=tuple(pd.get("category", ["", ""])),  # type: ignore[arg-type]
                    group=pd.get("group", ""),
                    kind=pd.get("kind", "synthetic"),
                    view_pairs=view_pairs,
                )
            )
        w, h = d["resolution"]
        return cls(
            id=d["id"],
            version=str(d.get("version", "")),
            root=root,
            pairs=tuple(pairs),
            times=tuple(float(t) for t in d["times"]),
            resolution=(int(w), int(h)),
            background=tuple(float(b) for b in d.get("background", (1, 1, 1))),  # type: ignore[arg-type]
            sha256=d.get("sha256", ""),
            meta={k: v for k, v in d.items() if k not in ("pairs",)},
        )
