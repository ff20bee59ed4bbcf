"""``--set KEY=VALUE``: a method's config option parsed from text by the type its config field declares."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

from .errors import TexmorphError

__all__ = ["coerce_option", "parse_typed", "SCALARS"]

#: the element types a tuple or list option may have
SCALARS = ("bool", "int", "float", "str")


def coerce_option(value: Any, f: dataclasses.Field, method_id: str) -> Any:
    """``--set`` values (strings) parsed by the field's type: bool, int, float (finite), str,
    ``X | None`` / ``Optional[X]`` ("none" for None) and tuples or lists of those (a JSON list or
    comma-separated, ``tuple[float, float]`` of exactly two); other types are refused."""
    if not isinstance(value, str):
        return value
    typ = f.type if isinstance(f.type, str) else f.type.__name__ if isinstance(f.type, type) else str(f.type)
    try:
        return parse_typed(value, typ.replace("typing.", "").replace(" ", ""))
    except ValueError as e:
        detail = f" ({e})" if str(e) and str(e) != value else ""
        raise TexmorphError(f"method {method_id!r}: option {f.name!r} expects {typ}, got {value!r}{detail}") from None
    except TypeError:
        raise TexmorphError(
            f"method {method_id!r}: option {f.name!r} has type {typ}, which --set cannot parse "
            f"(it takes bool, int, float, str, X | None and tuples or lists of those)"
        ) from None


def parse_typed(value: str, typ: str) -> Any:
    """``value`` as ``typ`` (a type written as in an annotation, without spaces); ValueError when
    it does not parse, TypeError when the type is not one ``--set`` knows."""
    if typ.startswith("Optional[") and typ.endswith("]"):
        typ = typ[len("Optional[") : -1] + "|None"
    if "|" in typ:
        parts = [p for p in typ.split("|") if p not in ("None", "NoneType")]
        if len(parts) != 1:
            raise TypeError(typ)
        return None if value.strip().lower() in ("none", "null") else parse_typed(value, parts[0])
    if typ == "bool":
        if value.strip().lower() in ("1", "true", "yes", "on"):
            return True
        if value.strip().lower() in ("0", "false", "no", "off"):
            return False
        raise ValueError(value)
    if typ == "int":
        return int(value)
    if typ == "float":
        x = float(value)
        if not math.isfinite(x):
            raise ValueError("not a finite number")
        return x
    if typ == "str":
        return value
    for kind in ("tuple", "list", "Tuple", "List"):
        if typ == kind or typ.startswith(kind + "["):
            break
    else:
        raise TypeError(typ)
    args = typ[len(kind) + 1 : -1].split(",") if "[" in typ else []
    if any(a not in SCALARS for a in args if a != "..."):
        raise TypeError(typ)
    text = value.strip()
    if text.startswith("["):
        try:
            items = json.loads(text)
        except json.JSONDecodeError:
            raise ValueError("not a JSON list") from None
        if not isinstance(items, list) or any(isinstance(i, (list, dict)) for i in items):
            raise ValueError("expected a list of plain values")
        items = [json.dumps(i) if not isinstance(i, str) else i for i in items]
    else:
        items = [i.strip() for i in text.split(",")] if text else []
    if args and (args[-1] == "..." or kind.lower() == "list"):
        kinds = [args[0]] * len(items)
    elif args:
        if len(items) != len(args):
            raise ValueError(f"{len(args)} comma-separated values, got {len(items)}")
        kinds = args
    else:
        kinds = ["str"] * len(items)
    out = [parse_typed(i, k) for i, k in zip(items, kinds)]
    return out if kind.lower() == "list" else tuple(out)
