"""An external method's TOML file (docs/external_methods.md) read into a :class:`ExternalSpec`: the records
of its program and environment, and the checks that make every error name the file, the field and what
is allowed."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import keyword
import math
import os
import re
import sys
from pathlib import Path
from typing import Any, Mapping

from ..errors import TexmorphError, check_id
from ..method import INPUTS, PROVENANCE, TRACKS, MethodSpec
from .process import DROPPED_ENV, DROPPED_PREFIX

__all__ = [
    "load_method_file",
    "method_files",
    "check_timeout",
    "ExternalSpec",
    "ExternalProgram",
    "Environment",
    "ENV_METHOD_FILES",
    "CONFIG_PLACEHOLDER",
]

#: os.pathsep-separated TOML files or folders of them, registered like installed methods
ENV_METHOD_FILES = "TEXMORPH_METHOD_FILES"
_TOP = {
    "id",
    "name",
    "version",
    "track",
    "description",
    "granularity",
    "inputs",
    "url",
    "paper",
    "license",
    "run",
    "config",
    "env",
}
_RUN = {"command", "python", "venv", "timeout_s", "env"}
_ENV = {"python", "requirements", "requirements_file"}
_DEFAULT_INPUTS = {"image-pair": ("endpoints",), "multiview": ("source_views", "target_views")}
#: config fields the adapter adds itself (plumbing, settable with --set); a [config] key may not take these names
_RESERVED = ("timeout_s",)
_CONFIG_KEY = re.compile(r"^[a-z_][a-z0-9_]*$")
CONFIG_PLACEHOLDER = re.compile(r"\{config\.([^{}]*)\}")


@dataclasses.dataclass(frozen=True)
class Environment:
    """The ``[env]`` table: a virtualenv that texmorph creates and caches under the data folder."""

    python: str  # the interpreter that creates it (a path, or a name on PATH); "" for texmorph's own
    requirements: tuple[str, ...]  # pip requirement strings
    requirements_file: str  # absolute path of a requirements file, or ""
    key: str  # sha256 of what it is made of (the folder's name under <data>/envs/)


@dataclasses.dataclass(frozen=True)
class ExternalProgram:
    """How an external method's program runs (the spec file's ``[run]`` and ``[env]`` tables):
    provenance, never part of the method's config."""

    spec_file: str  # the TOML file, absolute
    spec_sha256: str
    command: tuple[str, ...]
    python: str = ""  # {python} from [run] python / venv, absolute ("" without, or with [env])
    granularity: str = "pair"  # "pair" | "view"
    env: tuple[tuple[str, str], ...] = ()  # environment variables added to the program's
    environment: Environment | None = None  # [env]


@dataclasses.dataclass(frozen=True)
class ExternalSpec(MethodSpec):
    """The spec of a method declared by a TOML file: a :class:`MethodSpec` with the program."""

    program: ExternalProgram | None = None

    def record(self) -> dict[str, Any]:
        """The method record; ``package`` names the program (the TOML's name and version, the
        spec file's name and sha256), not texmorph, whose adapter runs it."""
        rec = super().record()
        prog = self.program
        rec["package"] = {
            "name": self.name,
            "version": self.version,
            "spec_file": Path(prog.spec_file).name if prog else "",
            "spec_sha256": prog.spec_sha256 if prog else "",
        }
        return rec


def method_files(env: str | None = None) -> list[Path]:
    """The TOML files named by ``$TEXMORPH_METHOD_FILES`` (folders contribute their ``*.toml``)."""
    raw = os.environ.get(ENV_METHOD_FILES, "") if env is None else env
    out: list[Path] = []
    for part in raw.split(os.pathsep):
        if not part.strip():
            continue
        p = Path(part).expanduser()
        out.extend(sorted(p.glob("*.toml")) if p.is_dir() else [p])
    return out


def check_timeout(value: Any, where: str) -> float:
    """A time-out in seconds: a finite number > 0 (the TOML reader and ``--set`` both check it)."""
    if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value) or value <= 0:
        raise TexmorphError(f"{where}timeout_s must be a positive, finite number of seconds, got {value!r}")
    return float(value)


def load_method_file(path: str | Path) -> ExternalSpec:
    """A :class:`MethodSpec` from an external method's TOML file; every error names the file,
    the field and what is allowed."""
    path = Path(path).expanduser().resolve()
    raw, doc = _read_toml(path)
    run, mid, track, granularity = _read_head(path, doc)
    command, python, environment = _read_program(path, doc, run)
    timeout, env = _read_run_env(path, run)
    inputs = tuple(doc.get("inputs", _DEFAULT_INPUTS[track]))
    bad = [i for i in inputs if i not in INPUTS]
    if bad:
        raise TexmorphError(f"{path}: unknown inputs {bad}; known: {list(INPUTS)}")
    science = _read_config(path, doc.get("config", {}))
    for name in CONFIG_PLACEHOLDER.findall(" ".join(command)):
        if name not in science:
            raise TexmorphError(
                f"{path}: [run] command uses {{config.{name}}}, but [config] has no {name!r}; "
                f"[config] keys: {sorted(science) or '(none)'}"
            )
    program = ExternalProgram(
        spec_file=str(path),
        spec_sha256=hashlib.sha256(raw).hexdigest(),
        command=tuple(command),
        python=python,
        granularity=granularity,
        env=tuple(sorted(env.items())),
        environment=environment,
    )
    return ExternalSpec(
        id=mid,
        name=str(doc.get("name", mid)),
        version=str(doc.get("version", "1")),
        description=str(doc.get("description", f"external program ({path.name})")),
        track=track,
        implementation="texmorph.external:ExternalMethod",
        inputs=inputs,
        outputs=("rgba",),
        config=_config_class(mid, science, timeout),
        url=str(doc.get("url", "")),
        paper=str(doc.get("paper", "")),
        license=str(doc.get("license", "")),
        program=program,
    )


