#!/usr/bin/env bash
# The main job from a fresh clone: the pipeline on the embedded MuJoCo simulation (sim, three
# cameras, detector, estimator, IK), printing a status line each second. Ctrl-C stops it.
# Extra arguments go to the pipeline, e.g. `dev/demo.sh --closed-loop --duration 30`. The sim
# runs in lockstep with the cameras (config/pipeline.yaml): every frame is rendered, sim time
# runs as fast as the renders allow; `dev/demo.sh --ros-args -p lockstep:=false` ties sim time
# to wall time instead (a camera that renders too slowly then drops frames).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$((101 + $$ % 100))}
# shellcheck source=dev/bootstrap.sh
source dev/bootstrap.sh
# The shipped parameters first, so that the user's own --ros-args (-p, --params-file) win.
opts=() ros=() in_ros=0
for arg in "$@"; do
    if [[ $in_ros == 0 && $arg == --ros-args ]]; then
        in_ros=1
    elif [[ $in_ros == 1 ]]; then
        ros+=("$arg")
    else
        opts+=("$arg")
    fi
done
exec pipeline ${opts[@]+"${opts[@]}"} --ros-args --params-file config/pipeline.yaml \
    ${ros[@]+"${ros[@]}"}
