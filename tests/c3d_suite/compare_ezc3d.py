#!/usr/bin/env python3
"""Cross-check our reader's dump against ezc3d, file by file.

Usage:
  cargo run -p i2s-biomech --release --example c3d_suite -- DIR --dump OURS
  python3 compare_ezc3d.py DIR OURS
For every file both read: frame/point/channel counts and the largest absolute
difference of point coordinates (where both are finite) and analog samples,
relative to the largest magnitude, and the share of point samples that only one
reader treats as missing.
"""
import os
import sys

import numpy as np
import ezc3d


def main():
    root, ours = sys.argv[1], sys.argv[2]
    print("file\tcounts\tpoint_maxdiff\tpoint_nan_mismatch\tanalog_maxdiff")
    for d, _, names in sorted(os.walk(root)):
        for n in sorted(names):
            p = os.path.join(d, n)
            if not n.lower().endswith(".c3d") or os.path.getsize(p) == 0:
                continue
            rel = os.path.relpath(p, root)
            key = rel.replace("/", "__")
            op, oa = (os.path.join(ours, key + s) for s in (".pts.f64", ".ana.f64"))
            try:
                c = ezc3d.c3d(p)
            except Exception:
                print("%s\tezc3d refused" % rel)
                continue
            if not os.path.exists(op):
                print("%s\tours refused" % rel)
                continue
            ep = c["data"]["points"][:3]  # (3, points, frames)
            ea = c["data"]["analogs"][0]  # (channels, samples)
            pts = np.fromfile(op, "<f8")
            ana = np.fromfile(oa, "<f8")
            nf, npt = ep.shape[2], ep.shape[1]
            nc = ea.shape[0]
            counts = "ezc3d %dx%d/%dx%d" % (nf, npt, nc, ea.shape[1])
            if pts.size != 3 * npt * nf or (nc and ana.size != ea.size):
                counts += " ours %d pts %d ana values (MISMATCH)" % (pts.size, ana.size)
                print("%s\t%s" % (rel, counts))
                continue
            op3 = pts.reshape(nf, npt, 3).transpose(2, 1, 0)
            both = np.isfinite(op3) & np.isfinite(ep)
            scale = max(np.nanmax(np.abs(ep)) if np.isfinite(ep).any() else 1.0, 1e-12)
            pd = np.max(np.abs(op3[both] - ep[both])) / scale if both.any() else 0.0
            nan_mis = np.mean(np.isfinite(op3) != np.isfinite(ep)) if ep.size else 0.0
            if nc:
                oa2 = ana.reshape(nc, -1)
                ascale = max(np.max(np.abs(ea)), 1e-12)
                ad = np.max(np.abs(oa2 - ea)) / ascale
            else:
                ad = 0.0
            print("%s\t%s\t%.2e\t%.3f\t%.2e" % (rel, counts, pd, nan_mis, ad))


if __name__ == "__main__":
    main()
