#!/usr/bin/env bash
# The throughput table on an accelerator machine, appended to benchmarks/RESULTS.md as a
# section of its own:   bash benchmarks/gpu.sh
# Uses the python on PATH if its JAX sees a GPU; otherwise installs jax[cuda12] into it
# (a machine without a registry must come with a CUDA JAX). Sweeps there use lane blocks of
# 4096 (ipcjax.sweep.engine.SWEEP_LANES).
set -euo pipefail
cd "$(dirname "$0")/.."
if ! python -c "import jax, sys; sys.exit(0 if jax.devices('gpu') else 1)" 2>/dev/null; then
  pip install -q -U "jax[cuda12]"
fi
pip install -q -e . 2>/dev/null || true
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader || true
python benchmarks/throughput.py --quick --out benchmarks/RESULTS.md
