"""The pairs file of a custom split (``texmorph build --pairs FILE.yaml``): YAML -> a recipe and
its pair entries, and each object entry -> what builds it.

The YAML schema (docs/datasets.md has the full description and an example)::

    description: free text
    render: {resolution: 128, spp: 32, n_input: 24, n_eval: 8, ...}   # optional overrides
    times: [0, 0.25, 0.5, 0.75, 1]                                     # optional
    objects:                                                           # optional named entries
      bull: {gso: ../shared/assets/gso_bull, yaw: 90, category: cow}
    pairs:
      - {id: dog-bull, source: {procedural: dog, seed: 3}, target: bull}
      - {source: {mesh: spot/spot.obj, up: y, yaw: -90}, target: {photos: axe/images, masks: axe/masks}}

Object entries: ``procedural`` (+ ``seed``), ``gso`` (a Google Scanned Objects folder),
``mesh`` (any textured OBJ / GLB / PLY), ``photos`` (+ optional ``masks``) and ``colmap``
(+ ``images``; both through :mod:`texmorph_datasets.phone`). Relative paths are resolved
against the YAML file's folder. An entry's own error names the entry (``pairs[1].target``
or its name under ``objects``).
"""

from __future__ import annotations

import re
from dataclasses import replace
from pathlib import Path
from typing import Any, Callable

from texmorph.errors import TexmorphError

from .recipes import MINI_RECIPE, ObjectRecipe, ScanRecipe, SplitRecipe

__all__ = ["parse_pairs_file", "check_entry", "object_id", "category_of", "public_entry", "RENDER_KEYS"]

#: render settings a pairs file (``render:``) or ``--set`` may override -> parser
RENDER_KEYS: dict[str, Callable[[Any], Any]] = {
    "resolution": lambda v: _resolution(v),
    "spp": int,
    "n_input": int,
    "n_eval": int,
    "max_depth": int,
    "seed": int,
    "radius": float,
    "fov_x_deg": float,
    "eval_elevation_deg": float,
    "eval_companion_deg": float,
    "depth": lambda v: _bool(v),
    "normals": lambda v: _bool(v),
    "exr": lambda v: _bool(v),
}
_FIELD = {"depth": "write_depth", "normals": "write_normals", "exr": "write_exr"}
_KINDS = ("procedural", "gso", "mesh", "photos", "colmap")


def _bool(v: Any) -> bool:
    if isinstance(v, bool):
        return v
    s = str(v).strip().lower()
    if s in ("1", "true", "yes", "on"):
        return True
    if s in ("0", "false", "no", "off"):
        return False
    raise TexmorphError(f"expected true or false, got {v!r}")


def _resolution(v: Any) -> tuple[int, int]:
    if isinstance(v, (list, tuple)) and len(v) == 2:
        return int(v[0]), int(v[1])
    s = str(v).lower()
    if "x" in s:
        w, h = s.split("x", 1)
        return int(w), int(h)
    return int(s), int(s)


def _slug(s: str) -> str:
    out = re.sub(r"[^a-z0-9_-]+", "-", s.lower()).strip("-_")
    return out or "object"


def _apply_render(recipe: SplitRecipe, items: dict[str, Any], origin: str) -> SplitRecipe:
    changes = {}
    for k, v in items.items():
        if k not in RENDER_KEYS:
            raise TexmorphError(f"{origin}: unknown render setting {k!r}; available: {', '.join(RENDER_KEYS)}")
        try:
            changes[_FIELD.get(k, k)] = RENDER_KEYS[k](v)
        except (TypeError, ValueError, TexmorphError) as e:
            raise TexmorphError(f"{origin}: bad value for {k!r}: {v!r} ({e})") from None
    return replace(recipe, **changes)


