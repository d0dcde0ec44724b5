#!/usr/bin/env python3
"""Tracking accuracy and speed on simulated sessions of every mocap clip, as a table.

For each clip in ../shared/data/mocap, renders a simulated session (8 cameras, 320x240, 15 fps,
seed 1: the actor's shape differs from the generic model; 90 frames of the clip after the
initialization pose, or the whole clip when shorter), extracts its silhouettes with
`fvv silhouettes`, and runs `fvv track` with the given masks once per configuration in the same
run — by default one causal pass (`--passes 1 --elbow-twist-limit 0 --no-arm-search --bridge 0`,
the default until 2026-12-18) as the baseline and `fvv track`'s defaults — then `fvv eval track`
against the simulator's truth.
Reported per clip and configuration: mean, 95th percentile and worst joint error (mm), frames
whose worst joint is over 100 mm, lost frames, and speed: seconds per tracked frame over all
passes and for the first pass alone, against the paper's 6.81 s (slow motion) and 11.73 s (fast
motion) per frame; real time at 15 fps is 0.067 s.

  python3 bench/track_table.py --fvv build/release/processor/fvv [--data ../shared/data]
                               [--masks silhouettes|truth] [--frames 90] [--keep DIR]
                               [--config NAME=ARGS ...]   e.g. --config "10 passes=--passes 10"
"""
import argparse
import glob
import json
import os
import shlex
import sys
import tempfile

from benchlib import motion_name, render_session, run

PAPER_SLOW_S, PAPER_FAST_S = 6.81, 11.73


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--fvv", required=True)
    ap.add_argument("--data", default=os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data"))
    ap.add_argument("--masks", choices=["silhouettes", "truth"], default="silhouettes")
    ap.add_argument("--frames", type=int, default=90)
    ap.add_argument("--keep", help="render the sessions here and keep them (reused when present)")
    ap.add_argument("--config", action="append", metavar="NAME=ARGS",
                    help="a configuration: a name and `fvv track` arguments (repeatable)")
    a = ap.parse_args()
    configs = [("1 pass", "--passes 1 --elbow-twist-limit 0 --no-arm-search --bridge 0"),
               ("default", "")]
    if a.config:
        configs = [tuple(c.split("=", 1)) if "=" in c else (c, c) for c in a.config]
    clips = sorted(glob.glob(os.path.join(a.data, "mocap", "*", "*.bvh")))
    if not clips:
        sys.exit(f"no mocap clips under {a.data}/mocap")
    print(f"masks: {a.masks}; the paper: {PAPER_SLOW_S} s (slow) / {PAPER_FAST_S} s (fast) per frame")
    print("| clip | configuration | mean mm | p95 mm | max mm | frames > 100 mm | lost frames | "
          "passes | s per frame (all passes) | s per frame (first pass) | x paper (slow) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        root = a.keep or tmp
        os.makedirs(root, exist_ok=True)
        for clip in clips:
            name = motion_name(clip)
            s = os.path.join(root, name)
            if not os.path.exists(os.path.join(s, "session.json")):
                render_session(a.fvv, clip, s, a.frames, "--close-views", "0")
            if a.masks == "silhouettes" and not os.path.isdir(os.path.join(s, "silhouettes")):
                run(a.fvv, "silhouettes", s, "--no-contact-sheet")
            for label, extra in configs:
                t = json.loads(run(a.fvv, "track", s, "--silhouettes", a.masks, "--json",
                                   *shlex.split(extra)))
                e = json.loads(run(a.fvv, "eval", "track", s, "--json"))
                over = sum(1 for f in e["per_frame"] if f["max_mm"] > 100)
                spf = t["seconds_per_frame"]
                first = t.get("first_pass_seconds_per_frame", spf)
                print(f"| {name} | {label} | {e['all']['mean_mm']:.1f} | {e['all']['p95_mm']:.1f} | "
                      f"{e['all']['max_mm']:.0f} (frame {e['worst_frame']}) | {over} | "
                      f"{t['lost_frames']} | {t.get('passes', 1)} | {spf:.3f} | {first:.3f} | "
                      f"{PAPER_SLOW_S / spf:.0f}x |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
