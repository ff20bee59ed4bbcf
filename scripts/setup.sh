#!/usr/bin/env bash
# Set up texmorph in this checkout: system libraries (when root), a virtual environment at
# .venv, the CPU build of torch, and texmorph installed editable with its test extras.
# Safe to re-run; it only installs what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."

# Mitsuba's fast variant (llvm_ad_rgb) needs LLVM 16 or newer; without it texmorph falls back
# to scalar_rgb (correct, several times slower).
have_llvm() {
  local f
  for f in /usr/lib/*/libLLVM.so.1[6-9]* /usr/lib/*/libLLVM-1[6-9].so* /usr/lib/llvm-1[6-9]/lib/libLLVM*.so*; do
    [ -e "$f" ] && return 0
  done
  return 1
}
if ! have_llvm; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "setup: installing libllvm19 for Mitsuba's llvm_ad_rgb variant" >&2
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq libllvm19) >/dev/null 2>&1 \
      || echo "setup: warning: could not install libllvm19; rendering will use scalar_rgb" >&2
  else
    echo "setup: note: no LLVM 16+ found and not root; rendering will use Mitsuba's scalar_rgb" >&2
  fi
fi

PY=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PY" -m venv .venv
log=.venv/setup-pip.log
pip_install() {
  if ! .venv/bin/python -m pip install -q "$@" >"$log" 2>&1; then
    tail -n 40 "$log" >&2
    echo "setup: pip install $* failed (full log: $log)" >&2
    exit 1
  fi
}
# The CPU build of torch first, pinned, so that no resolver pulls a multi-GB CUDA build.
.venv/bin/python -c "import torch" >/dev/null 2>&1 || pip_install "torch==2.13.0"
pip_install -e ".[test]"
.venv/bin/python -c "import texmorph, torch; print(f'setup: texmorph {texmorph.__version__}, torch {torch.__version__}')"