def parse_pairs_file(
    path: Path, name: str, overrides: dict[str, str] | None = None
) -> tuple[SplitRecipe, list[dict], list[dict]]:
    """(recipe without pairs, pair entries ``[{id, source, target, group}]`` with resolved object
    entries, entries that are already bad)."""
    import yaml

    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise TexmorphError(f"{path}: not valid YAML ({e})") from None
    if not isinstance(doc, dict) or not isinstance(doc.get("pairs"), list) or not doc["pairs"]:
        raise TexmorphError(f"{path}: expected a mapping with a non-empty 'pairs' list (see docs/datasets.md)")
    base = replace(MINI_RECIPE, id=name, pairs=(), description=str(doc.get("description", f"custom split {name}")))
    if "times" in doc:
        base = replace(base, times=tuple(float(t) for t in doc["times"]))
    base = _apply_render(base, dict(doc.get("render") or {}), f"{path}: render")
    base = _apply_render(base, dict(overrides or {}), "--set")
    named = dict(doc.get("objects") or {})
    root = path.parent
    pairs, bad = [], []
    seen: set[str] = set()
    for i, p in enumerate(doc["pairs"]):
        label = f"pairs[{i}]"
        if not isinstance(p, dict) or "source" not in p or "target" not in p:
            bad.append({"pair": label, "entry": p, "error": f"{label}: needs 'source' and 'target'"})
            continue
        ents = {}
        for role in ("source", "target"):
            e = p[role]
            ename = f"{label}.{role}"
            if isinstance(e, str):
                if e not in named:
                    ents[role] = {
                        "_error": f"{ename}: {e!r} is not an entry of 'objects' (have: {', '.join(named) or 'none'})",
                        "_name": e,
                    }
                    continue
                ename, e = e, named[e]
            if not isinstance(e, dict):
                ents[role] = {"_error": f"{ename}: expected a mapping with one of {', '.join(_KINDS)}", "_name": ename}
                continue
            e = dict(e)
            kinds = [k for k in _KINDS if k in e]
            if len(kinds) != 1:
                e["_error"] = f"{ename}: give exactly one of {', '.join(_KINDS)} (got {sorted(e)})"
            e["_kind"] = kinds[0] if kinds else None
            e["_name"] = ename
            for k in ("gso", "mesh", "photos", "masks", "colmap", "images"):
                if k in e and isinstance(e[k], str):
                    q = Path(e[k]).expanduser()
                    e[k] = str(q if q.is_absolute() else (root / q))
            ents[role] = e
        pid = p.get("id") or f"{object_id(ents['source'])}-{object_id(ents['target'])}"
        pid = _slug(str(pid))
        while pid in seen:
            pid += "-2"
        seen.add(pid)
        pairs.append(
            {
                "id": pid,
                "source": ents["source"],
                "target": ents["target"],
                "group": _slug(str(p.get("group", "custom"))),
            }
        )
    return base, pairs, bad


def object_id(e: dict) -> str:
    if e.get("id"):
        return _slug(str(e["id"]))
    k = e.get("_kind")
    if k == "procedural":
        return f"{_slug(str(e['procedural']))}-s{int(e.get('seed', 0))}"
    if k in ("gso", "mesh", "photos", "colmap"):
        p = Path(str(e[k]))
        return _slug(p.stem if p.suffix else (p.name if p.name not in ("0", "sparse", "images") else p.parent.name))
    return _slug(str(e.get("_name", "object")))


def category_of(e: dict) -> str:
    if e.get("category"):
        return str(e["category"])
    if e.get("_kind") == "procedural":
        return str(e["procedural"])
    return object_id(e)


def check_entry(e: dict) -> Any:
    """A recipe for a renderable entry (``ObjectRecipe`` / ``ScanRecipe``) or ``("phone", e)``;
    raises TexmorphError naming the entry when it is bad."""
    if "_error" in e:
        raise TexmorphError(e["_error"])
    name, kind = e["_name"], e["_kind"]
    if kind == "procedural":
        from .shapes import GENERATORS

        if e["procedural"] not in GENERATORS:
            raise TexmorphError(
                f"{name}: unknown procedural category {e['procedural']!r}; available: {', '.join(GENERATORS)}"
            )
        return ObjectRecipe(str(e["procedural"]), int(e.get("seed", 0)))
    if kind in ("gso", "mesh"):
        from .scan import load_textured_mesh

        p = Path(e[kind])
        if not p.exists():
            raise TexmorphError(f"{name}: {p} does not exist")
        try:
            load_textured_mesh(p, str(e.get("up", "z")), float(e.get("yaw", 0.0)))
        except TexmorphError as err:
            raise TexmorphError(f"{name}: {err}") from None
        return ScanRecipe(object_id(e), str(p), category_of(e), str(e.get("up", "z")), float(e.get("yaw", 0.0)))
    if kind in ("photos", "colmap"):
        p = Path(e[kind])
        if not p.exists():
            raise TexmorphError(f"{name}: {p} does not exist")
        return ("phone", e)
    raise TexmorphError(f"{name}: unknown entry kind")


def public_entry(e: Any) -> Any:
    """An entry as the user wrote it (without the parser's ``_`` keys), for ``failed_entries``."""
    if isinstance(e, dict):
        return {k: v for k, v in e.items() if not k.startswith("_")}
    return e
