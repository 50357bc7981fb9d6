#!/bin/sh
# Run every LIGGGHTS validation scene serially (or only the named scenes/runs) and write results.json.
#   ./run_all.sh                 all scenes (about 25-30 min CPU on one core)
#   ./run_all.sh heap tilt       only these scenes;  ./run_all.sh collect  only merge + print table
set -e
cd "$(dirname "$0")"
python3 make_meshes.py
exec python3 run_all.py "$@"
