#!/usr/bin/env python3
"""Driver: run LIGGGHTS scenes serially (one process at a time, 1 MPI rank), post-process, write results.json.

usage: run_all.py [SCENE_OR_RUN ...]   (no argument = everything; 'collect' = only merge + table)
       run_all.py post RUN ...         (re-analyse runs whose log, time and dump files are in out/)
Each run writes out/res_<run>.json; results.json keeps its earlier entries and takes every present
fragment in their place, in RUNS order (a fresh checkout has no out/: nothing is lost).
"""
import json, os, re, subprocess, sys

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "out")
sys.path.insert(0, HERE)

import fit_heap, post_tilt, post_packing  # noqa: E402

SEEDS = [67867967, 86028121, 49979687, 15485863, 32452843]

RUNS = []  # (run name, scene, deck, vars, kind)
for e in (0.1, 0.5, 0.9):
    RUNS.append(("binary_e%g" % e, "binary", "in.binary", {"e": e}, "binary"))
for mu, mur in ((0.5, 0.0), (0.5, 0.1), (0.5, 0.3), (0.3, 0.1), (0.8, 0.1)):
    RUNS.append(("heap_mu%g_mur%g" % (mu, mur), "heap", "in.heap", {"mu": mu, "mur": mur, "seed": SEEDS[0]}, "heap"))
for seed in SEEDS[1:3]:  # seed repeats of the reference heap
    RUNS.append(("heap_mu0.5_mur0.1_s%d" % seed, "heap_seeds", "in.heap", {"mu": 0.5, "mur": 0.1, "seed": seed}, "heap"))
RUNS.append(("heap_mu0.5_mur0.3_t10", "heap_long", "in.heap", {"mu": 0.5, "mur": 0.3, "seed": SEEDS[0], "tend": 10.0}, "heap"))
for muw, mur in ((0.4, 0.1), (0.4, 1.0), (0.25, 1.0)):
    RUNS.append(("tilt_muw%g_mur%g" % (muw, mur), "tilt", "in.tilt",
                 {"mu": 0.8, "muw": muw, "mur": mur, "seed": SEEDS[0]}, "tilt"))
for mu in (0.0, 0.5):
    RUNS.append(("packing_mu%g" % mu, "packing", "in.packing", {"mu": mu, "seed": SEEDS[0]}, "packing"))
RUNS.append(("tilt_muw0.4_mur1_epsd2", "tilt_epsd2", "in.tilt",
             {"mu": 0.8, "muw": 0.4, "mur": 1.0, "seed": SEEDS[0], "rmodel": "epsd2"}, "tilt"))
RUNS.append(("binary_e0.1_dt1e-5", "binary_dt", "in.binary", {"e": 0.1, "dt": 1e-5}, "binary"))
RUNS.append(("drum_mu0.5_mur0.1", "drum", "in.drum", {"seed": SEEDS[0]}, "drum"))
# Probes of the heap gap (#11): 10x stiffer grains (dt scaled by 1/sqrt(10)), and the heap with
# the elastic-plastic rolling spring instead of cdt (whose unclamped torque makes beds creep).
RUNS.append(("heap_mu0.5_mur0_E5e7", "heap_stiff", "in.heap",
             {"mu": 0.5, "mur": 0.0, "seed": SEEDS[0], "E": 5e7, "dt": 1.5e-5}, "heap"))
for mu, mur in ((0.5, 0.1), (0.5, 0.3), (0.3, 0.1), (0.8, 0.1)):
    RUNS.append(("heap_mu%g_mur%g_epsd2" % (mu, mur), "heap_epsd2", "in.heap",
                 {"mu": mu, "mur": mur, "seed": SEEDS[0], "rmodel": "epsd2"}, "heap"))
# Seed repeats of the free-rolling heap: its flank fit scatters 3.4 deg between sectors, so one
# seed says little about the +3.9 deg gap.
for seed in SEEDS[1:3]:
    RUNS.append(("heap_mu0.5_mur0_s%d" % seed, "heap_seeds", "in.heap", {"mu": 0.5, "mur": 0.0, "seed": seed}, "heap"))
