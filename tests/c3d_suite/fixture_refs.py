#!/usr/bin/env python3
"""Reference numbers for biomech/tests/c3d_suite.rs, printed by ezc3d 1.7.2.

Usage: python3 fixture_refs.py data/c3d_samples [TWIN_DIR]
Prints, per fixture, ezc3d's counts and a few samples: point (x, y, z) at
(point, frame) and analog value at (channel, sample). Frame 0 is used for
type1/evart, where ezc3d mislays later frames (see data/README.md); sgi_real
(big-endian, refused by ezc3d) is referenced through its Intel twin pc_real.c3d
from the suite (TWIN_DIR = the suite's sample_02 folder).
"""
import os
import sys

import numpy as np
import ezc3d

PICKS = {
    "dec_int.c3d": [(0, 10), (5, 40)],
    "TESTBPI.c3d": [(0, 0), (10, 200)],
    "basketball.c3d": [(0, 0)],
    "FP1.c3d": [(0, 0), (3, 100)],
    "type1.c3d": [(0, 0), (5, 0)],
    "evart.c3d": [(0, 0), (3, 0)],
    "pc_real.c3d": [(0, 10), (5, 40)],
}
ANALOG = {
    "dec_int.c3d": [(0, 5), (2, 100)],
    "TESTBPI.c3d": [(2, 100), (3, 500)],
    "FP1.c3d": [(0, 0), (2, 1000)],
    "evart.c3d": [(0, 0), (2, 10)],
    "pc_real.c3d": [(0, 5), (2, 100)],
}


def main():
    d = sys.argv[1]
    files = [os.path.join(d, n) for n in sorted(os.listdir(d)) if n.endswith(".c3d")]
    if len(sys.argv) > 2:
        files.append(os.path.join(sys.argv[2], "pc_real.c3d"))
    for p in files:
        n = os.path.basename(p)
        try:
            c = ezc3d.c3d(p)
        except Exception as e:
            print(n, "ezc3d refused:", " ".join(str(e).split()))
            continue
        pts, ana = c["data"]["points"], c["data"]["analogs"][0]
        print(n, "frames", pts.shape[2], "points", pts.shape[1], "analog", ana.shape,
              "finite points", int(np.isfinite(pts[:3]).all(axis=0).sum()))
        for k, f in PICKS.get(n, []):
            print("  point", k, "frame", f, repr(pts[:3, k, f].tolist()))
        for ch, s in ANALOG.get(n, []):
            print("  analog", ch, "sample", s, repr(float(ana[ch, s])))


if __name__ == "__main__":
    main()
