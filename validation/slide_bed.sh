#!/usr/bin/env bash
# The slide bed study (docs/slide-bed.md): the seed scatter of the quick slide test's onset and
# its CPU per bed against the chute's width, length (with the gated length) and bed depth.
#
#   validation/slide_bed.sh [SPEC [SURFACE [SEEDS [GEOMETRY ...]]]]
#
#   SPEC      default fixtures/calibrated/dry_sand.toml (at its calibrated friction)
#   SURFACE   default steel
#   SEEDS     default 10: seeds 1..SEEDS of every geometry (0: run nothing, print the table)
#   GEOMETRY  label:length:width:gated_length:depth, in mean particle diameters (a field left
#             empty is the preset's); default the preset and the six one-key changes below
#
# One simulation at a time (the study measures CPU per bed; two at once on two cores share
# caches and memory bandwidth). Seed 1 of every geometry first, then seed 2, ...: a study
# stopped early has the same seeds in every row. Each run's JSON is kept in
# out/slide_bed/NAME/LABEL/seedN.json and a rerun skips the runs already there, so the same
# command resumes, and with the runs all there only prints the table (the docs' figures). The
# table has every bed run so far for SPEC on SURFACE, with all its seeds.
set -euo pipefail
cd "$(dirname "$0")/.."
spec=${1:-fixtures/calibrated/dry_sand.toml}
surface=${2:-steel}
seeds=${3:-10}
shift $(($# < 3 ? $# : 3))
geometries=("$@")
[ ${#geometries[@]} -gt 0 ] || geometries=(
    "preset::::"
    "width-x0.6::6::"
    "width-x1.6::16::"
    "length-x0.6:18::7.2:"
    "length-x1.6:48::19.2:"
    "depth-1.5d::::1.5"
    "depth-4d::::4"
)
name=$(basename "$spec" .toml)_$surface
root="out/slide_bed/$name"
mkdir -p "$root"
cargo build --release --quiet
# The mean particle diameter, m: the unit of chute_size and of the geometries above.
d=$(python3 - "$spec" <<'PY'
import sys, tomllib
p = tomllib.load(open(sys.argv[1], "rb"))["particle"]
print(2 * p["radius"] if "radius" in p else p["radius_min"] + p["radius_max"])
PY
)
sets() { # label:length:width:gated_length:depth -> --set flags (metres)
    IFS=: read -r _ l w g h <<<"$1"
    local out=()
    for kv in "length=$l" "width=$w" "gated_length=$g" "depth=$h"; do
        [ -n "${kv#*=}" ] || continue
        out+=(--set "rig.slide.${kv%%=*}=$(python3 -c "print(round(${kv#*=} * $d, 9))")")
    done
    echo "${out[@]}"
}
for seed in $(seq 1 "$seeds"); do
    for geo in "${geometries[@]}"; do
        label=${geo%%:*}
        dir="$root/$label"
        mkdir -p "$dir"
        json="$dir/seed$seed.json"
        [ -s "$json" ] && continue
        # shellcheck disable=SC2046
        args=(run slide --material "$spec" --surface "$surface" --seed "$seed" --json
            --out "$dir/plots_seed$seed" $(sets "$geo"))
        echo "demcal ${args[*]}" >&2
        ./target/release/demcal "${args[@]}" > "$json.tmp" && mv "$json.tmp" "$json"
    done
done
python3 - "$root" "$d" "${geometries[@]}" <<'PY'
import json, math, statistics, sys
from pathlib import Path
root, d, geos = Path(sys.argv[1]), float(sys.argv[2]), sys.argv[3:]
SE = 0.25  # deg: the standard error the calibration asks of a slide point
# Every bed run so far, the listed geometries first, in their order.
labels = [g.split(":")[0] for g in geos]
labels += sorted(p.name for p in root.iterdir() if p.is_dir() and p.name not in labels)
beds = {}
for label in labels:
    runs = {int(p.stem[4:]): json.loads(p.read_text()) for p in (root / label).glob("seed*.json")}
    if len(runs) >= 2:
        beds[label] = runs
# CPU per bed: the median over the seeds every bed of the table ran. The beds of a seed ran one
# after the other, so each bed's median is taken under the same load (the machine's other jobs
# inflate a run's CPU up to 4x: docs/slide-bed.md).
rounds = sorted(set.intersection(*(set(r) for r in beds.values())))
stats = {}
for label, runs in beds.items():
    angles = [r["value"] for r in runs.values()]
    cpu = statistics.median(runs[s]["cost"]["cpu_s"] for s in rounds)
    stats[label] = (len(runs), statistics.stdev(angles), cpu)
base = stats.get("preset")
print(f"{root.name}: mean diameter {d * 1000:g} mm. SD +- its standard error SD / sqrt(2 (n - 1)).")
print(f"CPU per bed: the median over seeds {rounds[0]}-{rounds[-1]} (every bed ran them, one after")
print("the other). Cost: CPU per bed x (SD / 0.25)^2, the CPU of a point at a 0.25 deg standard")
print("error; vs preset: its ratio, with a 95 % interval from var(ln SD^2) = 2 / (n - 1) per bed.")
print()
print("| bed | length x width x gated x depth (d) | seeds | grains | mean onset (deg) | SD (deg) "
      "| CPU per bed (s) | cost for 0.25 deg SE (CPU s) | vs preset (95 %) | internal failures |")
print("|---|---|---|---|---|---|---|---|---|---|")
for label, runs in beds.items():
    n, sd, cpu = stats[label]
    sd_se = sd / math.sqrt(2 * (n - 1))
    cost = cpu * (sd / SE) ** 2
    c = next(iter(runs.values()))["extra"]["chute"]
    dims = " x ".join(f"{c[k] / d:g}" for k in ("length", "width", "gated_length", "depth"))
    rel = "-"
    if base:
        n0, sd0, cpu0 = base
        r = cost / (cpu0 * (sd0 / SE) ** 2)
        k = math.exp(1.96 * math.sqrt(2 / (n - 1) + 2 / (n0 - 1)))
        rel = "1" if label == "preset" else f"{r:.2f} ({r / k:.2f}-{r * k:.2f})"
    internal = sum(r["extra"]["failure_mode"] == "internal" for r in runs.values())
    grains = statistics.mean(r["particles"] for r in runs.values())
    mean = statistics.mean(r["value"] for r in runs.values())
    print(f"| {label} | {dims} | {n} | {grains:.0f} | {mean:.2f} | {sd:.2f} +- {sd_se:.2f} | "
          f"{cpu:.1f} | {cost:.0f} | {rel} | {internal}/{n} |")
PY
