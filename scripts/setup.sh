#!/usr/bin/env bash
# Creates .venv (when missing) and installs mars_gym with its RL and test extras, in editable mode.
#
# torch: an unpinned `pip install torch` pulls a CUDA build of several GB. So where pip's
# find-links folder holds a CPU wheel of torch (as on our CI machines), that version is installed
# first; elsewhere the CPU index of PyTorch is tried, and plain PyPI last. A torch already in the
# venv is kept. Nothing in pyproject.toml pins torch.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
PY=.venv/bin/python
"$PY" -m pip install -q --upgrade pip 2>/dev/null || true
if ! "$PY" -c "import torch" 2>/dev/null; then
  wheel=""
  for dir in ${PIP_FIND_LINKS:-}; do
    for f in "$dir"/torch-*+cpu-*.whl; do [ -f "$f" ] && wheel=$f; done
  done
  if [ -n "$wheel" ]; then
    version=$(basename "$wheel" | cut -d- -f2 | cut -d+ -f1)
    "$PY" -m pip install -q "torch==$version"
  else
    "$PY" -m pip install -q torch --index-url https://download.pytorch.org/whl/cpu \
      || "$PY" -m pip install -q torch
  fi
fi
"$PY" -m pip install -q -e ".[rl,plot,viz,log,ros,test]"
