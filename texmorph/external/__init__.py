"""External methods: a program in its own environment, run behind the Method interface.

A method that is research code with its own Python, CUDA and weights is declared by a small
TOML file instead of a Python class (docs/external_methods.md)::

    id = "my-morph"
    name = "My morph"
    version = "1"
    track = "image-pair"                 # or "multiview"
    description = "what it does, one line"
    granularity = "pair"                 # or "view" (image-pair: one run per evaluation camera)

    [config]                             # the method's options: typed defaults, `--set KEY=VALUE`
    ease = "linear"

    [env]                                # a virtualenv texmorph builds once and caches
    requirements = ["numpy", "pillow"]

    [run]                                # or python = "/path/to/python" / venv = "../envs/x" instead of [env]
    command = ["{python}", "{spec_dir}/morph.py", "--task", "{task}", "--ease", "{config.ease}"]
    timeout_s = 600
    env = { OMP_NUM_THREADS = "2" }

The ``[config]`` table is the method's science: its values are the run's config (recorded,
hashed, labelling table rows) and reach the program in ``task.json`` and through the
``{config}`` / ``{config.KEY}`` placeholders. Everything else (the spec file, the command, the
interpreter, the environment variables, the time-out) is plumbing: recorded as provenance
(``method.package``, ``method.provenance``), never part of the config or its hash, and never as
an absolute local path.

For each pair (or view), texmorph copies exactly the files the method's track allows into
``<work>/input`` (the ``texmorph export`` layout of one pair: ``source/`` and ``target/``
for multiview methods, ``eval/cameras.json`` always, ``eval/source|target/<camera>.png``
for image-pair methods), writes ``task.json`` (times, resolution, background, cameras, config,
absolute folders), and runs ``command`` as an argument list (never through a shell) with its
placeholders filled in by absolute paths. The program runs under ``_supervise.py``: in a session
of its own, below a child subreaper that kills every process the program started (also one that
called ``setsid()``) when the program exits, at its time-out, on Ctrl-C and SIGTERM, and when
texmorph itself dies. Its environment has none of texmorph's data paths (``TEXMORPH_*``), its
output goes to ``<work>/log.txt`` (capped), and ``<output>/<camera>/<k>.png`` is read back (k
indexes the task's times, three digits). A program that fails, hangs or writes too little fails
its pair only, with the tail of its log in the results. Frames are then validated and scored by
the same code as every other method.

Conda environments and containers go into ``command`` itself (``["conda", "run", "-n",
"env", "python", ...]``, ``["docker", "run", "--rm", "-v", "{input}:{input}", ...]``).
"""

from __future__ import annotations

from .environment import environment_dir, install_environment
from .process import LOG_HEAD_BYTES, LOG_TAIL_BYTES
from .program import TASK_FORMAT_VERSION, ExternalMethod
from .spec import (
    ENV_METHOD_FILES,
    Environment,
    ExternalProgram,
    ExternalSpec,
    check_timeout,
    load_method_file,
    method_files,
)

__all__ = [
    "load_method_file",
    "method_files",
    "ExternalMethod",
    "ExternalSpec",
    "ExternalProgram",
    "Environment",
    "install_environment",
    "environment_dir",
    "check_timeout",
    "ENV_METHOD_FILES",
    "TASK_FORMAT_VERSION",
    "LOG_HEAD_BYTES",
    "LOG_TAIL_BYTES",
]
