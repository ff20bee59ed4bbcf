"""`--set KEY=VALUE` parsed by the config field's type (tuples, optionals, finite floats) or refused
with a message; provenance fields (how a method runs) stay out of the config and its hash."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from typing import Optional

import numpy as np
import pytest

from texmorph import MethodSpec, TexmorphError
from texmorph.method import PROVENANCE
from texmorph.registry import registry
from texmorph.runner import evaluate


@dataclass(frozen=True)
class Options:
    size: tuple[int, int] = (4, 4)
    weights: tuple[float, ...] = (0.5,)
    names: list[str] = field(default_factory=list)
    seed: Optional[int] = None
    level: float | None = 1.0
    flag: bool = False
    table: dict = field(default_factory=dict)
    timeout_s: float = field(default=60.0, metadata={PROVENANCE: True})


class Grey:
    def __init__(self, spec, config):
        self.config = config

    def prepare(self, inputs, workdir, progress):
        pass

    def render(self, camera, t):
        return np.full((camera.height, camera.width, 4), 0.5, dtype=np.float32)


SPEC = MethodSpec(
    id="options-test",
    name="O",
    version="1",
    description="",
    track="multiview",
    implementation=f"{__name__}:Grey",
    config=Options,
)


@pytest.mark.parametrize(
    "key, text, value",
    [
        ("size", "8,16", (8, 16)),
        ("size", "[8, 16]", (8, 16)),
        ("weights", "0.1, 0.2, 0.3", (0.1, 0.2, 0.3)),
        ("weights", "", ()),
        ("names", "a,b", ["a", "b"]),
        ("seed", "none", None),
        ("seed", "7", 7),
        ("level", "null", None),
        ("level", "2.5", 2.5),
        ("flag", "yes", True),
    ],
)
def test_set_parses_by_the_fields_type(key, text, value):
    assert getattr(SPEC.make_config({key: text}), key) == value


@pytest.mark.parametrize(
    "key, text, match",
    [
        ("size", "8", r"expects tuple\[int, int\], got '8' \(2 comma-separated values, got 1\)"),
        ("size", "8,x", r"expects tuple\[int, int\]"),
        ("weights", "[1, [2]]", "expected a list of plain values"),
        ("level", "inf", "not a finite number"),
        ("level", "nan", "not a finite number"),
        ("seed", "1.5", "expects"),
        ("flag", "maybe", "expects bool"),
        ("table", "{}", "which --set cannot parse"),
    ],
)
def test_set_refuses_what_does_not_parse(key, text, match):
    with pytest.raises(TexmorphError, match=match):
        SPEC.make_config({key: text})


def test_provenance_fields_stay_out_of_the_config_and_do_not_block_a_resume(tiny_split, tmp_path):
    cfg = SPEC.make_config({"timeout_s": "5"})
    assert "timeout_s" not in SPEC.config_dict(cfg) and SPEC.provenance(cfg) == {"timeout_s": 5.0}
    assert set(SPEC.config_dict(cfg)) == {f.name for f in dataclasses.fields(Options)} - {"timeout_s"}
    ms = registry.metric_specs(["coverage"])
    first = evaluate(SPEC, tiny_split, tmp_path, ms, show_progress=False)
    again = evaluate(SPEC, tiny_split, tmp_path, ms, {"timeout_s": "5"}, show_progress=False)  # no --force needed
    assert sorted(again.resumed) == sorted(p.id for p in tiny_split.pairs)
    assert first.results["method"]["config"] == again.results["method"]["config"]
    assert "timeout_s" not in again.results["method"]["config"]
    assert again.results["method"]["provenance"] == {"timeout_s": 5.0} and again.write_status == "updated"
    run = json.loads((tmp_path / SPEC.id / tiny_split.id / "run.json").read_text())
    assert "timeout_s" not in run["config"]


def test_types_written_without_postponed_annotations_parse_too():
    Plain = dataclasses.make_dataclass(
        "Plain",
        [("size", tuple[int, int], field(default=(1, 1))), ("seed", Optional[int], field(default=None))],
        frozen=True,
    )
    spec = MethodSpec(
        id="plain-test",
        name="P",
        version="1",
        description="",
        track="multiview",
        implementation=f"{__name__}:Grey",
        config=Plain,
    )
    cfg = spec.make_config({"size": "2,3", "seed": "4"})
    assert (cfg.size, cfg.seed) == ((2, 3), 4)
