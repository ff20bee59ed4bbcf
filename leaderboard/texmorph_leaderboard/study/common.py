"""What the parts of the study kit share: the formats of its files, the criteria, and how a file of
the kit is read (it is input from strangers: size-capped, strict JSON)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

from texmorph.errors import TexmorphError

from ..tables.columns import USER_CRITERIA

__all__ = [
    "CRITERIA",
    "STUDY_FORMAT",
    "ANSWERS_FORMAT",
    "RESULTS_FORMAT",
    "MAX_ANSWERS_BYTES",
    "PRIOR_WINS",
    "PACKAGE_DIR",
    "sha256_hex",
    "load_json",
]

STUDY_FORMAT, ANSWERS_FORMAT, RESULTS_FORMAT = "texmorph-study", "texmorph-study-answers", "texmorph-study-results"
#: The criteria a study may ask, with the question and the explanation participants see (the paper's four).
CRITERIA = {
    "structure": (
        "Which morph keeps the structure better?",
        "The shape stays a coherent object in the frames in between: no tearing, melting or parts "
        "that resemble neither object.",
    ),
    "texture": (
        "Which morph's texture changes more smoothly?",
        "Colours and patterns change steadily, without flicker, jumps or smearing.",
    ),
    "edges": (
        "Which morph has cleaner edges?",
        "Outlines and edges stay continuous: no breaks, holes, speckle or floating fragments.",
    ),
    "overall": (
        "Which is the better morph overall?",
        "Your overall judgement of the transformation from the first object to the second.",
    ),
}
assert set(CRITERIA) == set(USER_CRITERIA)  # one list of criteria (the tables' User columns)
#: Largest answers file read (a participant's browser wrote it; it is input, not trusted).
MAX_ANSWERS_BYTES = 4 << 20
#: Virtual wins each way per compared pair of methods: a method that never wins gets a small score, not 0.
PRIOR_WINS = 0.05
#: The leaderboard package's folder (its templates and static files).
PACKAGE_DIR = Path(__file__).resolve().parent.parent


def sha256_hex(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def load_json(path: Path, limit: int, what: str) -> Any:
    try:
        size = path.stat().st_size
    except OSError as e:
        raise TexmorphError(f"{path}: cannot read the {what} ({e.strerror})") from e
    if size > limit:
        raise TexmorphError(f"{path}: {size} bytes; {what} files are at most {limit} bytes")
    try:
        return json.loads(
            path.read_text(encoding="utf-8"),
            parse_constant=lambda c: (_ for _ in ()).throw(ValueError(f"{c} is not JSON")),
        )
    except (UnicodeDecodeError, ValueError) as e:
        raise TexmorphError(f"{path}: not valid JSON ({e}); expected the {what}") from e
