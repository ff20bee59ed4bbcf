"""Spec of the mesh-sequence adapter: score a folder of per-t meshes from any source.

A method whose output is a mesh per time (a mesh-morphing method, NeuroMorph's own code,
a hand-made sequence) writes ``ROOT/<pair>/<k>.ply`` (or ``.obj``, ``.glb``; vertex colours
or a texture), k = 000 .. K-1 for the split's times, in the normalised object frame of the
split's captures (the frame of the evaluation cameras). ``texmorph eval --method
mesh-sequence --set root=ROOT --split ID`` renders each at every evaluation camera with the
mesh renderer (pyrender, flat colours, docs/methods.md) and scores the frames as any
other method's. ``inputs_used`` says what the meshes were made from, for the tables
(``source_mesh,target_mesh`` marks the row †). Meshes in a frame of their own (a generative
model's) are placed with ``--set align=views``: a similarity fitted from the input views'
silhouettes (A's to the first mesh, B's to the last; :mod:`texmorph_methods.mesh_align`).
"""

from __future__ import annotations

from dataclasses import dataclass

from texmorph import MethodSpec


@dataclass(frozen=True)
class MeshSequenceConfig:
    root: str = ""  # folder with <pair>/<k>.ply|obj|glb, k = 000 .. K-1
    inputs_used: str = "source_views,target_views"  # what the meshes were made from (texmorph.method.INPUTS)
    supersample: int = 4  # the renderer's antialiasing: samples per pixel side
    # "none": the meshes are in the split's normalised object frame already; "views": they are in a
    # frame of their own (a generative model's canonical frame), and each is moved by a similarity
    # fitted from A's input views to the first mesh and from B's to the last, interpolated over t
    # (texmorph_methods.mesh_align)
    align: str = "none"


spec = MethodSpec(
    id="mesh-sequence",
    name="Mesh sequence",
    version="1",
    description="Renders a folder of per-t meshes (PLY/OBJ/GLB, vertex colours or textures) at the evaluation "
    "cameras with pyrender, so that any mesh-morphing method's output is scored as frames.",
    track="multiview",
    implementation="texmorph_methods.mesh_render:MeshSequence",
    inputs=("source_views", "target_views"),
    outputs=("rgba", "geometry"),
    config=MeshSequenceConfig,
    license="Apache-2.0",
)
