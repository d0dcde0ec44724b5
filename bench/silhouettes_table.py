#!/usr/bin/env python3
"""Silhouette extraction against the simulator's true masks, as a table.

For each motion (the built-in walk and every clip in ../shared/data/mocap), renders a simulated
session (8 cameras, 320x240, 15 fps) and runs `fvv silhouettes` three ways on it in the same run:
fvv's method (section 3.1 with the shadow test), the same without the shadow test, and OpenCV's
MOG2 (detectShadows, trained on the same background frames, the same clean-up). Reported: mean
IoU over cameras and frames, the worst camera's mean IoU, the worst single frame, and fvv's
throughput in frames per second (all 8 cameras, 2 threads).

With --bound BIN (build/release/bench/silhouette_bound_table) each take is rendered again at twice
the size with one sample per pixel, and the table adds the IoU that the cameras' own pixels allow
against the point-sampled true masks (bench/silhouette_bound_table.cpp) and fvv's errors per frame
split into outline pixels (partly the actor's) and whole pixels.

  python3 bench/silhouettes_table.py --fvv build/release/processor/fvv [--data ../shared/data] [--frames 60]
                                     [--bound build/release/bench/silhouette_bound_table]
"""
import argparse
import glob
import json
import os
import shutil
import sys
import tempfile

from benchlib import motion_name, render_session, run


def silhouettes(fvv, session, *extra):
    return json.loads(run(fvv, "silhouettes", session, "--json", "--no-contact-sheet", *extra))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--fvv", required=True)
    ap.add_argument("--data", default=os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data"))
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--bound", help="silhouette_bound_table executable: add the pixels' bound")
    a = ap.parse_args()
    motions = ["builtin"] + sorted(glob.glob(os.path.join(a.data, "mocap", "*", "*.bvh")))
    bound_head = " bound | fvv errors/frame outline / whole |" if a.bound else ""
    print(f"| motion | frames x cams | fvv IoU (mean / worst cam / worst frame) | no shadow test | MOG2 | "
          f"fvv frames/s |{bound_head}")
    print("|---|---|---|---|---|---|" + ("---|---|" if a.bound else ""))
    with tempfile.TemporaryDirectory() as tmp:
        for m in motions:
            name = motion_name(m)
            s = os.path.join(tmp, name)
            frames = render_session(a.fvv, m, s, a.frames)
            ours = silhouettes(a.fvv, s, "--mog2")
            plain = silhouettes(a.fvv, s, "--no-shadows")
            speed = silhouettes(a.fvv, s)  # without the baseline beside it
            worst_cam = min(c["truth"]["mean_iou"] for c in ours["cameras"])
            worst_frame = min(c["truth"]["min_iou"] for c in ours["cameras"])
            print(f"| {name} | {ours['frames'] // len(ours['cameras'])} x {len(ours['cameras'])} | "
                  f"{ours['mean_iou']:.3f} / {worst_cam:.3f} / {worst_frame:.3f} | {plain['mean_iou']:.3f} | "
                  f"{ours['mean_iou_mog2']:.3f} | {speed['frames_per_second']:.0f} |", end="")
            if a.bound:
                # The same take at twice the size, one sample per pixel: the samples behind each pixel.
                info = json.load(open(os.path.join(s, "session.json")))["cameras"][0]
                s2 = s + "_2x"
                run(a.fvv, "sim", "render", "--motion", m, "--out", s2, *frames, "--size",
                    f"{2 * info['width']}x{2 * info['height']}", "--supersample", "1")
                b = json.loads(run(a.bound, s, s2, "--json"))
                print(f" {b['bound_iou']:.3f} | {b['fvv_outline_errors_per_frame']:.0f} / "
                      f"{b['fvv_whole_pixel_errors_per_frame']:.0f} |", end="")
                shutil.rmtree(s2, ignore_errors=True)
            print(flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
