#!/usr/bin/env python3
"""Onset angle of the tilted bed from the LIGGGHTS tilt dump (frames every 0.1 s = 0.1 deg).

Displacement along the slope (+x) of each grain relative to the first frame (tilt = 0, after the end
walls were removed and the bed relaxed 0.5 s). Measures per frame:
  mean_all   : mean x-displacement of all grains     (the PRIMARY onset criterion)
  median_all : median x-displacement of all grains
  top_mean   : mean x-displacement of the top quartile of grains by initial height
onset angle = first tilt angle at which the measure exceeds 0.5 d = 2.5 mm.
Usage: post_tilt.py DUMP RATE_DEG_PER_FRAME [--json]
"""
import json, sys

D = 0.005
THR = 0.5 * D


def frames(path):
    with open(path) as f:
        lines = f.read().splitlines()
    i = 0
    while i < len(lines):
        if lines[i].startswith("ITEM: NUMBER OF ATOMS"):
            n = int(lines[i + 1])
        if lines[i].startswith("ITEM: ATOMS"):
            cols = lines[i].split()[2:]
            fr = {}
            for l in lines[i + 1:i + 1 + n]:
                v = dict(zip(cols, map(float, l.split())))
                fr[int(v["id"])] = (v["x"], v["z"])
            yield fr
            i += n
        i += 1


def median(a):
    a = sorted(a)
    n = len(a)
    return a[n // 2] if n % 2 else 0.5 * (a[n // 2 - 1] + a[n // 2])


def analyse(path, dth):
    fs = list(frames(path))
    f0 = fs[0]
    zs = sorted(z for _, z in f0.values())
    zq = zs[int(0.75 * len(zs))]
    top = [i for i, (_, z) in f0.items() if z >= zq]
    series = []
    for k, fr in enumerate(fs):
        ids = [i for i in f0 if i in fr]
        dx = [fr[i][0] - f0[i][0] for i in ids]
        series.append((k * dth, sum(dx) / len(dx), median(dx),
                       sum(fr[i][0] - f0[i][0] for i in top if i in fr) / len(top)))
    res = {"n_grains": len(f0), "max_tilt_deg": series[-1][0]}
    for j, name in ((1, "mean_all"), (2, "median_all"), (3, "top_mean")):
        on = next((s[0] for s in series if s[j] > THR), None)
        res["onset_deg_" + name] = on
    # displacement at a few angles, to show creep before onset
    res["mean_disp_d_at"] = {"%g" % a: round(s[1] / D, 4) for s in series for a in (5, 10, 15, 20)
                             if abs(s[0] - a) < 1e-6}
    return res


if __name__ == "__main__":
    r = analyse(sys.argv[1], float(sys.argv[2]))
    print(json.dumps(r) if "--json" in sys.argv else r)
