#!/usr/bin/env bash
# The main job from a fresh clone: the pipeline on the embedded MuJoCo simulation (sim, three
# cameras, detector, estimator, IK), printing a status line each second. Ctrl-C stops it.
# Extra arguments go to the pipeline, e.g. `dev/demo.sh --closed-loop --duration 30`.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$((101 + $$ % 100))}
# shellcheck source=dev/bootstrap.sh
source dev/bootstrap.sh
exec pipeline "$@" --ros-args --params-file config/pipeline.yaml
