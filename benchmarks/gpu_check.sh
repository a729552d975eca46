#!/usr/bin/env bash
# The GPU check, at most 10 minutes on one GPU: run it first whenever a GPU is at hand and keep what it writes.
#
#   bash benchmarks/gpu_check.sh
#
# 1. the device: nvidia-smi (when present) and what torch sees; exits at once, code 1, without a CUDA GPU;
# 2. pytest -m cuda tests/cuda (the CUDA tests: bf16 training step, SIGReg / Lambda-Reg vs the CPU, the planner's
#    ranking vs the CPU, evaluation with CPU envs and a GPU model, a 1-process NCCL DDP step);
# 3. benchmarks/gpu_check.py: a paper-preset training step (200 steps of 128 x 4 synthetic frames, bf16 autocast:
#    images/s, peak memory) and a paper-budget CEM plan (300 / 30 / 30, horizon 5: s/plan, fp32 costs), written
#    to benchmarks/results/gpu_<UTC timestamp>.json with the tests' outcome.
# Exit status: 0 when the tests passed and the timings were written, else the first failure's.
set -uo pipefail
cd "$(dirname "$0")/.."
export MUJOCO_GL="${MUJOCO_GL:-egl}"
PY="${PYTHON:-python}"

echo "== device"
if command -v nvidia-smi >/dev/null 2>&1; then
    nvidia-smi --query-gpu=index,name,driver_version,memory.total,compute_cap --format=csv
else
    echo "nvidia-smi: not found"
fi
"$PY" benchmarks/gpu_check.py --device-only || exit $?

echo "== pytest -m cuda tests/cuda"
log="$(mktemp)"
timeout 300 "$PY" -m pytest -m cuda tests/cuda -q -p no:cacheprovider 2>&1 | tee "$log"
tests_rc=${PIPESTATUS[0]}
summary="$(grep -E '(passed|failed|skipped|error)' "$log" | tail -n 1)"
rm -f "$log"

echo "== timings"
timeout 270 "$PY" benchmarks/gpu_check.py --pytest-rc "$tests_rc" --pytest-summary "$summary"
bench_rc=$?

if [ "$tests_rc" -ne 0 ]; then
    echo "gpu_check: pytest -m cuda failed (exit $tests_rc)" >&2
    exit "$tests_rc"
fi
exit "$bench_rc"
