"""Reading a study's answers: every file checked against ``study.json`` (its sha256, every trial, side and
criterion), as input from strangers."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping, Sequence

from texmorph.errors import TexmorphError

from .common import ANSWERS_FORMAT, MAX_ANSWERS_BYTES, STUDY_FORMAT, load_json, sha256_hex

__all__ = ["load_study", "answer_files", "read_answers"]


def load_study(path: Path) -> tuple[dict[str, Any], str]:
    path = Path(path)
    doc = load_json(path, 64 << 20, "study (study.json)")
    if not isinstance(doc, dict) or doc.get("format") != STUDY_FORMAT or doc.get("format_version") != 1:
        raise TexmorphError(f"{path}: not a texmorph study (format {STUDY_FORMAT!r}, version 1)")
    return doc, sha256_hex(path.read_bytes())


def answer_files(paths: Sequence[str | Path]) -> list[Path]:
    files: list[Path] = []
    for p in map(Path, paths):
        if p.is_dir():
            files += sorted(f for f in p.glob("*.json") if f.is_file())
        elif p.is_file():
            files.append(p)
        else:
            raise TexmorphError(f"{p}: no such answers file or folder")
    if not files:
        raise TexmorphError(f"no answers files (*.json) in {', '.join(map(str, paths))}")
    return files


def read_answers(path: Path, study: Mapping[str, Any], sha: str) -> dict[str, Any]:
    """One participant's answers, checked against the study: every trial known, its two sides the
    trial's two methods (or a check's morph and its frozen copy), one answer per criterion."""
    doc = load_json(path, MAX_ANSWERS_BYTES, "answers")
    where = str(path)
    if not isinstance(doc, dict) or doc.get("format") != ANSWERS_FORMAT or doc.get("format_version") != 1:
        raise TexmorphError(f"{where}: not a texmorph study answers file (format {ANSWERS_FORMAT!r}, version 1)")
    if doc.get("study_sha256") != sha:
        raise TexmorphError(
            f"{where}: answers to another study (study_sha256 {str(doc.get('study_sha256'))[:16]}...; "
            f"this study.json is {sha[:16]}...)"
        )
    pid = doc.get("participant")
    if not isinstance(pid, str) or not pid.strip() or len(pid) > 200:
        raise TexmorphError(f"{where}: 'participant' must be a non-empty id of at most 200 characters")
    crit = [c["id"] for c in study["criteria"]]
    trials = {t["id"]: t for t in study["trials"]}
    checks = {c["id"]: c for c in study["checks"]}
    alias = {v["alias"]: k for k, v in study["systems"].items()}
    alias["frozen"] = "frozen"
    answers = doc.get("answers")
    if not isinstance(answers, list) or len(answers) > 10 * (len(trials) + len(checks)) + 10:
        raise TexmorphError(f"{where}: 'answers' must be a list of at most one entry per trial")
    seen: set[tuple[str, str]] = set()
    out = []
    for i, a in enumerate(answers):
        at = f"{where}: answers[{i}]"
        if not isinstance(a, dict):
            raise TexmorphError(f"{at}: expected an object")
        kind, tid, left, right, choices = a.get("kind"), a.get("trial"), a.get("left"), a.get("right"), a.get("choices")
        if kind not in ("trial", "repeat", "check"):
            raise TexmorphError(f"{at}: kind {kind!r}; expected trial, repeat or check")
        if kind == "check":
            if tid not in checks:
                raise TexmorphError(f"{at}: unknown attention check {tid!r}")
            want = {checks[tid]["system"], "frozen"}
        else:
            if tid not in trials or (kind == "repeat" and tid not in study["repeats"]):
                raise TexmorphError(f"{at}: unknown {kind} {tid!r}")
            want = {trials[tid]["a"], trials[tid]["b"]}
        if not isinstance(left, str) or not isinstance(right, str) or left not in alias or right not in alias:
            raise TexmorphError(
                f"{at}: sides {left!r} / {right!r} are not the study's (aliases s1, s2, ... or 'frozen')"
            )
        left, right = alias[left], alias[right]
        if {left, right} != want or left == right:
            raise TexmorphError(f"{at}: sides {left!r} / {right!r}; trial {tid} shows {sorted(want)}")
        if (
            not isinstance(choices, dict)
            or set(choices) != set(crit)
            or any(v not in ("left", "right") for v in choices.values())
        ):
            raise TexmorphError(f"{at}: choices must answer each of {crit} with 'left' or 'right', got {choices!r}")
        if (kind, tid) in seen:
            raise TexmorphError(f"{at}: {kind} {tid} answered twice")
        seen.add((kind, tid))
        out.append(
            {
                "kind": kind,
                "trial": tid,
                "chosen": {c: left if choices[c] == "left" else right for c in crit},
                "other": {c: right if choices[c] == "left" else left for c in crit},
            }
        )
    return {"participant": pid.strip(), "answers": out, "file": where}