# Seed repeats of the rows at the edge of their band (packing at mu 0.5, the locked spring bed)
# and of the drum, whose band is LIGGGHTS' own snapshot scatter.
for seed in SEEDS[1:3]:
    RUNS.append(("packing_mu0.5_s%d" % seed, "packing_seeds", "in.packing", {"mu": 0.5, "seed": seed}, "packing"))
    RUNS.append(("tilt_muw0.4_mur1_epsd2_s%d" % seed, "tilt_epsd2_seeds", "in.tilt",
                 {"mu": 0.8, "muw": 0.4, "mur": 1.0, "seed": seed, "rmodel": "epsd2"}, "tilt"))
RUNS.append(("drum_mu0.5_mur0.1_s%d" % SEEDS[1], "drum_seeds", "in.drum", {"seed": SEEDS[1]}, "drum"))
# The drum with the elastic-plastic rolling spring: the cdt drum pairs LIGGGHTS' creeping cdt
# with demcal's clamped type A, which put the cdt heaps 4-7 deg apart.
RUNS.append(("drum_mu0.5_mur0.1_epsd2", "drum_epsd2", "in.drum",
             {"seed": SEEDS[0], "rmodel": "epsd2"}, "drum"))
# Its seed repeats: one seed a side put it 0.1 deg past LIGGGHTS' snapshot scatter, four inside.
# (SEEDS[4] is the decks' particledistribution seed, which LIGGGHTS refuses as an insertion seed.)
for seed in SEEDS[1:4]:
    RUNS.append(("drum_mu0.5_mur0.1_epsd2_s%d" % seed, "drum_epsd2_seeds", "in.drum",
                 {"seed": seed, "rmodel": "epsd2"}, "drum"))
# Probe of the packing gap (#11): LIGGGHTS' soft grains overlap under the bed's weight, which
# adds solid fraction (the packing follows the contacts' compliance, in demcal too); stiffer
# grains, the step scaled by 1/sqrt(E).
for mu in (0.0, 0.5):
    for E, dt in (("5e7", 1.5e-5), ("5e8", 5e-6)):
        RUNS.append(("packing_mu%g_E%s" % (mu, E), "packing_stiff", "in.packing",
                     {"mu": mu, "seed": SEEDS[0], "E": float(E), "dt": dt}, "packing"))


def run_liggghts(name, deck, vars_):
    args = ["/usr/bin/time", "-f", "%U %S %e", "-o", os.path.join(OUT, "time." + name),
            "liggghts", "-in", deck, "-log", os.path.join(OUT, "log." + name), "-var", "tag", name]
    for k, v in vars_.items():
        args += ["-var", k, str(v)]
    with open(os.path.join(OUT, "screen." + name), "w") as scr:
        subprocess.run(args, cwd=HERE, stdout=scr, stderr=subprocess.STDOUT, check=True)


def timing(name):
    u, s, w = open(os.path.join(OUT, "time." + name)).read().split()[-3:]
    log = open(os.path.join(OUT, "log." + name)).read()
    simt = float(re.findall(r"^SIMTIME (\S+)", log, re.M)[-1])
    loop = sum(float(x) for x in re.findall(r"^Loop time of (\S+)", log, re.M))
    return {"cpu_s": float(u) + float(s), "wall_s": float(w), "loop_time_s": loop, "sim_s": simt}


def do_run(run, simulate=True):
    name, scene, deck, vars_, kind = run
    res = {"run": name, "scene": scene, "deck": deck, "vars": vars_}
    if simulate:
        print("running", name, flush=True)
        run_liggghts(name, deck, vars_)
    res.update(timing(name))
    dump = os.path.join(OUT, "%s_%s.dump" % (kind, name))
    if kind == "binary":
        out = subprocess.run([sys.executable, "post_binary.py", dump], cwd=HERE, capture_output=True,
                             text=True, check=True).stdout
        res["rebound_ratio"] = json.loads(out)
        res["n_grains"] = 9
    elif kind == "heap":
        r = fit_heap.fit(fit_heap.read_dump(dump))
        res.update(r)
        res["n_grains"] = r["n_on_base"]
        res["n_poured"] = 5000
        res["final_ke_J"] = sum(0.5 * 2500 * 4 / 3 * 3.14159265 * p["radius"] ** 3 * (p["vx"] ** 2 + p["vy"] ** 2 + p["vz"] ** 2)
                                for p in fit_heap.read_dump(dump))
    elif kind == "tilt":
        res.update(post_tilt.analyse(dump, 0.1))
    elif kind == "packing":
        res.update(post_packing.analyse(dump))
    elif kind == "drum":
        out = subprocess.run([sys.executable, "post_drum.py", dump], cwd=HERE, capture_output=True,
                             text=True, check=True).stdout
        res.update(json.loads(out))
    json.dump(res, open(os.path.join(OUT, "res_%s.json" % name), "w"), indent=1)


