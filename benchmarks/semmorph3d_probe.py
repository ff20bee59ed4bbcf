"""Run one SemMorph3D variant on one pair and score it, reusing trained networks across variants.

    .venv/bin/python benchmarks/semmorph3d_probe.py --method semmorph3d-plus --split mini --pair dog-cow \\
        [--set FIELD=VALUE ...] [--out /tmp/probe] [--tag NAME]

The experiments of docs/semmorph3d.md ("semmorph3d-plus") were iterated with it: variants
that differ only outside training (appearance, partners, handover, floaters) share one
trained pair, because the work folder is keyed by the training fields, and the method reuses
``networks.pt`` when the key matches. Writes the frames in the predictions layout
(``OUT/<tag>/predictions/<pair>/<camera>/<k>.png``), prints the per-pair scores of the default
metrics plus detail retention and floaters per t (the worst camera), the method's report
(stages, Pi's entropy and coverage, rotation, refinement), and appends a JSON line to
``OUT/probe.jsonl``. Fits must be cached (one `texmorph eval` of the split).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import time
from pathlib import Path

import numpy as np


def _parse_set(items: list[str]) -> dict[str, str]:
    out = {}
    for it in items:
        k, _, v = it.partition("=")
        out[k] = v
    return out


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--method", default="semmorph3d-plus")
    ap.add_argument("--split", default="mini")
    ap.add_argument("--pair", default="dog-cow")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    ap.add_argument("--out", default="/tmp/semmorph3d-probe")
    ap.add_argument("--tag", default="")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--no-3d", action="store_true", help="skip the pair-scope metrics (tsed, chamfer, parts)")
    ap.add_argument("--tsed", action="store_true", help="also score tsed (80 SIFT extractions a pair: slow)")
    ap.add_argument(
        "--networks",
        default="",
        help="networks.pt of an earlier run with the same training fields "
        "(e.g. a `texmorph eval` work folder): used instead of training",
    )
    return ap


def _rekeyed_networks(networks: str, config, split, pair, work: Path) -> None:
    """``networks`` (trained by an earlier run whose code computed the same training) under this
    code's key, into ``work``, where the method's prepare finds it."""
    import torch

    from texmorph_gaussians.fitting import PRESETS, cache_path
    from texmorph_methods.fits import default_cache_dir
    from texmorph_methods.semmorph3d.method import train_key

    fcfg = dataclasses.replace(PRESETS[config.fit_preset], background=tuple(split.background))
    fit_ids = [cache_path(cap, fcfg, default_cache_dir()).stem for cap in (pair.source, pair.target)]
    d = torch.load(networks, weights_only=False)
    d["key"] = train_key(config, fit_ids)
    torch.save(d, work / "networks.pt")


def _scores(args, pred: Path, split, pair) -> tuple[dict, np.ndarray, np.ndarray, float]:
    """The pair's scores (with the endpoints' PSNR), detail retention and floaters per camera and t, and
    the seconds scoring took."""
    from texmorph.registry import registry
    from texmorph.scoring import load_view, score_pair
    from texmorph_metrics.detail import detail_retention_series
    from texmorph_metrics.fidelity import psnr
    from texmorph_metrics.floaters import floaters_series

    metrics = [
        m
        for m in registry.metric_specs(None)
        if (not args.no_3d or m.scope == "view")
        and m.id not in ("seconds", "peak_memory_mb")
        and (args.tsed or not m.id.startswith("tsed"))
    ]
    t0 = time.perf_counter()
    vals = score_pair(pred, split, pair, metrics)
    t_score = time.perf_counter() - t0
    views = [load_view(pred, split, pair, c, None) for c in pair.cameras]
    det = np.array([detail_retention_series(v)["detail_retention_per_t"]["y"] for v in views])
    flo = np.array([floaters_series(v)["floater_excess_per_t"]["y"] for v in views])
    vals["psnr_t0"] = float(np.mean([psnr(v.frames_rgb[0], v.ga_rgb) for v in views]))
    vals["psnr_t1"] = float(np.mean([psnr(v.frames_rgb[-1], v.gb_rgb) for v in views]))
    return vals, det, flo, t_score


#: the scores printed, in this order
KEYS = (
    "psnr_t0",
    "psnr_t1",
    "endpoint_psnr",
    "endpoint_margin",
    "mse_ssim",
    "delta_e",
    "delta_e_max",
    "ei",
    "ei_silhouette",
    "ghosting",
    "coverage_min",
    "detail_retention",
    "detail_retention_min",
    "floater_excess",
    "floater_excess_max",
    "tsed",
    "chamfer_t1",
    "part_transfer",
    "part_transfer_margin",
)


def _print_report(vals: dict, det: np.ndarray, flo: np.ndarray, rep: dict) -> None:
    print("  " + "  ".join(f"{k}={vals[k]:.4g}" for k in KEYS if k in vals))
    print("  detail per t (mean over cameras): " + " ".join(f"{x:.2f}" for x in det.mean(0)))
    print("  detail per t (worst camera):      " + " ".join(f"{x:.2f}" for x in det.min(0)))
    print("  floaters per t (worst camera):    " + " ".join(f"{x:.3f}" for x in flo.max(0)))
    print("  stages: " + json.dumps(rep.get("stages", {})))
    print(
        f"  pi entropy {rep.get('pi_entropy')} coverage {rep.get('pi_coverage')}  "
        + json.dumps(rep.get("correspondence", {}))
    )
    shown = (
        "psnr_free_fit",
        "psnr_bound_before",
        "psnr_bound_after",
        "offset_hist_before",
        "offset_hist_after",
        "seconds",
        "cached",
    )
    for st in rep.get("refined_binding") or []:
        print("  refined: " + json.dumps({k: st.get(k) for k in shown}))


def main() -> None:
    args = _parser().parse_args()

    import torch

    torch.set_num_threads(args.threads)
    from texmorph.method import MethodInputs
    from texmorph.registry import registry
    from texmorph.runner import render_pair
    from texmorph.splits import load_split
    from texmorph_methods.semmorph3d.train import training_fields

    spec = registry.method(args.method)
    config = spec.make_config(_parse_set(args.set))
    split = load_split(args.split)
    pair = split.pair(args.pair)
    train_key = hashlib.sha256(json.dumps(training_fields(config), sort_keys=True, default=str).encode()).hexdigest()[
        :12
    ]
    out = Path(args.out)
    config_json = json.dumps(dataclasses.asdict(config), sort_keys=True, default=str)
    tag = args.tag or f"{args.method}-{hashlib.sha256(config_json.encode()).hexdigest()[:8]}"
    work = out / "work" / args.split / args.pair / train_key
    work.mkdir(parents=True, exist_ok=True)
    impl = spec.build(config)
    if args.networks:
        _rekeyed_networks(args.networks, config, split, pair, work)
    inputs = MethodInputs.for_pair(
        spec, pair, split.resolution, split.background, split.times, stage=out / "inputs" / args.split / args.pair
    )
    t0 = time.perf_counter()
    impl.prepare(inputs, work, lambda i, n, msg: None)
    t_prep = time.perf_counter() - t0
    pred = out / tag / "predictions"
    t0 = time.perf_counter()
    render_pair(impl, spec, split, pair.id, pred / pair.id, lambda msg: None)
    t_render = time.perf_counter() - t0
    vals, det, flo, t_score = _scores(args, pred, split, pair)
    rep = impl.summary()
    print(f"{tag}  {args.split}/{pair.id}  prepare {t_prep:.1f} s  render {t_render:.1f} s  score {t_score:.1f} s")
    _print_report(vals, det, flo, rep)
    rec = {
        "tag": tag,
        "method": args.method,
        "split": args.split,
        "pair": pair.id,
        "set": args.set,
        "values": vals,
        "detail_per_t_mean": det.mean(0).tolist(),
        "detail_per_t_min": det.min(0).tolist(),
        "floaters_per_t_max": flo.max(0).tolist(),
        "report": rep,
        "seconds": {"prepare": t_prep, "render": t_render},
    }
    with open(out / "probe.jsonl", "a") as f:
        f.write(json.dumps(rec, default=str) + "\n")


if __name__ == "__main__":
    main()
