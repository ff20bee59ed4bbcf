"""A run folder of `texmorph eval` (``OUT/<method>/<split>/``, docs/formats.md): its identity, its lock,
the pairs' statuses and the hashes of the frames they wrote. `eval` claims, resumes and writes it;
`verify` checks it, with the same code.

Layout (append-only, resumable)::

    run.json              identity of the run: method, config, split sha256
    predictions/          the submission layout of formats.md (predictions.json + frames)
    pairs/<pair>.json     per-pair status: ok (seconds, peak memory, device, frames' sha256) or error
    work/<pair>/          the method's scratch space (caches, checkpoints)
    inputs/<pair>/        while a pair runs: copies of what its method may see (MethodInputs.for_pair)
    .scores/<pair>.json   per-pair scores keyed by frame hashes and metric versions
    results.json          the scored results
    sheets/<pair>.png     contact sheet: GT A, the K frames, GT B, for up to three cameras
    sheets/<pair>.webp    orbit-and-morph animation (and <pair>.mp4 with imageio-ffmpeg)
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from .errors import TexmorphError, check_id
from .hashing import file_sha256, folder_digests
from .imageio import atomic_write_bytes
from .method import MethodSpec
from .types import Pair, Split
from .validate import frame_name

__all__ = [
    "RunFolder",
    "RunLock",
    "PairCheck",
    "Resumed",
    "run_dir",
    "run_identity",
    "run_science",
    "config_hash",
    "write_json",
    "frame_hashes",
    "changed_frames",
]


def run_dir(out: Path, method_id: str, split_id: str) -> Path:
    return Path(out) / check_id("method", method_id) / check_id("split", split_id)


def config_hash(spec: MethodSpec, config: dict[str, Any]) -> str:
    blob = json.dumps({"id": spec.id, "version": spec.version, "config": config}, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def run_identity(spec: MethodSpec, config_dict: dict[str, Any], split: Split) -> dict[str, Any]:
    """What ``run.json`` holds: the method's record, its config (as JSON) and hash, the split's id and sha256."""
    return {
        "method": spec.record(),
        "config": config_dict,
        "config_hash": config_hash(spec, config_dict),
        "split": {"id": split.id, "sha256": split.sha256},
    }


def run_science(identity: Any) -> dict[str, Any]:
    """What decides whether a run folder's predictions can be reused: the method (id,
    version, name), its config and the split; not provenance (the installed package), how
    tables group it (ablation_of), how its card describes it (description) or what it declares
    it used (inputs: the spec's, or the config's ``inputs_used``, which the config already holds)."""
    if not isinstance(identity, dict):
        return {"damaged": True}
    method = m if isinstance(m := identity.get("method"), dict) else {}
    provenance = ("package", "ablation_of", "inputs", "description")
    return {
        "method": {k: v for k, v in method.items() if k not in provenance},
        "config": identity.get("config"),
        "config_hash": identity.get("config_hash"),
        "split": identity.get("split"),
        **({"damaged": identity["damaged"]} if "damaged" in identity else {}),
    }


def write_json(path: Path, doc: Any) -> None:
    atomic_write_bytes(path, (json.dumps(doc, indent=2) + "\n").encode())


def frame_hashes(pair_dir: Path) -> dict[str, str]:
    """sha256 of every file a pair's rendering wrote (``<camera>/<k>.png``, geometry, ...), by relative path."""
    return folder_digests(pair_dir)


def changed_frames(pair_dir: Path, recorded: Mapping[str, str] | None, pair: Pair, K: int) -> list[str]:
    """Files of a finished pair that are missing or differ from the hashes recorded when they
    were written; without recorded hashes (runs of before), the frames that are missing."""
    if not recorded:
        return [
            f"{c}/{frame_name(k)}"
            for c in pair.cameras
            for k in range(K)
            if not (pair_dir / c / frame_name(k)).is_file()
        ]
    return [
        rel
        for rel, digest in recorded.items()
        if not (pair_dir / rel).is_file() or file_sha256(pair_dir / rel) != digest
    ]


