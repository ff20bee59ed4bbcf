"""The shared cache of trained pairs (``$TEXMORPH_HOME/semmorph3d/networks``): what its key holds.
That a fresh run reuses an earlier run's networks, with the same frames, is tested end to end in
test_semmorph3d_e2e.py."""

from __future__ import annotations

import dataclasses
import sys

from texmorph_methods.semmorph3d import train as train_mod
from texmorph_methods.semmorph3d.method import networks_cache_key, train_key
from texmorph_methods.semmorph3d.spec import SemMorphConfig

FITS = ["0123456789abcdef0123-aaaaaaaaaaaa", "fedcba9876543210fedc-aaaaaaaaaaaa"]


def _key(cfg: SemMorphConfig, fits: list[str] = FITS) -> str:
    return networks_cache_key(cfg, train_key(cfg, fits), fits)


def test_the_key_changes_with_what_decides_the_training_and_not_otherwise():
    cfg = SemMorphConfig()
    k = _key(cfg)
    assert _key(SemMorphConfig()) == k  # a pure function of its inputs
    assert _key(dataclasses.replace(cfg, seed=1)) != k
    assert _key(dataclasses.replace(cfg, lambda_arap=10.0)) != k
    assert _key(dataclasses.replace(cfg, geo_topk=0)) != k  # the dense geodesic term
    assert _key(dataclasses.replace(cfg, mesh_vertices=1500)) != k  # another scaffold
    assert _key(cfg, [FITS[0], FITS[0]]) != k  # another object
    # fields that act after the training (colours, rendering) share the trained pair, as the variants do
    assert _key(dataclasses.replace(cfg, lambda_smooth=0.0)) == k
    assert _key(dataclasses.replace(cfg, anchor="vertex")) == k  # nearest-vertex binding: the same training


def test_the_code_digest_covers_the_training_modules_sources(tmp_path, monkeypatch):
    probe = tmp_path / "texmorph_probe_training_module.py"
    probe.write_text("x = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(train_mod, "TRAINING_MODULES", ("texmorph_probe_training_module",))
    train_mod.training_code_digest.cache_clear()
    try:
        before = train_mod.training_code_digest()
        probe.write_text("x = 2\n")  # an edit without a TRAIN_VERSION bump
        train_mod.training_code_digest.cache_clear()
        assert train_mod.training_code_digest() != before
    finally:
        sys.modules.pop("texmorph_probe_training_module", None)
        train_mod.training_code_digest.cache_clear()


def test_every_training_module_is_found():
    digest = train_mod.training_code_digest(colours=True)
    assert len(digest) == 64 and digest != train_mod.training_code_digest(colours=False)