def main_value(r):
    k = r["scene"]
    if k in ("binary", "binary_dt"):
        p, b = r["rebound_ratio"]["plate"], r["rebound_ratio"]["ball_ball"]
        return "e=%g plate %s | ball %s" % (r["vars"]["e"], " ".join("%.3f" % p[v] for v in ("0.5", "1", "2")),
                                            " ".join("%.3f" % b[v] for v in ("0.5", "1", "2")))
    if k.startswith("heap"):
        return "angle %.2f +- %.2f deg, H %.1f d, atan(H/R) %.2f" % (
            r["angle_deg"], r["angle_scatter_deg"], r["height_d"], r["atan_H_over_R_deg"])
    if k.startswith("tilt"):
        f = lambda x: "none" if x is None else "%.1f" % x
        return "onset mean %s / median %s / top %s deg" % (
            f(r["onset_deg_mean_all"]), f(r["onset_deg_median_all"]), f(r["onset_deg_top_mean"]))
    if k.startswith("packing"):
        return "phi %.4f (bed %.4f), surface %.4f m" % (r["solid_fraction"], r["bulk_fraction_whole_bed"],
                                                       r["surface_height_m"])
    if k.startswith("drum"):
        return "dynamic angle %.2f +- %.2f deg (%d snaps)" % (r["angle_deg"], r["angle_scatter_deg"],
                                                              r["n_snapshots"])
    return ""


def collect():
    path = os.path.join(HERE, "results.json")
    earlier = {r["run"]: r for r in json.load(open(path))["results"]} if os.path.exists(path) else {}
    results = []
    for run in RUNS:
        p = os.path.join(OUT, "res_%s.json" % run[0])
        if not os.path.exists(p):
            if run[0] in earlier:
                results.append(earlier[run[0]])
        else:
            r = json.load(open(p))
            if r["scene"].startswith("heap") and "final_ke_J" not in r:
                dump = os.path.join(OUT, "heap_%s.dump" % r["run"])
                r["final_ke_J"] = sum(0.5 * 2500 * 4 / 3 * 3.14159265 * q["radius"] ** 3 *
                                      (q["vx"] ** 2 + q["vy"] ** 2 + q["vz"] ** 2) for q in fit_heap.read_dump(dump))
                json.dump(r, open(p, "w"), indent=1)
            results.append(r)
    json.dump({"liggghts": "LIGGGHTS-PUBLIC 3.8.0 (Debian 3.8.0+repack1-9+b2), 1 MPI rank",
               "timestep_s": 5e-5, "timestep_fraction_of_rayleigh": 0.163, "results": results},
              open(path, "w"), indent=1)
    print("%-22s %6s %6s %8s  %s" % ("run", "N", "sim_s", "cpu_s", "result"))
    for r in results:
        print("%-22s %6d %6.2f %8.1f  %s" % (r["run"], r.get("n_grains", 0), r["sim_s"], r["cpu_s"], main_value(r)))


if __name__ == "__main__":
    os.makedirs(OUT, exist_ok=True)
    sel = sys.argv[1:]
    if sel[:1] == ["post"]:
        for run in RUNS:
            if run[0] in sel[1:]:
                do_run(run, simulate=False)
    elif sel != ["collect"]:
        for run in RUNS:
            if not sel or run[0] in sel or run[1] in sel:
                do_run(run)
    collect()
