"""The render backends behind one interface: which one a build gets, and that they agree."""

from __future__ import annotations

import hashlib
from dataclasses import replace
from pathlib import Path

import pytest

from texmorph.errors import TexmorphError
from texmorph_datasets import render_exec
from texmorph_datasets.recipes import TEST_RECIPE, ObjectRecipe

TINY = replace(TEST_RECIPE, resolution=(16, 16), n_input=2, n_eval=1, spp=1, max_depth=2)
OBJECTS = (ObjectRecipe("apple"), ObjectRecipe("pear", 1))


def _jobs(cache: Path, objects=OBJECTS):
    from texmorph_datasets.builder import render_settings_for, split_cameras
    from texmorph_datasets.objects import make_jobs

    inputs, evals = split_cameras(TINY)
    return make_jobs(list(objects), TINY, render_settings_for(TINY), inputs, evals, cache)


def test_one_place_chooses_the_backend(monkeypatch):
    monkeypatch.setattr("texmorph.executor.current_ray", lambda: None)
    monkeypatch.setenv(render_exec.ENV_WORKERS, "1")
    assert isinstance(render_exec.choose_executor(3), render_exec.InProcess)
    monkeypatch.setenv(render_exec.ENV_WORKERS, "2")
    assert isinstance(render_exec.choose_executor(1), render_exec.InProcess)  # one object: no worker to start
    pool = render_exec.choose_executor(3)
    assert isinstance(pool, render_exec.ProcessPool) and pool.workers == 2 and pool.threads >= 1
    monkeypatch.setenv(render_exec.ENV_WORKERS, "two")
    with pytest.raises(TexmorphError, match="TEXMORPH_BUILD_WORKERS must be an integer, got 'two'"):
        render_exec.choose_executor(3)
    cluster = object()
    monkeypatch.setattr("texmorph.executor.current_ray", lambda: cluster)  # inside `build --executor ray`
    ray = render_exec.choose_executor(3)
    assert isinstance(ray, render_exec.RayRenders) and ray.cluster is cluster and ray.label == " (ray)"


def test_an_object_that_fails_in_this_process_is_reported_failed(tmp_path, monkeypatch):
    """In the building process a failed object was reported ``rendered``; every backend says FAILED."""
    from texmorph_datasets.objects import ObjectJob

    monkeypatch.setattr("texmorph.executor.current_ray", lambda: None)
    monkeypatch.setenv(render_exec.ENV_WORKERS, "1")
    job = ObjectJob(ObjectRecipe("nosuch"), None, (), (), False, False, False, "k", str(tmp_path / "k"))
    msgs: list[str] = []
    out = render_exec.render_objects([job], lambda d, n, m: msgs.append(m), views=2)
    assert isinstance(out["nosuch-s0"], TexmorphError) and "nosuch" in str(out["nosuch-s0"])
    assert msgs == ["nosuch-s0: FAILED"]


def _files(entry: Path) -> dict[str, str]:
    """An entry's files and their hashes, but for object.json's render time."""
    import json

    out = {
        p.relative_to(entry).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in entry.rglob("*")
        if p.is_file()
    }
    meta = json.loads((entry / "object.json").read_text())
    meta.pop("render_seconds")
    out["object.json"] = json.dumps(meta, sort_keys=True)
    out.pop("files.sha256")  # it hashes object.json
    return out


@pytest.mark.slow
def test_in_process_and_worker_processes_render_the_same_files(tmp_path):
    from texmorph_datasets.render import choose_variant

    here, pool = _jobs(tmp_path / "here"), _jobs(tmp_path / "pool")
    assert [j.key for j in here] == [j.key for j in pool]
    (tmp_path / "here").mkdir()
    (tmp_path / "pool").mkdir()
    a = list(render_exec.InProcess().run(here))
    events = list(render_exec.ProcessPool(2, choose_variant(), 1).run(pool))
    assert sorted(e[1] for e in a) == sorted(e[1] for e in events if e[0] == "done") == ["apple-s0", "pear-s1"]
    assert any(e[0] == "progress" for e in events)  # the workers report each view
    for x, y in zip(here, pool):
        assert _files(Path(x.entry)) == _files(Path(y.entry))