class RunLock:
    """An exclusive ``flock`` on ``<root>/.lock`` (released by the kernel if the process dies)."""

    def __init__(self, root: Path):
        self.root = Path(root)
        self.fh: Any = None  # the open lock file while held

    def __enter__(self) -> "RunLock":
        import fcntl

        self.root.mkdir(parents=True, exist_ok=True)
        self.fh = open(self.root / ".lock", "a+")
        try:
            fcntl.flock(self.fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.fh.seek(0)
            holder = self.fh.read().strip() or "another process"
            self.fh.close()
            raise TexmorphError(
                f"{self.root} is being written by another `texmorph eval` ({holder}); wait for it "
                "to finish, or give this run another --out"
            ) from None
        self.fh.seek(0)
        self.fh.truncate()
        self.fh.write(f"pid {os.getpid()} since {time.strftime('%Y-%m-%d %H:%M:%S')}\n")
        self.fh.flush()
        return self

    def __exit__(self, *exc: Any) -> None:
        import fcntl

        if self.fh is not None:
            self.fh.seek(0)
            self.fh.truncate()
            fcntl.flock(self.fh.fileno(), fcntl.LOCK_UN)
            self.fh.close()


@dataclass(frozen=True)
class PairCheck:
    """One pair's status file as `verify` reports it: the recorded status and, for a finished pair,
    its files missing or changed since they were written (checked by hashes, or by presence for runs
    of before the frame hashes)."""

    pair: str
    status: str | None
    changed: tuple[str, ...] = ()
    by_hashes: bool = False


@dataclass(frozen=True)
class Resumed:
    """The finished pairs a run folder holds for a new `eval`: their statuses (in the order asked) and the
    pairs whose frames were lost or changed since they were written (deleted; they run again)."""

    statuses: dict[str, dict[str, Any]]
    redone: dict[str, list[str]]


@dataclass(frozen=True)
class RunFolder:
    """The run folder at ``root``; see the module's docstring for its layout."""

    root: Path

    @property
    def identity_path(self) -> Path:
        return self.root / "run.json"

    @property
    def predictions(self) -> Path:
        return self.root / "predictions"

    @property
    def status_dir(self) -> Path:
        return self.root / "pairs"

    @property
    def scores(self) -> Path:
        return self.root / ".scores"

    @property
    def results(self) -> Path:
        return self.root / "results.json"

    @property
    def sheets(self) -> Path:
        return self.root / "sheets"

    def identity(self) -> dict[str, Any]:
        """The run's ``run.json`` (raises if it cannot be read)."""
        return json.loads(self.identity_path.read_text())

    def claim(self, identity: dict[str, Any], force: bool = False) -> None:
        """Make the folder hold the run ``identity``: refuse one that holds a run of other science (another
        method version, config or split), or with ``force`` discard its predictions, statuses and scores;
        then write ``run.json`` and the folders the run writes into."""
        if self.identity_path.is_file():
            try:
                old = json.loads(self.identity_path.read_text())
            except (ValueError, UnicodeDecodeError):
                old = {"damaged": str(self.identity_path)}
            if run_science(old) != run_science(identity):
                if not force:
                    raise TexmorphError(self._other_run(old, identity))
                for sub in ("predictions", "pairs", ".scores"):
                    shutil.rmtree(self.root / sub, ignore_errors=True)
        self.root.mkdir(parents=True, exist_ok=True)
        write_json(self.identity_path, identity)
        self.predictions.mkdir(exist_ok=True)
        self.status_dir.mkdir(exist_ok=True)

    def _other_run(self, old: Any, identity: dict[str, Any]) -> str:
        """The refusal of :meth:`claim`: what differs between the run the folder holds and the new one."""
        was, now = run_science(old), run_science(identity)
        what = (
            "identity (run.json damaged)"
            if "damaged" in old
            else " and ".join(k for k in ("method", "config", "split") if was.get(k) != now.get(k))
        )
        fields = sorted(
            k
            for k in set(was.get("method") or {}) | set(now.get("method") or {})
            if (was.get("method") or {}).get(k) != (now.get("method") or {}).get(k)
        )
        if fields:
            what += f" ({', '.join(fields)} of the method record)"
        method, split = identity["method"], identity["split"]
        return (
            f"{self.root} holds a run with a different {what or 'method version/config'} "
            f"(old config hash {old.get('config_hash')}, "
            f"split sha {str(old.get('split', {}).get('sha256', ''))[:12]}, "
            f"method {old.get('method', {}).get('id')} v{old.get('method', {}).get('version')}; new "
            f"{identity['config_hash']}, {split['sha256'][:12]}, {method['id']} v{method['version']}). Use --out "
            "for a separate run, or --force to discard the old predictions"
        )

    def write_status(self, pid: str, status: dict[str, Any]) -> None:
        write_json(self.status_dir / f"{pid}.json", status)

    def write_manifest(self, manifest: dict[str, Any]) -> None:
        """The predictions' ``predictions.json``, rewritten as each pair ends (a run stopped at any point
        leaves a folder `texmorph score` takes)."""
        write_json(self.predictions / "predictions.json", manifest)

    def resume(self, split: Split, pairs: list[str]) -> Resumed:
        """The pairs of ``pairs`` that finished in an earlier run and whose files are as they were written;
        a damaged status runs its pair again, as does a pair whose frames were lost or changed (deleted here)."""
        statuses: dict[str, dict[str, Any]] = {}
        redone: dict[str, list[str]] = {}
        for pid in pairs:
            sp = self.status_dir / f"{pid}.json"
            if not (sp.is_file() and (self.predictions / pid).is_dir()):
                continue
            try:
                st = json.loads(sp.read_text())
            except (ValueError, UnicodeDecodeError):
                continue  # a damaged status: the pair runs again
            if st.get("status") != "ok":
                continue
            bad = changed_frames(self.predictions / pid, st.get("frames_sha256"), split.pair(pid), split.K)
            if bad:  # frames lost or overwritten since they were written (e.g. by a concurrent run)
                redone[pid] = bad
                shutil.rmtree(self.predictions / pid, ignore_errors=True)
                continue
            statuses[pid] = st
        return Resumed(statuses, redone)

    def check(self, split: Split) -> list[PairCheck]:
        """Every status file of the folder, by pair id: a finished pair's files checked against the hashes
        recorded when they were written (what `texmorph verify` reports)."""
        checks = []
        for st_path in sorted(self.status_dir.glob("*.json")):
            st = json.loads(st_path.read_text())
            pid = st_path.stem
            if st.get("status") != "ok":
                checks.append(PairCheck(pid, st.get("status")))
                continue
            recorded = st.get("frames_sha256")
            bad = changed_frames(self.predictions / pid, recorded, split.pair(pid), split.K)
            checks.append(PairCheck(pid, "ok", tuple(bad), by_hashes=bool(recorded)))
        return checks
