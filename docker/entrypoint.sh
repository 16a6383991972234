#!/usr/bin/env bash
# Entrypoint of the XT28 image: source ROS 2 and the colcon workspace, run the command, and on
# SIGTERM/SIGINT (docker stop, compose down, Ctrl-C) pass SIGINT to the command's whole process
# group.  `ros2 run` starts the node as its child and does not forward signals itself, so without
# this a stopped container would SIGKILL the node and leave the recorder's file unfinished.
#
# XT28_SETUP: files to source, separated by ':' (default: the ROS install and the workspace).
set -o pipefail

setup="${XT28_SETUP:-/opt/ros/${ROS_DISTRO:-jazzy}/setup.bash:${XT28_WS:-/opt/xt28/ros2_ws}/install/setup.bash}"
IFS=':' read -r -a files <<< "$setup"
for f in "${files[@]}"; do
  # shellcheck disable=SC1090
  if [ -f "$f" ]; then source "$f"; fi
done

if [ "$#" -eq 0 ]; then
  set -- bash
fi

set -m  # job control: the command runs in its own process group
"$@" &
child=$!
trap 'kill -INT -- "-$child" 2>/dev/null' INT TERM
wait "$child"
status=$?
while kill -0 "$child" 2>/dev/null; do  # a trapped signal ends `wait` early: wait for the real exit
  wait "$child"
  status=$?
done
exit "$status"
