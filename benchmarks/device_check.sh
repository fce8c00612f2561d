#!/usr/bin/env bash
# The GPU check: the CUDA tests and the iteration benchmark with --device cuda, on a machine with
# a CUDA GPU and PyTorch. Packages the machine lacks (gymnasium, mujoco, ...) may come as wheels
# in .whl/ (pip download ... -d .whl); results go to $OUT (default results/device/).
#   bash benchmarks/device_check.sh
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-python3}
OUT=${OUT:-results/device}
mkdir -p "$OUT"
if [ -d .whl ]; then
    "$PY" -m pip install -q --no-index --no-deps --no-compile --upgrade --target /tmp/site .whl/*.whl
    export PYTHONPATH=/tmp/site:${PYTHONPATH:-}
fi
export PYTHONPATH=src:${PYTHONPATH:-} PYTHONUNBUFFERED=1
"$PY" -c "import torch; assert torch.cuda.is_available(), 'no CUDA device'; print(torch.cuda.get_device_name())"
"$PY" -m pytest -q -rs -p no:cacheprovider tests/test_cuda.py 2>&1 | tee "$OUT/cuda_tests.txt"
"$PY" benchmarks/iteration_speed.py --device cuda --out "$OUT/iteration_speed_cuda.md" 2>&1 \
    | tee "$OUT/iteration_speed_cuda.log"
