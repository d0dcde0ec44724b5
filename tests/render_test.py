#!/usr/bin/env python3
"""fvv texture, fvv render and fvv eval render on a simulated session, with the true poses and
shape (so that only texturing and rendering are measured). Each case states the fault it catches."""
import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from testlib import check, finish  # noqa: E402


def run(*args, timeout=300):
    return subprocess.run([str(a) for a in args], capture_output=True, text=True, timeout=timeout)


def fvv_json(fvv, *args):
    r = run(fvv, *args, "--json")
    try:
        return r, json.loads(r.stdout)
    except ValueError:
        return r, None


def frames_in_video(path):
    r = run("ffprobe", "-v", "error", "-count_frames", "-select_streams", "v:0", "-show_entries",
            "stream=nb_read_frames,width,height", "-of", "json", path)
    s = json.loads(r.stdout)["streams"][0]
    return int(s["nb_read_frames"]), s["width"], s["height"]


# Catches: a package that does not hold every frame (weights and textures by trigger), a
# streaming size out of proportion, and a fly-through that is not a playable video of the
# promised length and size.
def test_package_and_video(fvv, session, tmp):
    poses = os.path.join(session, "truth", "poses.jsonl")
    n = sum(1 for line in open(poses) if line.strip())
    r, doc = fvv_json(fvv, "texture", session, "--poses", poses)
    if not check(r.returncode == 0 and doc, f"fvv texture: {r.stderr[-800:]}"):
        return False
    check(doc["frames"] == n and doc["cameras"] == 8, f"every frame of the take: {doc['frames']} of {n}")
    b = doc["bytes_per_frame"]
    check(b["weights"] + b["textures"] < 0.15 * b["raw_cameras"],
          f"the package streams at under 15 % of the raw camera data: {b}")
    r = run(fvv, "inspect", session, "--json")
    mp4 = os.path.join(tmp, "orbit.mp4")
    r, doc = fvv_json(fvv, "render", session, "--path", "orbit", "--out", mp4, "--size", "320x240")
    if check(r.returncode == 0 and doc, f"fvv render orbit: {r.stderr[-800:]}"):
        frames, w, h = frames_in_video(mp4)
        check(frames == doc["frames"] and frames >= n - 1 and (w, h) == (320, 240),
              f"the MP4 has every frame at 320x240: {frames} frames {w}x{h}")
    pngs = os.path.join(tmp, "frozen")
    path = os.path.join(tmp, "path.txt")
    with open(path, "w") as f:
        f.write("# time frame eye target fov\n0 10  3 0 1.6  0 0 0.9\n1 10  0 3 1.6  0 0 0.9 50\n")
    r = run(fvv, "render", session, "--path", path, "--out", pngs, "--size", "160x120", "--samples", "1")
    check(r.returncode == 0 and len(os.listdir(pngs)) == 16, f"a path file to PNG frames: {r.stderr[-500:]}")
    return True


# Catches: texture blending, projection or weighting that misplaces the camera images on the
# model (the left-out camera's real image must be reproduced inside the silhouette), and a
# metric that cannot see misregistration (shifting every pose 4 cm must cost PSNR).
def test_leave_one_out(fvv, session, tmp):
    poses = os.path.join(session, "truth", "poses.jsonl")
    r, doc = fvv_json(fvv, "eval", "render", session, "--leave-out", "cam3", "--poses", poses,
                      "--masks", "truth", "--frames", "4")
    if not check(r.returncode == 0 and doc, f"fvv eval render: {r.stderr[-800:]}"):
        return
    res = doc["results"]
    check(set(res) == {"eq2", "eq1", "nearest"}, f"three weightings compared: {sorted(res)}")
    check(res["eq2"]["psnr_db"] >= 27.0 and res["eq2"]["ssim"] >= 0.85,
          f"eq. 2 reproduces the left-out view: {res['eq2']['psnr_db']:.2f} dB, SSIM {res['eq2']['ssim']:.3f}")
    check(os.path.exists(doc["picture"]), "side-by-side picture written")
    shifted = os.path.join(tmp, "shifted.jsonl")
    with open(poses) as f, open(shifted, "w") as g:
        for line in f:
            if line.strip():
                j = json.loads(line)
                j["params"][0] += 0.04
                g.write(json.dumps(j) + "\n")
    r, bad = fvv_json(fvv, "eval", "render", session, "--leave-out", "cam3", "--poses", shifted,
                      "--masks", "truth", "--frames", "4", "--weightings", "eq2")
    check(r.returncode == 0 and bad and bad["results"]["eq2"]["psnr_db"] < res["eq2"]["psnr_db"] - 2,
          f"a 4 cm pose error costs more than 2 dB: {bad and bad['results']['eq2']['psnr_db']}")


