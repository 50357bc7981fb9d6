#!/bin/sh
# The validation table: demcal's side of the LIGGGHTS scenes next to the committed reference
# (validation/liggghts/results.json), with the CPU seconds of both codes.
#   validation/run.sh                  binary, heap and drum scenes (minutes a heap or drum)
#   validation/run.sh binary           only the named scenes (binary, heap, drum; others list the reference)
#   LIGGGHTS=1 validation/run.sh       first rerun LIGGGHTS itself (apt-get install liggghts;
#                                      about 25 min CPU), then the table
set -e
cd "$(dirname "$0")/.."
scenes=$(echo "${*:-binary heap drum}" | tr ' ' ',')
if [ -n "$LIGGGHTS" ]; then
    validation/liggghts/run_all.sh
fi
cargo run --release --quiet -- validate --scenes "$scenes"