def _read_toml(path: Path) -> tuple[bytes, dict[str, Any]]:
    """The file's bytes (its sha256 is the spec's provenance) and its TOML."""
    import tomllib

    if not path.is_file():
        raise TexmorphError(f"external method file {path} does not exist")
    raw = path.read_bytes()
    try:
        return raw, tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise TexmorphError(f"{path}: not valid TOML ({e})") from None


def _need(path: Path, d: Mapping[str, Any], key: str, typ: type, where: str = "") -> Any:
    """``d[key]``, which must be there and be a ``typ``."""
    if key not in d:
        raise TexmorphError(f"{path}: missing {where}{key!r}")
    if not isinstance(d[key], typ):
        raise TexmorphError(f"{path}: {where}{key!r} must be a {typ.__name__}, got {type(d[key]).__name__}")
    return d[key]


def _read_head(path: Path, doc: dict[str, Any]) -> tuple[dict[str, Any], str, str, str]:
    """The keys the file may have, its ``[run]`` table, and the method's id, track and granularity."""
    unknown = sorted(set(doc) - _TOP)
    if unknown:
        raise TexmorphError(f"{path}: unknown keys {unknown}; allowed: {sorted(_TOP)}")
    run = _need(path, doc, "run", dict)
    unknown = sorted(set(run) - _RUN)
    if unknown:
        raise TexmorphError(f"{path}: unknown keys in [run] {unknown}; allowed: {sorted(_RUN)}")
    mid = check_id("method", _need(path, doc, "id", str))
    track = _need(path, doc, "track", str)
    if track not in TRACKS:
        raise TexmorphError(f"{path}: track must be one of {list(TRACKS)}, got {track!r}")
    granularity = doc.get("granularity", "pair")
    if granularity not in ("pair", "view") or (granularity == "view" and track != "image-pair"):
        raise TexmorphError(
            f"{path}: granularity must be 'pair' or (image-pair methods only) 'view', "
            f"got {granularity!r} for a {track} method"
        )
    return run, mid, track, granularity


def _read_program(path: Path, doc: dict[str, Any], run: dict[str, Any]) -> tuple[list[str], str, Environment | None]:
    """``[run] command`` and what fills its ``{python}``: ``[run] python``, ``[run] venv`` or an ``[env]``
    table (one of them)."""
    command = _need(path, run, "command", list, "[run] ")
    if not command or not all(isinstance(a, str) for a in command):
        raise TexmorphError(
            f"{path}: [run] command must be a non-empty list of strings (an argument list; no "
            'shell), e.g. ["{python}", "{spec_dir}/morph.py", "--task", "{task}"]'
        )
    given = [k for k in ("python", "venv") if k in run] + (["[env]"] if "env" in doc else [])
    if len(given) > 1:
        raise TexmorphError(f"{path}: give one of [run] python, [run] venv and an [env] table, got {given}")
    python = ""
    if "python" in run:
        python = _interpreter(path.parent, _need(path, run, "python", str, "[run] "))
    elif "venv" in run:
        python = str(_resolve(path.parent, _need(path, run, "venv", str, "[run] ")) / "bin" / "python")
    environment = _read_env(path, doc["env"]) if "env" in doc else None
    if "{python}" in " ".join(command) and not python and environment is None:
        raise TexmorphError(
            f"{path}: [run] command uses {{python}} but gives no interpreter: add an [env] table "
            "(texmorph builds the environment), or [run] python or venv"
        )
    return command, python, environment


def _read_run_env(path: Path, run: dict[str, Any]) -> tuple[float, dict[str, str]]:
    """``[run] timeout_s`` and ``[run] env``: variables for the program, none of texmorph's data paths."""
    timeout = check_timeout(run.get("timeout_s", 3600), f"{path}: [run] ")
    env = run.get("env", {})
    if not isinstance(env, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in env.items()):
        raise TexmorphError(f"{path}: [run] env must be a table of strings")
    ours = sorted(k for k in env if k.startswith(DROPPED_PREFIX) or k in DROPPED_ENV)
    if ours:
        raise TexmorphError(
            f"{path}: [run] env may not set {ours}: a program does not get texmorph's data paths "
            "or interpreter settings"
        )
    return timeout, env


