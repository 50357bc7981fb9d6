#!/usr/bin/env python3
"""Rebound speed ratios from the binary-collision dump (ids as set in in.binary)."""
import json, sys
import fit_heap

rows = {int(r["id"]): r for r in fit_heap.read_dump(sys.argv[1])}
v = [0.5, 1.0, 2.0]
out = {"plate": {}, "ball_ball": {}}
for k, (pid, sp) in enumerate(zip((1, 2, 3), v)):
    out["plate"]["%g" % sp] = rows[pid]["vz"] / sp
for (a, b), sp in zip(((4, 5), (6, 7), (8, 9)), v):
    out["ball_ball"]["%g" % sp] = (rows[b]["vx"] - rows[a]["vx"]) / sp
print(json.dumps(out))
