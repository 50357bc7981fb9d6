#!/usr/bin/env bash
# Measures what Slurm costs a calibration on this machine, per simulation: the dry run of the
# glass beads (closed-form stand-ins, so every second is dispatch) on --executor local and on
# --executor slurm, with the cluster's and the tasks' CPU read from /proc/stat (user + system
# time at nice 0; run it with nothing else at nice 0, other work at nice 19 is not counted).
#
#   SLURM_CONF=... ci/slurm/dispatch.sh [RUNS]     # default 3 runs of each
set -euo pipefail
cd "$(dirname "$0")/../.."
runs="${1:-3}"
cargo build --release --quiet
bin=./target/release/demcal
spec=fixtures/materials/glass_beads.toml
# Non-nice CPU ticks of the whole machine (user + system + irq + softirq).
ticks() { awk '/^cpu /{print $2 + $4 + $7 + $8}' /proc/stat; }
hz=$(getconf CLK_TCK)
for executor in local slurm; do
    for i in $(seq "$runs"); do
        out=$(mktemp -d)
        t0=$(ticks); s0=$(date +%s.%N)
        "$bin" calibrate "$spec" --dry-run --quiet --json --executor "$executor" --out "$out" > "$out/summary.json"
        s1=$(date +%s.%N); t1=$(ticks)
        sims=$(python3 -c "import json;print(json.load(open('$out/summary.json'))['evaluations'])")
        batches=$( (ls "$out/slurm" 2>/dev/null || true) | wc -l)
        echo "$executor $sims $batches $(echo "$s1 - $s0" | bc) $(echo "($t1 - $t0) / $hz" | bc -l)"
        rm -rf "$out"
    done
done | python3 -c '
import sys, statistics as st
rows = [l.split() for l in sys.stdin]
by = {}
for ex, sims, batches, wall, cpu in rows:
    by.setdefault(ex, []).append((int(sims), int(batches), float(wall), float(cpu)))
med = lambda ex, k: st.median(r[k] for r in by[ex])
sims = by["slurm"][0][0]
batches = by["slurm"][0][1]
wall = (med("slurm", 2) - med("local", 2)) / sims
cpu = (med("slurm", 3) - med("local", 3)) / sims
n = len(by["slurm"])
print(f"{sims} simulations in {batches} arrays, medians of {n} runs each")
print(f"dispatch wall time per simulation: {wall * 1000:.0f} ms (arrays of one task: a calibration point at a time)")
print(f"dispatch CPU per simulation (driver, sbatch, squeue, slurmctld, slurmd, task start): {cpu * 1000:.0f} ms")
for name, slide_cpu in [("the cheapest quick slide shipped (wheat on steel, 6.8 s)", 6.8), ("a typical quick slide (dry sand, 37.6 s)", 37.6)]:
    print(f"  = {100 * cpu / slide_cpu:.2f} % of {name}")
'