# Catches: a crash or a vague message instead of naming what is missing and what to run.
def test_bad_input(fvv, session, tmp):
    bare = os.path.join(tmp, "bare")
    shutil.copytree(session, bare, ignore=shutil.ignore_patterns("texture", "eval"))
    os.remove(os.path.join(bare, "shape.json"))
    r = run(fvv, "texture", bare)
    check(r.returncode == 1 and "poses.jsonl" in r.stderr and "fvv track" in r.stderr,
          f"texture without poses names them and the command: {r.stderr.strip()}")
    r = run(fvv, "texture", bare, "--poses", os.path.join(bare, "truth", "poses.jsonl"))
    check(r.returncode == 1 and "shape.json" in r.stderr, f"texture without a shape: {r.stderr.strip()}")
    r = run(fvv, "texture", session, "--poses", os.path.join(session, "truth", "poses.jsonl"),
            "--leave-out", "cam9", "--out", os.path.join(tmp, "x"))
    check(r.returncode == 2 and "cam9" in r.stderr, f"an unknown camera: {r.stderr.strip()}")
    r = run(fvv, "render", bare, "--out", os.path.join(tmp, "none.mp4"))
    check(r.returncode == 1 and "fvv texture" in r.stderr, f"render without a package: {r.stderr.strip()}")
    path = os.path.join(tmp, "bad_path.txt")
    with open(path, "w") as f:
        f.write("0 0 3 0 1.6 0 0 0.9\n0 5 3 0 1.6 0 0 0.9\n")
    r = run(fvv, "render", session, "--path", path, "--out", os.path.join(tmp, "p"))
    check(r.returncode == 1 and "bad_path.txt:2" in r.stderr and "increase" in r.stderr,
          f"a path file whose times do not increase names the line: {r.stderr.strip()}")
    r = run(fvv, "render", session, "--out", os.path.join(tmp, "q"), "--size", "321x240")
    check(r.returncode == 2 and "even" in r.stderr, f"an odd size: {r.stderr.strip()}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--fvv", required=True)
    ap.add_argument("--captured")
    ap.add_argument("--data")
    a = ap.parse_args()
    if shutil.which("ffprobe") is None:
        print("SKIP: ffprobe (ffmpeg) is not installed")
        return 77
    with tempfile.TemporaryDirectory() as tmp:
        session = os.path.join(tmp, "walk")
        r = run(a.fvv, "sim", "render", "--motion", "builtin", "--out", session, "--frames", "12", "--close-views", "0")
        if not check(r.returncode == 0, f"sim render: {r.stderr[-800:]}"):
            return finish("render")
        with open(os.path.join(session, "truth", "actor.json")) as f:
            actor = json.load(f)
        with open(os.path.join(session, "shape.json"), "w") as f:
            json.dump({"bone_scale": actor["bone_scale"], "bezier": actor["bezier"]}, f)
        r = run(a.fvv, "silhouettes", session, "--no-contact-sheet")
        check(r.returncode == 0, f"silhouettes: {r.stderr[-500:]}")
        if test_package_and_video(a.fvv, session, tmp):
            test_leave_one_out(a.fvv, session, tmp)
            test_bad_input(a.fvv, session, tmp)
    return finish("render")


if __name__ == "__main__":
    sys.exit(main())
