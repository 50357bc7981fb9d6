#!/usr/bin/env bash
# Stops the processes ci/slurm/start.sh DIR started (by the ids it wrote), and nothing else.
set -uo pipefail
dir="${1:-/tmp/demcal-slurm}"
[ -f "$dir/pids" ] || exit 0
pids="$(cat "$dir/pids")"
kill $pids 2>/dev/null
for _ in $(seq 50); do
    alive=0
    for p in $pids; do kill -0 "$p" 2>/dev/null && alive=1; done
    [ $alive -eq 0 ] && break
    sleep 0.1
done
for p in $pids; do kill -9 "$p" 2>/dev/null; done
rm -f "$dir/pids"
