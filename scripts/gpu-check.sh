#!/usr/bin/env bash
# The GPU path on a machine with a real GPU (written for an NVIDIA card under Vulkan): builds
# cmflow with `--features gpu`, prints the adapter, runs the GPU-versus-CPU agreement tests, and
# times the networks on the card. Prints everything; with $OUT set (the device runner's output
# folder) it also leaves the figures there as JSON.
#
#   scripts/gpu-check.sh               # not yet run on a real card: its time is unmeasured
#
# Needs the Rust toolchain and a Vulkan driver (NVIDIA's ships one; `vulkaninfo --summary`
# lists the adapters when vulkan-tools is installed).
set -euo pipefail
cd "$(dirname "$0")/.."
out="${OUT:-target/gpu-check}"
mkdir -p "$out"
export CARGO_TERM_COLOR=never
XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
export XDG_RUNTIME_DIR
features="cmflow-nn/gpu,cmflow-cli/gpu"

say() { echo "== $1 (at ${SECONDS} s)"; }

say "the machine"
grep -m1 'model name' /proc/cpuinfo || true
nproc
command -v nvidia-smi >/dev/null && nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv
command -v vulkaninfo >/dev/null && vulkaninfo --summary 2>/dev/null | grep -E 'deviceName|driverName|apiVersion'

say "build (release, --features gpu)"
cargo build --release --locked -p cmflow-cli --features gpu
bin=target/release/cmflow

say "GPU tests (outputs, losses and gradients against the CPU; train on the GPU, score on the CPU)"
cargo test --locked -p cmflow-nn -p cmflow-cli --features "$features" --test gpu -- --nocapture 2>&1 |
    tee "$out/gpu-tests.log"

for size in small paper; do
    say "bench --device gpu --size $size (and the CPU in the same run, as the baseline)"
    "$bin" bench --device gpu --size "$size" --json | tee "$out/bench-gpu-$size.json"
    "$bin" bench --device cpu --size "$size" --json | tee "$out/bench-cpu-$size.json"
done

say "100 training steps of the paper network at B = 16 (N = 256) on the GPU"
t0=$SECONDS
"$bin" bench --device gpu --size paper --batch 16 --iters 100 --warmup 3 --factorised-only --json |
    tee "$out/train-100-steps.json"
echo "wall time of 103 steps and 412 inferences: $((SECONDS - t0)) s"

say "done"
