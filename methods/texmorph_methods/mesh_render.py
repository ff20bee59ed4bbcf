"""The mesh-sequence adapter (spec: ``texmorph_methods.mesh_sequence``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from texmorph import Camera, MethodInputs, MethodSpec, TexmorphError

__all__ = ["MeshSequence", "MESH_SUFFIXES", "ALIGN"]

#: file types read, in the order they are looked for
MESH_SUFFIXES = (".ply", ".obj", ".glb")
#: how the meshes reach the object frame: as they are, or fitted to the input views
ALIGN = ("none", "views")


class MeshSequence:
    def __init__(self, spec: MethodSpec, config: Any):
        if int(config.supersample) < 1:
            raise TexmorphError(f"mesh-sequence: supersample must be >= 1, got {config.supersample}")
        if config.align not in ALIGN:
            raise TexmorphError(f"mesh-sequence: align must be one of {list(ALIGN)}, got {config.align!r}")
        self.spec, self.config = spec, config
        self.files: list[Path] = []
        self.times: np.ndarray = np.zeros(0)
        self._loaded: dict[int, Any] = {}

    def prepare(self, inputs: MethodInputs, workdir: Path, progress: Any) -> None:
        cfg = self.config
        if not cfg.root:
            raise TexmorphError(
                "mesh-sequence: say where the meshes are: --set root=FOLDER (with "
                "FOLDER/<pair>/<k>.ply|obj|glb, k = 000 .. K-1)"
            )
        root = Path(cfg.root).expanduser()
        folder = root / inputs.pair_id
        if not folder.is_dir():
            have = sorted(p.name for p in root.iterdir() if p.is_dir()) if root.is_dir() else []
            raise TexmorphError(
                f"mesh-sequence: no folder {folder} for pair {inputs.pair_id!r}; "
                + (f"{root} has: {', '.join(have) or 'no folders'}" if root.is_dir() else f"{root} does not exist")
            )
        if not inputs.times:
            raise TexmorphError(
                "mesh-sequence: the runner gave no times; it needs the split's times to pick the mesh of each t"
            )
        self.times = np.asarray(inputs.times, dtype=np.float64)
        files, missing = [], []
        for k in range(len(self.times)):
            found = next((folder / f"{k:03d}{s}" for s in MESH_SUFFIXES if (folder / f"{k:03d}{s}").is_file()), None)
            (files.append(found) if found is not None else missing.append(f"{k:03d}"))
        if missing:
            present = sorted(p.name for p in folder.iterdir())[:12]
            raise TexmorphError(
                f"mesh-sequence: {folder} lacks the mesh of frame(s) {', '.join(missing)} "
                f"(expected <k>{'|'.join(MESH_SUFFIXES)} for k = 000 .. "
                f"{len(self.times) - 1:03d}; present: {', '.join(present) or 'nothing'})"
            )
        self.files, self._loaded = files, {}
        from texmorph.raster import as_trimesh

        for k, f in enumerate(files):  # read and check every mesh now: a bad file fails the pair at once
            progress(k, len(files), f"reading {f.name}")
            self._loaded[k] = as_trimesh(f)
        self.alignment: dict[str, Any] = {}
        if cfg.align == "views":
            self._align(inputs, progress)

    def _align(self, inputs: MethodInputs, progress: Any) -> None:
        """Move every mesh into the object frame: A's views fit the first mesh, B's the last,
        and frame k gets the similarity between the two at its time."""
        from .mesh_align import align_to_views, interpolate

        if inputs.source is None or inputs.target is None:
            raise TexmorphError("mesh-sequence: align=views needs the input views of both objects")
        fits = {}
        for role, cap, k in (("source", inputs.source, 0), ("target", inputs.target, len(self.files) - 1)):
            progress(0, 2, f"aligning frame {k:03d} to the {role}'s {len(cap)} input views")
            fits[role] = align_to_views(self._loaded[k], list(cap.cameras), cap.load_images())
        for k, t in enumerate(self.times):
            m = self._loaded[k].copy()
            m.apply_transform(interpolate(fits["source"].matrix, fits["target"].matrix, float(t)))
            self._loaded[k] = m
        self.alignment = {
            role: {
                "silhouette_fscore": round(a.fscore, 4),
                "scale": round(a.scale, 5),
                "matrix": np.round(a.matrix, 6).tolist(),
            }
            for role, a in fits.items()
        }

    def summary(self) -> dict[str, Any]:
        return {"alignment": self.alignment} if self.alignment else {}

    def frame_index(self, t: float) -> int:
        """The frame whose time is nearest to ``t`` (exact for the split's own times)."""
        return int(np.argmin(np.abs(self.times - float(t))))

    def export_geometry(self, t: float, path: Path) -> None:
        """The mesh of ``t`` (aligned, with ``align=views``) as PLY, vertices in the file's order: the
        geometry the frames show, for the 3D metrics (a sequence of one connectivity is scored over t)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        m = self._loaded[self.frame_index(t)]
        import trimesh

        trimesh.Trimesh(np.asarray(m.vertices), np.asarray(m.faces), process=False).export(path)

    def render(self, camera: Camera, t: float) -> np.ndarray:
        from texmorph.raster import render_mesh

        return render_mesh(self._loaded[self.frame_index(t)], camera, supersample=int(self.config.supersample))
