#!/usr/bin/env python3
"""Free-viewpoint rendering speed (fvv render, headless EGL), as a table.

Renders a simulated session (8 cameras, 320x240, the built-in walk), textures it with the true
poses and shape (the full ~21,000-triangle model), then times `fvv render --path orbit` at
640x480 and 1280x720, with and without 4x multisampling and the floor. Reported: frames per
second of the render loop as `fvv render` measures it (pose update, weight and 8 texture uploads
when the take frame changes, drawing, readback; not the PNG/MP4 encoding), and a frozen-time
variant (freeze-and-rotate path: no uploads while time stands still). The CPU time per frame of
the same loop (all of the process's threads, llvmpipe's included) says what a frame costs even
on a machine shared with other jobs, where the frame rate does not.

  python3 bench/render_table.py --fvv build/release/processor/fvv
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--fvv", required=True)
    ap.add_argument("--frames", type=int, default=40)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        s = os.path.join(tmp, "walk")
        subprocess.run([a.fvv, "sim", "render", "--motion", "builtin", "--out", s, "--frames", str(a.frames)],
                       check=True, capture_output=True)
        with open(os.path.join(s, "truth", "actor.json")) as f:
            actor = json.load(f)
        with open(os.path.join(s, "shape.json"), "w") as f:
            json.dump({"bone_scale": actor["bone_scale"], "bezier": actor["bezier"]}, f)
        subprocess.run([a.fvv, "silhouettes", s, "--no-contact-sheet"], check=True, capture_output=True)
        subprocess.run([a.fvv, "texture", s, "--poses", os.path.join(s, "truth", "poses.jsonl")], check=True,
                       capture_output=True)
        pkg = json.load(open(os.path.join(s, "texture", "package.json")))
        print(f"model: {pkg['model']['vertices']} vertices, {len(pkg['cameras'])} camera textures")
        print("| size | MSAA | floor + shadow | path | frames | render frames/s | CPU ms per frame (all threads) |")
        print("|---|---|---|---|---|---|---|")
        for size in ("640x480", "1280x720"):
            for samples in (1, 4):
                for floor in (True, False):
                    for path in ("orbit", "freeze"):
                        if not floor and path == "freeze":
                            continue
                        out = os.path.join(tmp, "frames")
                        args = [a.fvv, "render", s, "--path", path, "--out", out, "--size", size,
                                "--samples", str(samples), "--json"]
                        if not floor:
                            args.append("--no-floor")
                        # PNG output into a folder; the reported rate excludes the encoding.
                        r = subprocess.run(args, check=True, capture_output=True, text=True)
                        d = json.loads(r.stdout)
                        print(f"| {size} | {samples}x | {'yes' if floor else 'no'} | {path} | {d['frames']} | "
                              f"{d['render_frames_per_second']:.1f} | {d['render_cpu_ms_per_frame']:.1f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
