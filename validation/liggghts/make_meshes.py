#!/usr/bin/env python3
"""Write the ASCII STL meshes used by the LIGGGHTS decks (plain python, no numpy).

meshes/heap_disc.stl  disc radius 0.075 m at z = 0 (triangle fan, N segments)
meshes/heap_rim.stl   vertical cylindrical band r = 0.075 m, z = 0 .. 0.005 m
meshes/drum.stl       drum shell: cylinder axis y, radius 0.1 m, y = -0.025 .. 0.025 m
N = 128 segments (polygon vertices on the nominal circle).
"""
import math, os

N = 128
HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "meshes")


def normal(a, b, c):
    u = [b[i] - a[i] for i in range(3)]
    v = [c[i] - a[i] for i in range(3)]
    n = [u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0]]
    l = math.sqrt(sum(x * x for x in n)) or 1.0
    return [x / l for x in n]


def write(name, tris):
    os.makedirs(OUT, exist_ok=True)
    with open(os.path.join(OUT, name), "w") as f:
        f.write("solid %s\n" % name)
        for a, b, c in tris:
            n = normal(a, b, c)
            f.write(" facet normal %g %g %g\n  outer loop\n" % tuple(n))
            for p in (a, b, c):
                f.write("   vertex %.9g %.9g %.9g\n" % tuple(p))
            f.write("  endloop\n endfacet\n")
        f.write("endsolid %s\n" % name)


def ring(r, k, z=None, y=None):
    t = 2 * math.pi * k / N
    if y is None:
        return [r * math.cos(t), r * math.sin(t), z]
    return [r * math.cos(t), y, r * math.sin(t)]


def disc(r, z):
    c = [0.0, 0.0, z]
    return [(c, ring(r, k, z=z), ring(r, k + 1, z=z)) for k in range(N)]


def band_z(r, z0, z1):
    tris = []
    for k in range(N):
        a, b = ring(r, k, z=z0), ring(r, k + 1, z=z0)
        c, d = ring(r, k + 1, z=z1), ring(r, k, z=z1)
        tris += [(a, b, c), (a, c, d)]
    return tris


def band_y(r, y0, y1):
    tris = []
    for k in range(N):
        a, b = ring(r, k, y=y0), ring(r, k + 1, y=y0)
        c, d = ring(r, k + 1, y=y1), ring(r, k, y=y1)
        tris += [(a, b, c), (a, c, d)]
    return tris


if __name__ == "__main__":
    write("heap_disc.stl", disc(0.075, 0.0))
    write("heap_rim.stl", band_z(0.075, 0.0, 0.005))
    write("drum.stl", band_y(0.1, -0.025, 0.025))
    print("meshes written to", OUT)
