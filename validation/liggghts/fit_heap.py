#!/usr/bin/env python3
"""Angle of repose of a heap on the fixed-base disc from a LIGGGHTS dump (plain python).

Method (same as demcal should use for the identical rig):
  * particles with z > -0.001 m and horizontal distance from the disc axis <= 0.080 m
  * heap height H = max(z + r) over those particles (z measured from the disc surface z = 0)
  * 8 azimuthal sectors of 45 deg; in each, radial bins 1 d = 0.005 m wide from the axis;
    bin top = max(z + r) of the particles whose centre lies in the bin
  * bins whose top lies in [0.2 H, 0.8 H] -> Theil-Sen line (median of pairwise slopes) top vs bin centre
  * sector angle = atan(-slope); angle = mean over sectors, scatter = std (population) over sectors
  * also atan(H / R_base), R_base = 0.075 m
Usage: fit_heap.py DUMP [--json]
"""
import json, math, sys

D = 0.005
RBASE = 0.075
NSECT = 8


def read_dump(path):
    with open(path) as f:
        lines = f.read().splitlines()
    i = next(k for k, l in enumerate(lines) if l.startswith("ITEM: ATOMS"))
    cols = lines[i].split()[2:]
    rows = [dict(zip(cols, map(float, l.split()))) for l in lines[i + 1:] if l.strip()]
    return rows


def theil_sen(xs, ys):
    s = sorted((ys[j] - ys[i]) / (xs[j] - xs[i])
               for i in range(len(xs)) for j in range(i + 1, len(xs)) if xs[j] != xs[i])
    n = len(s)
    return s[n // 2] if n % 2 else 0.5 * (s[n // 2 - 1] + s[n // 2])


def fit(rows):
    pts = []
    for p in rows:
        x, y, z, r = p["x"], p["y"], p["z"], p["radius"]
        rho = math.hypot(x, y)
        if z > -0.001 and rho <= 0.080:
            pts.append((rho, math.atan2(y, x), z + r))
    H = max(t for _, _, t in pts)
    angles = []
    for s in range(NSECT):
        lo = -math.pi + s * 2 * math.pi / NSECT
        hi = lo + 2 * math.pi / NSECT
        tops = {}
        for rho, phi, top in pts:
            if lo <= phi < hi:
                b = int(rho / D)
                tops[b] = max(tops.get(b, -1.0), top)
        xs, ys = [], []
        for b, t in sorted(tops.items()):
            if 0.2 * H <= t <= 0.8 * H:
                xs.append((b + 0.5) * D)
                ys.append(t)
        if len(xs) >= 3:
            angles.append(math.degrees(math.atan(-theil_sen(xs, ys))))
    m = sum(angles) / len(angles)
    sd = math.sqrt(sum((a - m) ** 2 for a in angles) / len(angles))
    return {
        "angle_deg": m,
        "angle_scatter_deg": sd,
        "sector_angles_deg": angles,
        "height_m": H,
        "height_d": H / D,
        "atan_H_over_R_deg": math.degrees(math.atan(H / RBASE)),
        "n_on_base": len(pts),
    }


if __name__ == "__main__":
    res = fit(read_dump(sys.argv[1]))
    if "--json" in sys.argv:
        print(json.dumps(res))
    else:
        print("angle %.2f +- %.2f deg  H = %.4f m (%.1f d)  atan(H/R) = %.2f deg  N = %d" % (
            res["angle_deg"], res["angle_scatter_deg"], res["height_m"], res["height_d"],
            res["atan_H_over_R_deg"], res["n_on_base"]))
