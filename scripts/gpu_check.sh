#!/usr/bin/env bash
# Prepared GPU check (README): parity replays on CUDA in f64 and f32, then the CUDA benchmark at batch 1024,
# 16384 and 65536; the float64 replays and a benchmark on Vulkan too where the GPU has a Vulkan driver; all
# written to one file. Usage: scripts/gpu_check.sh [OUT_FILE]
# Taichi is installed from wheels in .whl/ when present (for machines without a package index),
# else from PyPI; voxtai itself runs from this checkout.
set -euo pipefail
cd "$(dirname "$0")/.."
out="${1:-${OUT:-.}/gpu_check.txt}"
if ! command -v nvidia-smi >/dev/null 2>&1 || ! nvidia-smi -L >/dev/null 2>&1; then
  echo "gpu_check: no NVIDIA GPU found (nvidia-smi is missing or sees no device); nothing was run" >&2
  exit 2
fi
py="${PYTHON:-python3}"
if ! "$py" -c "import taichi" >/dev/null 2>&1; then
  if compgen -G ".whl/*.whl" >/dev/null; then
    site="$(mktemp -d)"
    "$py" -m pip install -q --no-index --no-deps --no-compile --target "$site" .whl/*.whl
    export PYTHONPATH="$site${PYTHONPATH:+:$PYTHONPATH}"
  else
    "$py" -m pip install -q "taichi>=1.7,<1.8"
  fi
fi
export PYTHONUNBUFFERED=1
exec timeout 420 "$py" scripts/gpu_check.py --out "$out"
