#!/usr/bin/env python3
"""Dynamic angle of repose in the rotating drum from the snapshot dump (plain python).

Per snapshot (projected on the x-z plane, drum axis y, R = 0.1 m):
  column tops: x bins 1 d = 0.005 m wide, top = max(z + r) of the grains in the bin;
  first line: Theil-Sen through the column tops with |x| < 0.05 m;
  chord: intersection of that line with the circle of radius R; keep columns whose x lies in the central 60 %
  of the chord's x-extent; refit (Theil-Sen), repeat once. angle = atan(|slope|).
Reported: mean over snapshots (t >= 4 s) and std over snapshots.
"""
import json, math, sys
from fit_heap import theil_sen

R = 0.1
D = 0.005


def snapshots(path):
    with open(path) as f:
        lines = f.read().splitlines()
    i = 0
    while i < len(lines):
        if lines[i].startswith("ITEM: TIMESTEP"):
            step = int(lines[i + 1])
        if lines[i].startswith("ITEM: NUMBER OF ATOMS"):
            n = int(lines[i + 1])
        if lines[i].startswith("ITEM: ATOMS"):
            cols = lines[i].split()[2:]
            yield step, [dict(zip(cols, map(float, l.split()))) for l in lines[i + 1:i + 1 + n]]
            i += n
        i += 1


def chord_x(a, b):
    # z = a + b x  with x^2 + z^2 = R^2
    A, B, C = 1 + b * b, 2 * a * b, a * a - R * R
    disc = math.sqrt(B * B - 4 * A * C)
    return (-B - disc) / (2 * A), (-B + disc) / (2 * A)


def fit(rows):
    tops = {}
    for p in rows:
        k = math.floor(p["x"] / D)
        tops[k] = max(tops.get(k, -1.0), p["z"] + p["radius"])
    cols = [((k + 0.5) * D, t) for k, t in sorted(tops.items())]
    sel = [(x, t) for x, t in cols if abs(x) < 0.05]
    for _ in range(3):
        xs, ys = [c[0] for c in sel], [c[1] for c in sel]
        b = theil_sen(xs, ys)
        a = sorted(y - b * x for x, y in zip(xs, ys))[len(xs) // 2]
        x0, x1 = chord_x(a, b)
        m, h = 0.5 * (x0 + x1), 0.3 * (x1 - x0)
        sel = [(x, t) for x, t in cols if m - h <= x <= m + h]
    return math.degrees(math.atan(abs(b))), a, (x0, x1)


if __name__ == "__main__":
    dt = 5e-5
    angles, info = [], []
    for step, rows in snapshots(sys.argv[1]):
        t = step * dt
        if t < 4.0 - 1e-9:
            continue
        ang, a, ch = fit(rows)
        angles.append(ang)
        info.append({"t": round(t, 3), "angle_deg": ang, "intercept_m": a, "chord_x_m": ch})
    m = sum(angles) / len(angles)
    sd = math.sqrt(sum((x - m) ** 2 for x in angles) / len(angles))
    print(json.dumps({"angle_deg": m, "angle_scatter_deg": sd, "n_snapshots": len(angles),
                      "n_grains": len(rows), "snapshots": info}))
