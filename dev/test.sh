#!/usr/bin/env bash
# The whole test suite from a fresh clone: venv + pinned packages, lint, unit and integration
# tests, and every benchmark at a small size. DDS stays on loopback in a domain of its own.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$((101 + $$ % 100))}
# shellcheck source=dev/bootstrap.sh
source dev/bootstrap.sh
echo "== flake8"
python -m flake8 stewart_vision test benchmarks setup.py
echo "== benchmarks (small size)"
# Each step says how long it took (the whole suite is kept to about 15 minutes).
step() {
    local t0=$SECONDS
    "$@"
    echo "-- $3: $((SECONDS - t0)) s"
}
# --no-results: these small runs must not overwrite benchmarks/results/ (the full-size runs
# docs/performance.md is generated from).
step python -m benchmarks.bench_detector_speed --no-results --width 640 --height 480 --frames 20
step python -m benchmarks.bench_detector_accuracy --no-results --poses 4 --width 640 \
    --height 480 --check
step python -m benchmarks.bench_accuracy --no-results --poses 6 --width 640 --height 480
step python -m benchmarks.bench_webcam --no-results --sizes 320x240 --poses 3
step python -m benchmarks.bench_executor --no-results --wakes 100
step python -m benchmarks.bench_latency --no-results --frames 20 --width 320 --height 240 \
    --render-sets 5 --foxglove
step python -m benchmarks.bench_throughput --no-results --duration 2 --width 320 --height 240 \
    --render-sets 4 --platforms 1 2 --processes 2
step python -m benchmarks.bench_demo --no-results --width 160 --height 120 --duration 8 \
    --warmup 2 --renders 4
step python -m benchmarks.profile_callbacks --no-results --width 320 --height 240 --frames 10 \
    --top 0
step python -m benchmarks.bench_viewer --no-results --frames 20 --block 10 --width 320 \
    --height 240
step python -m benchmarks.bench_faults --no-results --fault-s 1 --sizes 320x240,640x480 \
    --frames 10 --soak-s 20 --width 320 --height 240
step python -m benchmarks.bench_sync --no-results --width 320 --height 240 --duration 4 \
    --readout-ms 25 --check
step python -m benchmarks.bench_bandwidth --no-results --sizes 320x240 --cells 10@1 30@6/0.225 \
    --duration 2
echo "== tests"
python -m pytest -q --durations=10 test "$@"
