#!/usr/bin/env python3
"""Silhouette extraction against the simulator's true masks, as a table.

For each motion (the built-in walk and every clip in ../shared/data/mocap), renders a simulated
session (8 cameras, 320x240, 15 fps) and runs `fvv silhouettes` three ways on it in the same run:
fvv's method (section 3.1 with the shadow test), the same without the shadow test, and OpenCV's
MOG2 (detectShadows, trained on the same background frames, the same clean-up). Reported: mean
IoU over cameras and frames, the worst camera's mean IoU, the worst single frame, and fvv's
throughput in frames per second (all 8 cameras, 2 threads).

  python3 bench/silhouettes_table.py --fvv build/release/processor/fvv [--data ../shared/data] [--frames 60]
"""
import argparse
import glob
import json
import os
import subprocess
import sys
import tempfile


def silhouettes(fvv, session, *extra):
    r = subprocess.run([fvv, "silhouettes", session, "--json", "--no-contact-sheet", *extra],
                       capture_output=True, text=True, check=True)
    return json.loads(r.stdout)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--fvv", required=True)
    ap.add_argument("--data", default=os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data"))
    ap.add_argument("--frames", type=int, default=60)
    a = ap.parse_args()
    motions = ["builtin"] + sorted(glob.glob(os.path.join(a.data, "mocap", "*", "*.bvh")))
    print(f"| motion | frames x cams | fvv IoU (mean / worst cam / worst frame) | no shadow test | MOG2 | fvv frames/s |")
    print("|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for m in motions:
            name = "builtin" if m == "builtin" else os.path.splitext(os.path.basename(m))[0]
            s = os.path.join(tmp, name)
            r = subprocess.run([a.fvv, "sim", "render", "--motion", m, "--out", s, "--frames", str(a.frames)],
                               capture_output=True, text=True)
            if r.returncode != 0 and "has only" in r.stderr:  # a short clip: all of it
                subprocess.run([a.fvv, "sim", "render", "--motion", m, "--out", s], capture_output=True, check=True)
            elif r.returncode != 0:
                sys.exit(f"sim render {m}: {r.stderr}")
            ours = silhouettes(a.fvv, s, "--mog2")
            plain = silhouettes(a.fvv, s, "--no-shadows")
            speed = silhouettes(a.fvv, s)  # without the baseline beside it
            worst_cam = min(c["truth"]["mean_iou"] for c in ours["cameras"])
            worst_frame = min(c["truth"]["min_iou"] for c in ours["cameras"])
            print(f"| {name} | {ours['frames'] // len(ours['cameras'])} x {len(ours['cameras'])} | "
                  f"{ours['mean_iou']:.3f} / {worst_cam:.3f} / {worst_frame:.3f} | {plain['mean_iou']:.3f} | "
                  f"{ours['mean_iou_mog2']:.3f} | {speed['frames_per_second']:.0f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
