#!/usr/bin/env bash
# The prepared GPU check, one command (about 8 minutes on one H100, compiles included):
#   1. bench/env_throughput.py on the accelerator path (bench/accelerator.py): highway-v0,
#      highway-fast-v0 and the 3 + 10 multi-agent setup at 1,024, 8,192 and 65,536 envs,
#      with compile time and memory (the tables are rewritten after each measurement);
#   2. examples/train_ippo.py --num-envs 4096 for ~7M env steps (training env-steps/s).
# Results go to $OUT (the device tool's output folder: six files) or bench/results/gpu/.
#
# With the device tool, from this machine (after `bash bench/gpu_wheels.sh` once):
#   run(command="bash bench/gpu_run.sh", carry=[".whl"], timeout_s=600)
# DRY_RUN=1 runs the same path on the CPU backend in small (about 2 minutes on 2 cores).
set -euo pipefail
if [ "${DRY_RUN:-0}" = 1 ]; then
  bench_args=(--accelerator-path --num-envs 64 256 --steps 4 --repeats 1)
  ippo_args=(--num-envs 64 --num-steps 8 --total-timesteps 4096 --eval-episodes 8)
else
  bench_args=(--num-envs 1024 8192 65536 --repeats 3)
  ippo_args=(--num-envs 4096 --num-steps 16 --total-timesteps 6815744)
fi
out=${OUT:-bench/results/gpu}
mkdir -p "$out"
export PYTHONUNBUFFERED=1
if ! python3 -c "import gymnasium, tyro, distrax, flashbax" 2>/dev/null; then
  [ -d .whl ] || { echo "missing packages and no .whl/: run bash bench/gpu_wheels.sh first"; exit 1; }
  python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --target /tmp/site .whl/*.whl
  export PYTHONPATH=/tmp/site${PYTHONPATH:+:$PYTHONPATH}
fi
(nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv || true) | tee "$out/gpu.txt"
python3 -c "import jax; print('jax', jax.__version__, jax.devices())" | tee -a "$out/gpu.txt"
timeout 360 python3 bench/env_throughput.py --cases highway-fast-v0 multi-agent highway-v0 \
  --skip-peers "${bench_args[@]}" --out "$out/env_throughput_gpu" 2>&1 \
  | tee "$out/env_throughput_gpu.log" || true
timeout 170 python3 examples/train_ippo.py "${ippo_args[@]}" --run-dir /tmp/ippo_gpu 2>&1 \
  | tee "$out/train_ippo_gpu.log" || true
cp /tmp/ippo_gpu/progress.csv "$out/train_ippo_gpu_progress.csv" 2>/dev/null || true
