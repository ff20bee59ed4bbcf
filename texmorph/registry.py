"""The plugin registry: methods, metrics and splits found through entry points.

Built-ins register exactly as third-party packages do, under the entry-point groups
``texmorph.methods``, ``texmorph.metrics`` and ``texmorph.datasets``. An entry point
resolves to one spec record (:class:`~texmorph.method.MethodSpec`,
:class:`~texmorph.metric.MetricSpec`, :class:`~texmorph.splitspec.SplitSpec`) or a
sequence of them. Loading an entry point imports only the spec module, never the
implementation. A plugin that fails to load is kept as :class:`Broken` with the
reason, so that listings show it instead of crashing.

    >>> from texmorph.registry import registry
    >>> registry.method("crossfade").track
    'image-pair'
"""

from __future__ import annotations

import traceback
from dataclasses import dataclass
from importlib.metadata import entry_points
from typing import Any, Generic, Iterable, TypeVar, cast

from .errors import TexmorphError, UnknownIdError
from .loading import import_object  # re-exported: plugins written against texmorph.registry use it
from .metric import MetricSpec
from .method import MethodSpec
from .splitspec import SplitSpec

__all__ = ["registry", "Registry", "Broken", "import_object", "GROUPS"]

GROUPS = {"methods": "texmorph.methods", "metrics": "texmorph.metrics", "splits": "texmorph.datasets"}
#: Entry-point group of split builders that take user input (``pairs``: a pairs.yaml file).
BUILDERS_GROUP = "texmorph.builders"
_TYPES = {"methods": MethodSpec, "metrics": MetricSpec, "splits": SplitSpec}

T = TypeVar("T")


@dataclass(frozen=True)
class Broken:
    """A plugin entry point that could not be loaded."""

    id: str
    entry_point: str  # "name = module:attr" as declared
    distribution: str
    reason: str


class _Group(Generic[T]):
    def __init__(self, kind: str):
        self.kind = kind
        self._specs: dict[str, T] | None = None
        self._origin: dict[str, str] = {}
        self.broken: list[Broken] = []

    def _load(self) -> dict[str, T]:
        if self._specs is not None:
            return self._specs
        specs: dict[str, T] = {}
        typ = _TYPES[self.kind]
        for ep in sorted(entry_points(group=GROUPS[self.kind]), key=lambda e: e.name):
            dist = getattr(getattr(ep, "dist", None), "name", "") or "?"
            declared = f"{ep.name} = {ep.value}"
            try:
                obj = ep.load()
                items = list(obj) if isinstance(obj, (list, tuple)) else [obj]
                for item in items:
                    if not isinstance(item, typ):
                        raise TexmorphError(f"entry point resolves to {type(item).__name__}, expected {typ.__name__}")
                    sid = item.id  # type: ignore[attr-defined]
                    if sid in specs:
                        raise TexmorphError(
                            f"duplicate {self.kind[:-1]} id {sid!r}: declared by {self._origin[sid]} "
                            f"and by {declared} ({dist})"
                        )
                    specs[sid] = cast(T, item)  # checked against _TYPES[kind] above
                    self._origin[sid] = f"{declared} ({dist})"
            except Exception as e:  # a broken plugin must not break the listing
                reason = traceback.format_exception_only(type(e), e)[-1].strip()
                self.broken.append(Broken(ep.name, declared, dist, reason))
        if self.kind == "methods":  # external methods declared by TOML files ($TEXMORPH_METHOD_FILES)
            from .external import ENV_METHOD_FILES, load_method_file, method_files

            for f in method_files():
                declared = f"{ENV_METHOD_FILES}: {f}"
                try:
                    item = load_method_file(f)
                    if item.id in specs:
                        raise TexmorphError(
                            f"duplicate method id {item.id!r}: declared by {self._origin[item.id]} and by {f}"
                        )
                    specs[item.id] = cast(T, item)  # the methods group: an ExternalSpec is a MethodSpec
                    self._origin[item.id] = declared
                except Exception as e:
                    reason = traceback.format_exception_only(type(e), e)[-1].strip()
                    self.broken.append(Broken(f.stem, declared, "(file)", reason))
        self._specs = specs
        return specs

    def get(self, sid: str) -> T:
        specs = self._load()
        if sid in specs:
            return specs[sid]
        if self.kind == "methods" and sid.endswith(".toml"):  # `--method path/to/spec.toml`
            from .external import load_method_file

            return load_method_file(sid)  # type: ignore[return-value]
        for b in self.broken:
            if b.id == sid:
                raise TexmorphError(f"{self.kind[:-1]} {sid!r} is installed but broken: {b.reason}")
        raise UnknownIdError(self.kind[:-1], sid, specs)

    def all(self) -> dict[str, T]:
        return dict(self._load())

    def add(self, spec: T) -> None:
        """Register a spec in-process (tests, notebooks). Same duplicate rule as entry points."""
        specs = self._load()
        sid = spec.id  # type: ignore[attr-defined]
        if sid in specs:
            raise TexmorphError(f"duplicate {self.kind[:-1]} id {sid!r}: already declared by {self._origin[sid]}")
        specs[sid] = spec
        self._origin[sid] = "registry.add()"

    def remove(self, sid: str) -> None:
        self._load().pop(sid, None)
        self._origin.pop(sid, None)

    def origin(self, sid: str) -> str:
        self._load()
        return self._origin.get(sid, "")


class Registry:
    def __init__(self) -> None:
        self.methods: _Group[MethodSpec] = _Group("methods")
        self.metrics: _Group[MetricSpec] = _Group("metrics")
        self.splits: _Group[SplitSpec] = _Group("splits")

    def method(self, sid: str) -> MethodSpec:
        return self.methods.get(sid)

    def metric(self, sid: str) -> MetricSpec:
        return self.metrics.get(sid)

    def split(self, sid: str) -> SplitSpec:
        return self.splits.get(sid)

    def builder(self, name: str) -> Any:
        """A split builder from the ``texmorph.builders`` group (loaded on demand)."""
        eps = {ep.name: ep for ep in entry_points(group=BUILDERS_GROUP)}
        if name not in eps:
            raise UnknownIdError("split builder", name, eps)
        try:
            return eps[name].load()
        except Exception as e:
            raise TexmorphError(f"split builder {name!r} ({eps[name].value}) cannot be loaded: {e}") from e

    def metric_specs(self, ids: Iterable[str] | None = None) -> list[MetricSpec]:
        if ids is None:
            return list(self.metrics.all().values())
        return [self.metric(i) for i in ids]


registry = Registry()
