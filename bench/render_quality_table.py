#!/usr/bin/env python3
"""Leave-one-out quality of free-viewpoint rendering on simulated sessions, as a table.

For each motion (the built-in walk and every clip in ../shared/data/mocap), renders a simulated
session (8 cameras, 320x240, 15 fps), extracts silhouettes, and runs `fvv eval render` with one
camera left out for the paper's equation (2), equation (1) and nearest-camera texturing in the
same run: masked PSNR and SSIM inside the left-out camera's silhouette (docs/rendering.md).
--poses truth textures the true poses and shape through the true cameras (the texturing alone);
--poses tracked runs fvv calibrate rig and fvv track first (the whole pipeline).

  python3 bench/render_quality_table.py --fvv build/release/processor/fvv [--poses truth|tracked]
"""
import argparse
import glob
import json
import os
import shutil
import sys
import tempfile

from benchlib import motion_name, render_session, run


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--fvv", required=True)
    ap.add_argument("--data", default=os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data"))
    ap.add_argument("--frames", type=int, default=45)
    ap.add_argument("--eval-frames", type=int, default=8)
    ap.add_argument("--poses", choices=["truth", "tracked"], default="truth")
    ap.add_argument("--leave-out", default="cam3")
    ap.add_argument("--texture-masks", choices=["silhouettes", "truth"], default="silhouettes",
                    help="the silhouettes the textures are cut with (truth: the texturing alone)")
    a = ap.parse_args()
    motions = ["builtin"] + sorted(glob.glob(os.path.join(a.data, "mocap", "*", "*.bvh")))
    print(f"poses: {a.poses}; textures cut with {a.texture_masks}; {a.leave_out} left out; "
          "PSNR dB / SSIM inside its true silhouette")
    print("| motion | eq. 2 | eq. 1 | nearest camera |")
    print("|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for m in motions:
            name = motion_name(m)
            s = os.path.join(tmp, name)
            render_session(a.fvv, m, s, a.frames, *(["--close-views", "0"] if a.poses == "truth" else []))
            run(a.fvv, "silhouettes", s, "--no-contact-sheet")
            extra = []
            if a.poses == "truth":
                actor = json.load(open(os.path.join(s, "truth", "actor.json")))
                json.dump({"bone_scale": actor["bone_scale"], "bezier": actor["bezier"]},
                          open(os.path.join(s, "shape.json"), "w"))
                extra = ["--poses", os.path.join(s, "truth", "poses.jsonl")]
            else:
                run(a.fvv, "calibrate", "rig", s)
                run(a.fvv, "track", s)
            res = json.loads(run(a.fvv, "eval", "render", s, "--leave-out", a.leave_out, "--frames",
                                 str(a.eval_frames), "--masks", a.texture_masks, "--json", *extra))["results"]
            cells = [f"{res[w]['psnr_db']:.2f} / {res[w]['ssim']:.3f}" for w in ("eq2", "eq1", "nearest")]
            print(f"| {name} | " + " | ".join(cells) + " |", flush=True)
            shutil.rmtree(s, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
