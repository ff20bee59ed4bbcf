"""The Method interface: a cheap spec and a lazily imported implementation.

A plugin module (registered under the ``texmorph.methods`` entry-point group) exposes a
:class:`MethodSpec`. The spec imports only ``texmorph``; its ``implementation`` string
(``"package.module:Class"``) is imported only when the method runs. See docs/methods.md.

The implementation follows :class:`Method`::

    impl = spec.build(config)                 # Class(spec=spec, config=config)
    impl.prepare(inputs, workdir, progress)   # expensive work, once per pair
    rgba = impl.render(camera, t)             # any camera, any t in [0, 1] -> [H, W, 4]

Optionally, ``impl.prepare_object(capture, background, progress)`` does the work that
depends on one object alone (a Gaussian fit), into a cache where ``prepare`` finds it; an
executor that spreads a split over workers (``--executor ray``) runs it once per object,
ahead of the pairs that use the object. A spec's ``resources`` say what one such unit of
work needs of a worker.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping, Protocol, runtime_checkable

import numpy as np

from .errors import TexmorphError, check_id
from .options import coerce_option
from .types import Camera, Capture, Pair

__all__ = [
    "MethodSpec",
    "Method",
    "MethodInputs",
    "Resources",
    "TRACKS",
    "INPUTS",
    "GROUND_TRUTH_INPUTS",
    "OUTPUTS",
    "Progress",
    "NoConfig",
    "PROVENANCE",
    "stage_capture",
]

TRACKS = ("multiview", "image-pair")
#: What a method may ask for. ``endpoints`` (the ground-truth renders at the evaluation
#: cameras) is allowed only on the image-pair track; ``source_mesh``, ``target_mesh`` (the
#: ground-truth meshes) and ``source_depth``, ``target_depth`` (ground-truth depth at the
#: input views) are ground truth: the tables mark a row that used them (docs/leaderboard.md).
INPUTS = ("source_views", "target_views", "source_mesh", "target_mesh", "source_depth", "target_depth", "endpoints")
#: the inputs that are ground truth of the objects' shape; a row given any is marked †
GROUND_TRUTH_INPUTS = ("source_mesh", "target_mesh", "source_depth", "target_depth")
#: What a method may write besides its frames: ``geometry/<k>.ply`` (a mesh or points per t, via
#: ``export_geometry(t, path)``), ``correspondence.npz`` (``correspondence()``), ``gaussians/<k>.ply``
#: (its 3D Gaussians per t in the 3DGS PLY layout, via ``export_gaussians(t, path)``: for viewers,
#: never scored; docs/formats.md).
OUTPUTS = ("rgba", "geometry", "correspondence", "gaussians")

#: ``progress(done, total, message)``; methods call it during ``prepare``.
Progress = Callable[[float, float, str], None]
#: Key of a config field's ``metadata`` that marks it as provenance (how the method runs, e.g. a
#: time-out, not what it computes): ``field(default=600.0, metadata={PROVENANCE: True})``. Such
#: a field takes ``--set`` like any other, but is left out of the recorded config and its hash,
#: so changing it neither refuses a resume nor makes another row; results record it under
#: ``method.provenance``.
PROVENANCE = "provenance"


@dataclass(frozen=True)
class NoConfig:
    """A method without options."""


@dataclass(frozen=True)
class Resources:
    """What one unit of a method's work (one pair, or one object's preparation) needs of a
    worker when a split is spread over a cluster (``texmorph eval --executor ray``); the
    task's torch and OpenMP threads are set to ``cpus``.

    >>> Resources(cpus=2, memory_mb=4000).ray_options()
    {'num_cpus': 2.0, 'num_gpus': 0.0, 'memory': 4194304000}
    """

    cpus: float = 1.0  # CPU cores (Ray's num_cpus)
    gpus: float = 0.0  # GPUs (Ray's num_gpus); a method that needs CUDA declares 1
    memory_mb: int = 0  # memory reserved per task in MiB (0: no reservation)

    def __post_init__(self) -> None:
        import math

        for name in ("cpus", "gpus", "memory_mb"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v < 0:
                raise TexmorphError(f"Resources.{name} must be a finite number >= 0, got {v!r}")
        if self.cpus <= 0:
            raise TexmorphError(f"Resources.cpus must be > 0 (a task needs a core), got {self.cpus!r}")

    @property
    def threads(self) -> int:
        return max(1, int(self.cpus))

    def ray_options(self) -> dict[str, Any]:
        opts: dict[str, Any] = {"num_cpus": float(self.cpus), "num_gpus": float(self.gpus)}
        if self.memory_mb:
            opts["memory"] = int(self.memory_mb) * 1024 * 1024
        return opts

    def to_json(self) -> dict[str, Any]:
        return {"cpus": self.cpus, "gpus": self.gpus, "memory_mb": self.memory_mb}


@dataclass(frozen=True)
class MethodSpec:
    """Everything about a method that can be known without importing it."""

    id: str
    name: str
    version: str
    description: str  # one line, shown by `texmorph ls methods`
    track: str  # "multiview" or "image-pair"
    implementation: str  # "module:Class", imported lazily
    inputs: tuple[str, ...] = ("source_views", "target_views")
    outputs: tuple[str, ...] = ("rgba",)
    config: type = NoConfig  # frozen dataclass with a default for every field
    url: str = ""
    paper: str = ""
    license: str = ""
    ablation_of: str = ""  # id of the method this one ablates (paper tables put it in the ablation table)
    resources: Resources = Resources()  # per task on a cluster (--executor ray)

    def __post_init__(self) -> None:
        check_id("method", self.id)
        if not isinstance(self.resources, Resources):
            raise TexmorphError(
                f"method {self.id!r}: resources must be a texmorph.method.Resources, "
                f"got {type(self.resources).__name__}"
            )
        if self.track not in TRACKS:
            raise TexmorphError(f"method {self.id!r}: track must be one of {TRACKS}, got {self.track!r}")
        bad = [i for i in self.inputs if i not in INPUTS]
        if bad:
            raise TexmorphError(f"method {self.id!r}: unknown inputs {bad}; known: {list(INPUTS)}")
        if "endpoints" in self.inputs and self.track != "image-pair":
            raise TexmorphError(
                f"method {self.id!r}: only image-pair methods may use the evaluation endpoints; "
                "multiview methods see the input views only"
            )
        bad = [o for o in self.outputs if o not in OUTPUTS]
        if bad or "rgba" not in self.outputs:
            raise TexmorphError(f"method {self.id!r}: outputs must include 'rgba' and be among {list(OUTPUTS)}")
        if not (dataclasses.is_dataclass(self.config) and self.config.__dataclass_params__.frozen):  # type: ignore[attr-defined]
            raise TexmorphError(f"method {self.id!r}: config must be a frozen dataclass")

    def make_config(self, overrides: Mapping[str, Any] | None = None) -> Any:
        """The default config with ``overrides`` (values parsed from strings where needed)."""
        fields = {f.name: f for f in dataclasses.fields(self.config)}
        kwargs: dict[str, Any] = {}
        for k, v in (overrides or {}).items():
            if k not in fields:
                raise TexmorphError(f"method {self.id!r} has no option {k!r}; options: {sorted(fields) or '(none)'}")
            kwargs[k] = coerce_option(v, fields[k], self.id)
        return self.config(**kwargs)

    def config_dict(self, config: Any) -> dict[str, Any]:
        """The science of ``config``: every field but those marked :data:`PROVENANCE`."""
        plumbing = {f.name for f in dataclasses.fields(config) if f.metadata.get(PROVENANCE)}
        return {k: v for k, v in dataclasses.asdict(config).items() if k not in plumbing}

    def provenance(self, config: Any) -> dict[str, Any]:
        """The :data:`PROVENANCE` fields of ``config`` (recorded, never part of a run's identity)."""
        return {f.name: getattr(config, f.name) for f in dataclasses.fields(config) if f.metadata.get(PROVENANCE)}

    def record(self) -> dict[str, Any]:
        """The method record of predictions.json / results.json, with the installed package
        that provides the implementation and its version (a plugin's own, not texmorph's)."""
        return {
            "id": self.id,
            "name": self.name,
            "version": self.version,
            "description": self.description,
            "url": self.url,
            "paper": self.paper,
            "license": self.license,
            "inputs": list(self.inputs),
            "package": _package_of(self.implementation),
            **({"ablation_of": self.ablation_of} if self.ablation_of else {}),
        }

    def build(self, config: Any | None = None) -> "Method":
        from .loading import import_object

        cls = import_object(self.implementation, what=f"method {self.id!r}")
        return cls(spec=self, config=config if config is not None else self.make_config())


def declared_inputs(spec: "MethodSpec", config: Mapping[str, Any]) -> list[str]:
    """What a run of ``spec`` with ``config`` (a config dict) says it used: the config's
    ``inputs_used`` when it has one (adapters whose outputs come from elsewhere, e.g.
    ``mesh-sequence``: a comma-separated string or a list of :data:`INPUTS`), else the
    spec's ``inputs``."""
    given = config.get("inputs_used") if isinstance(config, Mapping) else None
    if given is None or given == "":
        return list(spec.inputs)
    items = [i.strip() for i in given.split(",")] if isinstance(given, str) else list(given)
    bad = [i for i in items if i not in INPUTS]
    if bad or not items:
        raise TexmorphError(
            f"method {spec.id!r}: inputs_used must name inputs from {list(INPUTS)} (comma-separated), got {given!r}"
        )
    return items


def _package_of(implementation: str) -> dict[str, str]:
    """{"name", "version"} of the distribution that installs ``implementation``'s top-level
    package (empty strings when it is not an installed distribution, e.g. a path on sys.path)."""
    from importlib import metadata

    top = implementation.split(":")[0].split(".")[0]
    try:
        names = metadata.packages_distributions().get(top) or []
        if names:
            return {"name": names[0], "version": metadata.version(names[0])}
    except Exception:  # metadata of a broken environment must not break a run
        pass
    return {"name": "", "version": ""}


@dataclass(frozen=True)
class MethodInputs:
    """What a method is given for one pair: only what its spec's ``inputs`` allow, as copies
    in a folder of the run (:meth:`for_pair`), never paths into the split, so that neither a
    field nor a walk up from a path leads to the ground truth (docs/formats.md, "What a
    method may see")."""

    pair_id: str
    source: Capture | None  # input views of A (None unless "source_views" is requested)
    target: Capture | None
    cameras: Mapping[str, Camera]  # the evaluation cameras (poses only, always given)
    resolution: tuple[int, int]  # (width, height)
    background: tuple[float, float, float]
    # image-pair track only: camera id -> (GA, GB) paths, at the cameras that have both
    endpoints: Mapping[str, tuple[Path, Path]] = field(default_factory=dict)
    # ground truth, only when declared: the mesh file (mesh.obj with its .mtl and texture beside
    # it, or .ply / .glb), and a folder of depth maps at the input views (depth.json names them)
    source_mesh: Path | None = None
    target_mesh: Path | None = None
    source_depth: Path | None = None
    target_depth: Path | None = None
    # the times the frames will be asked for (a method may render any t; programs that compute
    # all frames at once, e.g. external methods, use it); empty when unknown
    times: tuple[float, ...] = ()

    @classmethod
    def for_pair(
        cls,
        spec: MethodSpec,
        pair: Pair,
        resolution: tuple[int, int],
        background: tuple[float, float, float],
        times: tuple[float, ...] = (),
        *,
        stage: Path,
    ) -> "MethodInputs":
        """The inputs ``spec`` declares, copied into ``stage`` (emptied first): the input
        captures (their transforms and the images they name), the endpoint images, and the
        ground truth it declares (``source_mesh``, ``source_depth``, ...)."""
        import shutil

        want = set(spec.inputs)
        stage = Path(stage)
        if stage.exists():
            shutil.rmtree(stage)
        stage.mkdir(parents=True)
        source = stage_capture(pair.source, stage / "source") if "source_views" in want else None
        target = stage_capture(pair.target, stage / "target") if "target_views" in want else None
        endpoints: dict[str, tuple[Path, Path]] = {}
        if "endpoints" in want:
            for c in pair.cameras:
                if c in pair.gt_source and c in pair.gt_target:
                    ga, gb = stage / "endpoints" / "source" / f"{c}.png", stage / "endpoints" / "target" / f"{c}.png"
                    _copy_file(pair.gt_source[c], ga)
                    _copy_file(pair.gt_target[c], gb)
                    endpoints[c] = (ga, gb)
        meshes = {
            role: _stage_mesh(getattr(pair, f"{role}_truth"), stage / f"{role}_mesh", spec, pair, role)
            for role in ("source", "target")
            if f"{role}_mesh" in want
        }
        depths = {
            role: _stage_depth(getattr(pair, f"{role}_truth"), stage / f"{role}_depth", spec, pair, role)
            for role in ("source", "target")
            if f"{role}_depth" in want
        }
        return cls(
            pair_id=pair.id,
            source=source,
            target=target,
            cameras=dict(pair.cameras),
            resolution=resolution,
            background=background,
            endpoints=endpoints,
            source_mesh=meshes.get("source"),
            target_mesh=meshes.get("target"),
            source_depth=depths.get("source"),
            target_depth=depths.get("target"),
            times=tuple(float(t) for t in times),
        )

    def camera_id(self, camera: Camera) -> str:
        """The id of the evaluation camera ``camera`` is: its own id when that is one of
        ``cameras``, else the id of an evaluation camera equal to it; "" when it is none."""
        if camera.id in self.cameras:
            return camera.id
        return next((c for c, cam in self.cameras.items() if cam == camera.with_id(c)), "")


def _copy_file(src: Path, dst: Path) -> None:
    """A copy, never a link: a method must not be able to change the split through its inputs."""
    import shutil

    dst.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(src, dst)


def stage_capture(capture: Capture, dest: Path) -> Capture:
    """A copy of ``capture`` in ``dest``: its ``transforms_*.json``, the images they name and
    its top-level text notices (licences), nothing else; the same content identity
    (:func:`texmorph.hashing.capture_sha256`) as the original."""
    root = Path(capture.root)
    dest.mkdir(parents=True, exist_ok=True)
    for f in sorted(root.iterdir()):
        if f.is_file() and (
            f.name.startswith("transforms_") and f.suffix == ".json" or f.suffix.lower() in (".txt", ".md")
        ):
            _copy_file(f, dest / f.name)
    for p in capture.image_paths:
        _copy_file(Path(p), dest / Path(p).relative_to(root))
    return Capture.load(dest)


def _stage_mesh(truth: Any, dest: Path, spec: MethodSpec, pair: Pair, role: str) -> Path:
    """The ground-truth mesh of one object (with its material and texture files), copied."""
    mesh = getattr(truth, "mesh_path", None)
    if mesh is None:
        raise TexmorphError(
            f"method {spec.id!r} declares {role}_mesh, but pair {pair.id!r} ({pair.kind}) has no "
            f"ground-truth mesh of its {role}"
        )
    mesh = Path(mesh)
    for f in sorted(mesh.parent.iterdir()):
        if f.is_file() and (f.stem == mesh.stem or f.suffix.lower() in (".png", ".jpg", ".jpeg")):
            _copy_file(f, dest / f.name)
    return dest / mesh.name


def _stage_depth(truth: Any, dest: Path, spec: MethodSpec, pair: Pair, role: str) -> Path:
    """The ground-truth depth maps at one object's input views, copied, with ``depth.json``:
    ``{"depth_unit_scale_factor": u, "frames": [{"file_path": "images/000.png",
    "depth_file_path": "depth/000.png"}, ...]}`` in the order of the capture's views."""
    import json

    paths = tuple(getattr(truth, "depth_paths", ()) or ())
    if not paths:
        raise TexmorphError(
            f"method {spec.id!r} declares {role}_depth, but pair {pair.id!r} was built without "
            f"depth maps of its {role} (split recipes write them by default; custom splits: "
            "depth=true)"
        )
    capture = getattr(pair, role)
    frames = []
    for img, d in zip(capture.image_paths, paths):
        rel = Path(d).relative_to(truth.root)
        _copy_file(Path(d), dest / rel)
        frames.append({"file_path": Path(img).relative_to(capture.root).as_posix(), "depth_file_path": rel.as_posix()})
    (dest / "depth.json").write_text(
        json.dumps({"depth_unit_scale_factor": truth.depth_unit, "frames": frames}, indent=1)
    )
    return dest


@runtime_checkable
class Method(Protocol):
    """A method implementation. Constructed as ``Class(spec=spec, config=config)``.

    It may also have ``prepare_object(capture, background, progress)``: the work that
    depends on one object alone (e.g. its Gaussian fit), cached where ``prepare`` finds it.
    A cluster executor runs it once per object before the pairs (see the module docstring).
    """

    def prepare(self, inputs: MethodInputs, workdir: Path, progress: Progress) -> None:
        """Do the expensive per-pair work (fitting, optimisation). May cache under workdir."""

    def render(self, camera: Camera, t: float) -> np.ndarray:
        """RGBA float ``[camera.height, camera.width, 4]``, straight-alpha sRGB in [0, 1]."""
