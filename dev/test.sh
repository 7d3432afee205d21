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
    echo "-- $2: $((SECONDS - t0)) s"
}
step python benchmarks/bench_detector_speed.py --width 640 --height 480 --frames 20
step python benchmarks/bench_detector_accuracy.py --poses 4 --width 640 --height 480 --check
step python benchmarks/bench_accuracy.py --poses 6 --width 640 --height 480
step python benchmarks/bench_webcam.py --sizes 320x240 --poses 3
step python benchmarks/bench_executor.py --wakes 100
step python benchmarks/bench_latency.py --frames 20 --width 320 --height 240 --render-sets 5 \
    --foxglove
step python benchmarks/bench_throughput.py --duration 2 --width 320 --height 240 --render-sets 4 \
    --platforms 1 2
step python benchmarks/bench_demo.py --width 160 --height 120 --duration 8 --warmup 2 --renders 4
step python benchmarks/profile_callbacks.py --width 320 --height 240 --frames 10 --top 0
step python benchmarks/bench_viewer.py --frames 20 --block 10 --width 320 --height 240
step python benchmarks/bench_faults.py --fault-s 1 --sizes 320x240,640x480 --frames 10 \
    --soak-s 60 --width 320 --height 240
step python benchmarks/bench_sync.py --width 320 --height 240 --duration 3 --readout-ms 25 --check
echo "== tests"
python -m pytest -q --durations=10 test "$@"
