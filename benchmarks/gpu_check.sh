#!/usr/bin/env bash
# The GPU path in one short run on a CUDA machine (issue #17): environment, our CPU
# rasterizer against gsplat's CUDA kernels (values and gradients), and the mini dog fitted
# with `default` and `quality` on the GPU. See benchmarks/gpu_check.py for what it prints.
# Usage: bash benchmarks/gpu_check.sh [--capture DIR] [--quality-iterations N] [--skip-fits]
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || bash scripts/setup.sh
exec .venv/bin/python benchmarks/gpu_check.py "$@"
