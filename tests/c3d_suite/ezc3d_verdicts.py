#!/usr/bin/env python3
"""ezc3d's verdict on every non-empty C3D file under DIR (the c3d.org sample suite).

Usage:  python3 ezc3d_verdicts.py DIR
Prints a tab-separated table: file (relative to DIR), verdict (read / refused),
and for files read: frames, points, analog channels, analog samples per frame, or
the exception text for files refused.  Needs `pip install ezc3d` (tested with 1.7.2).
"""
import os
import sys

import ezc3d


def c3d_files(root):
    for d, _, names in sorted(os.walk(root)):
        for n in sorted(names):
            p = os.path.join(d, n)
            if n.lower().endswith(".c3d") and os.path.getsize(p) > 0:
                yield p


def main():
    root = sys.argv[1]
    print("file\tezc3d\tdetail")
    for p in c3d_files(root):
        rel = os.path.relpath(p, root)
        try:
            c = ezc3d.c3d(p)
            pts = c["data"]["points"]
            ana = c["data"]["analogs"]
            n_frames = pts.shape[2] if pts.size else c["header"]["points"]["last_frame"] - c["header"]["points"]["first_frame"] + 1
            detail = "frames=%d points=%d analog=%d analog_spf=%d" % (
                n_frames,
                pts.shape[1],
                ana.shape[1],
                c["header"]["analogs"]["size"] // max(ana.shape[1], 1) if ana.shape[1] else 0,
            )
            print("%s\tread\t%s" % (rel, detail))
        except Exception as e:  # ezc3d raises RuntimeError / IOError / ValueError
            msg = " ".join(str(e).split())
            print("%s\trefused\t%s: %s" % (rel, type(e).__name__, msg))
        sys.stdout.flush()


if __name__ == "__main__":
    main()