def _config_class(mid: str, science: dict[str, tuple[str, Any]], timeout: float) -> type:
    """The method's config: a frozen dataclass of the ``[config]`` fields (its science) and ``timeout_s``
    (provenance)."""
    fields: list[tuple[str, str, Any]] = [(k, typ, dataclasses.field(default=v)) for k, (typ, v) in science.items()]
    fields.append(("timeout_s", "float", dataclasses.field(default=timeout, metadata={PROVENANCE: True})))
    config = dataclasses.make_dataclass(
        f"ExternalConfig_{mid.replace('-', '_')}",
        fields,
        frozen=True,
        namespace={"__post_init__": _check_config, "_method_id": mid},
    )
    config.__module__ = __name__.rpartition(".")[0]  # texmorph.external, where the public names live
    return config


def _check_config(self: Any) -> None:
    """``__post_init__`` of an external method's config: what ``--set`` may not make of it."""
    check_timeout(self.timeout_s, f"method {self._method_id!r}: ")


def _read_config(path: Path, table: Any) -> dict[str, tuple[str, Any]]:
    """The ``[config]`` table as ``{key: (type, default)}``: bool, int, float (finite), str, or a
    list of one of those (a tuple)."""
    if not isinstance(table, dict):
        raise TexmorphError(f"{path}: config must be a table ([config] KEY = VALUE), got {type(table).__name__}")
    out: dict[str, tuple[str, Any]] = {}
    for key, value in table.items():
        if not _CONFIG_KEY.match(key) or keyword.iskeyword(key) or key in _RESERVED:
            raise TexmorphError(
                f"{path}: [config] key {key!r} must match [a-z_][a-z0-9_]*, not be a Python keyword "
                f"and not be one of {list(_RESERVED)} (set in [run])"
            )
        typ = _scalar_type(value)
        if typ is None and isinstance(value, list):
            kinds = {_scalar_type(v) for v in value}
            if kinds <= {"int", "float"} and kinds:
                kinds = {"float"} if "float" in kinds else {"int"}
                value = [float(v) for v in value] if kinds == {"float"} else value
            if len(kinds) <= 1 and None not in kinds:
                typ, value = f"tuple[{next(iter(kinds), 'str')}, ...]", tuple(value)
        if typ is None:
            raise TexmorphError(
                f"{path}: [config] {key} = {value!r}: a value must be a bool, an integer, a finite "
                "float, a string or a list of one of those"
            )
        out[key] = (typ, value)
    return out


def _scalar_type(value: Any) -> str | None:
    if isinstance(value, bool):
        return "bool"
    if isinstance(value, int):
        return "int"
    if isinstance(value, float):
        return "float" if math.isfinite(value) else None
    if isinstance(value, str):
        return "str"
    return None


def _read_env(path: Path, table: Any) -> Environment:
    """The ``[env]`` table, with the key that names its folder: a hash of the interpreter asked
    for, the requirements and the requirements file's content."""
    if not isinstance(table, dict):
        raise TexmorphError(f"{path}: env must be a table ([env] python / requirements / requirements_file)")
    unknown = sorted(set(table) - _ENV)
    if unknown:
        raise TexmorphError(f"{path}: unknown keys in [env] {unknown}; allowed: {sorted(_ENV)}")
    python = table.get("python", "")
    if not isinstance(python, str):
        raise TexmorphError(
            f"{path}: [env] python must be a string (an interpreter's path or name, e.g. 'python3.11'), got {python!r}"
        )
    reqs = table.get("requirements", [])
    if not isinstance(reqs, list) or not all(isinstance(r, str) and r.strip() for r in reqs):
        raise TexmorphError(f"{path}: [env] requirements must be a list of pip requirement strings, got {reqs!r}")
    req_file, req_text = "", None
    if "requirements_file" in table:
        if not isinstance(table["requirements_file"], str):
            raise TexmorphError(f"{path}: [env] requirements_file must be a path (relative to this file)")
        f = _resolve(path.parent, table["requirements_file"])
        if not f.is_file():
            raise TexmorphError(f"{path}: [env] requirements_file {f} does not exist")
        req_file, req_text = str(f), f.read_text(encoding="utf-8", errors="replace")
    creator = _interpreter(path.parent, python) if python else ""
    blob = json.dumps(
        {
            "python": python or f"texmorph's python {sys.version_info[0]}.{sys.version_info[1]}",
            "requirements": list(reqs),
            "requirements_file": req_text,
        },
        sort_keys=True,
    )
    return Environment(
        python=creator,
        requirements=tuple(reqs),
        requirements_file=req_file,
        key=hashlib.sha256(blob.encode()).hexdigest(),
    )


def _resolve(base: Path, p: str) -> Path:
    q = Path(p).expanduser()
    return q if q.is_absolute() else (base / q)


def _interpreter(base: Path, p: str) -> str:
    """A path (relative to the spec's folder) as an absolute path; a bare name (``python3.11``)
    as it is, for PATH."""
    return p if "/" not in p else str(_resolve(base, p))
