#!/usr/bin/env python3
"""Solid fraction of the settled packing (plain python).

Box footprint x,y in [-0.0375, 0.0375], floor z = 0.
Surface height h_s = mean over a 5 x 5 grid of columns (each 3 d x 3 d) of the highest z + r in the column.
Sampling region: x,y in [-0.0275, 0.0275] (2 d from each wall), z in [0.010, h_s - 0.015] (2 d above the floor,
3 d below the surface). Solid fraction = sphere volume inside the region (spheres cut by the region boundary
integrated numerically: 48 z-slices x 48 x-strips, midpoint rule) / region volume.
Also the contacts: overlapping pairs per grain and their mean overlap / radius (the grains' compliance).
"""
import json, math, sys
import fit_heap

D = 0.005
L = 0.0375


def clipped_volume(x, y, z, r, box):
    (x0, x1), (y0, y1), (z0, z1) = box
    if x - r >= x0 and x + r <= x1 and y - r >= y0 and y + r <= y1 and z - r >= z0 and z + r <= z1:
        return 4.0 / 3.0 * math.pi * r ** 3
    if x + r <= x0 or x - r >= x1 or y + r <= y0 or y - r >= y1 or z + r <= z0 or z - r >= z1:
        return 0.0
    n = 48
    vol = 0.0
    za, zb = max(z - r, z0), min(z + r, z1)
    hz = (zb - za) / n
    for i in range(n):
        zz = za + (i + 0.5) * hz
        rc2 = r * r - (zz - z) ** 2
        if rc2 <= 0:
            continue
        rc = math.sqrt(rc2)
        xa, xb = max(x - rc, x0), min(x + rc, x1)
        if xb <= xa:
            continue
        hx = (xb - xa) / n
        area = 0.0
        for j in range(n):
            xx = xa + (j + 0.5) * hx
            c2 = rc2 - (xx - x) ** 2
            if c2 <= 0:
                continue
            c = math.sqrt(c2)
            area += max(0.0, min(y + c, y1) - max(y - c, y0)) * hx
        vol += area * hz
    return vol


def overlaps(rows):
    """Overlapping pairs per grain (each pair at both its grains) and their mean overlap as a share
    of the pair's mean radius: the bed's compliance (demcal's `beds::overlaps` reads its own bed alike)."""
    cell = 2 * max(p["radius"] for p in rows)
    key = lambda p: tuple(int(math.floor(p[k] / cell)) for k in ("x", "y", "z"))
    grid = {}
    for i, p in enumerate(rows):
        grid.setdefault(key(p), []).append(i)
    pairs, total = 0, 0.0
    for i, a in enumerate(rows):
        kx, ky, kz = key(a)
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for dz in (-1, 0, 1):
                    for j in grid.get((kx + dx, ky + dy, kz + dz), ()):
                        if j <= i:
                            continue
                        b = rows[j]
                        o = a["radius"] + b["radius"] - math.dist((a["x"], a["y"], a["z"]), (b["x"], b["y"], b["z"]))
                        if o > 0:
                            pairs += 1
                            total += o / (0.5 * (a["radius"] + b["radius"]))
    return 2.0 * pairs / max(1, len(rows)), total / pairs if pairs else 0.0


def analyse(path):
    rows = fit_heap.read_dump(path)
    ncol = 5
    w = 2 * L / ncol
    tops = {}
    for p in rows:
        i = min(ncol - 1, max(0, int((p["x"] + L) / w)))
        j = min(ncol - 1, max(0, int((p["y"] + L) / w)))
        tops[(i, j)] = max(tops.get((i, j), 0.0), p["z"] + p["radius"])
    hs = sum(tops.values()) / len(tops)
    box = ((-L + 2 * D, L - 2 * D), (-L + 2 * D, L - 2 * D), (2 * D, hs - 3 * D))
    vreg = (box[0][1] - box[0][0]) * (box[1][1] - box[1][0]) * (box[2][1] - box[2][0])
    vs = sum(clipped_volume(p["x"], p["y"], p["z"], p["radius"], box) for p in rows)
    ke = sum(0.5 * (4 / 3 * math.pi * p["radius"] ** 3 * 2500) * (p["vx"] ** 2 + p["vy"] ** 2 + p["vz"] ** 2) for p in rows)
    # bulk fraction of the whole bed (all grains / footprint x h_s) for reference
    vall = sum(4 / 3 * math.pi * p["radius"] ** 3 for p in rows)
    z, ov = overlaps(rows)
    return {"solid_fraction": vs / vreg, "contacts_per_grain": z, "mean_overlap_r": ov, "surface_height_m": hs, "region_z_m": [box[2][0], box[2][1]],
            "bulk_fraction_whole_bed": vall / ((2 * L) ** 2 * hs), "n_grains": len(rows), "final_ke_J": ke}


if __name__ == "__main__":
    print(json.dumps(analyse(sys.argv[1])))
