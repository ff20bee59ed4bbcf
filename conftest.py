"""The doctests of the packages (``--doctest-modules`` over the ``testpaths`` in pyproject.toml).

Each doctest runs with a fresh ``TEXMORPH_HOME`` (nothing written to ``~/.cache/texmorph``);
the mesh renderer's example needs a headless OpenGL and skips without one, as
tests/core/test_raster.py does. The tests under ``tests/`` are left alone.
"""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def _doctest_home(request, tmp_path, monkeypatch):
    if not isinstance(request.node, pytest.DoctestItem):
        return
    monkeypatch.setenv("TEXMORPH_HOME", str(tmp_path / "home"))
    if request.node.name == "texmorph.raster.render_mesh":
        import trimesh

        from texmorph.errors import TexmorphError
        from texmorph.raster import render_mesh
        from texmorph.types import Camera

        try:
            render_mesh(
                trimesh.creation.icosphere(radius=0.5), Camera.look_at([3.0, 0, 0], width=8, height=8, fov_x_deg=40)
            )
        except TexmorphError as e:
            pytest.skip(f"no headless OpenGL here: {e}")
