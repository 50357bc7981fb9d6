#!/bin/sh
# The validation table: demcal's side of the LIGGGHTS scenes next to the committed reference
# (validation/liggghts/results.json), with the CPU seconds of both codes.
#   validation/run.sh                  every scene (minutes a heap or drum)
#   validation/run.sh binary tilt      only the named scenes (binary, packing, heap, tilt, drum)
#   LIGGGHTS=1 validation/run.sh       first rerun LIGGGHTS itself (apt-get install liggghts;
#                                      about 25 min CPU), then the table
set -e
cd "$(dirname "$0")/.."
scenes=$(echo "${*:-binary packing heap tilt drum}" | tr ' ' ',')
if [ -n "$LIGGGHTS" ]; then
    validation/liggghts/run_all.sh
fi
cargo run --release --quiet -- validate --scenes "$scenes"
