#!/usr/bin/env python3
"""fvv view: the interactive viewer, driven by a script in a virtual X server (xvfb-run).
Each case states the fault it catches."""
import hashlib
import os
import shutil
import struct
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from testlib import arg_parser, check, finish, write_true_shape  # noqa: E402


def run(*args, env=None, timeout=300):
    return subprocess.run([str(a) for a in args], capture_output=True, text=True, timeout=timeout, env=env)


def png_size(path):
    with open(path, "rb") as f:
        head = f.read(24)
    return struct.unpack(">II", head[16:24])


def digest(path):
    with open(path, "rb") as f:
        return hashlib.sha256(f.read()).hexdigest()


# Catches: controls that do nothing (orbit, step, camera views), an orbit that does not come back
# to where it started (state kept wrongly between frames), camera views that are not the
# calibrated cameras, and a viewer that is not deterministic under a script.
def test_controls(fvv, session, tmp):
    shots = {k: os.path.join(tmp, f"{k}.png") for k in ("a", "orbit", "back", "cam2", "step", "play")}
    script = os.path.join(tmp, "view.script")
    with open(script, "w") as f:
        f.write(f"key space\nscreenshot {shots['a']}\ndrag 150 0\nscreenshot {shots['orbit']}\n"
                f"drag -150 0\nscreenshot {shots['back']}\nkey 3\nscreenshot {shots['cam2']}\nkey 0\n"
                f"key right\nkey right\nscreenshot {shots['step']}\nkey space\nwait 6\n"
                f"screenshot {shots['play']}\nquit\n")
    r = run("xvfb-run", "-a", "-s", "-screen 0 1024x768x24", fvv, "view", session, "--script", script,
            "--size", "400x300")
    if not check(r.returncode == 0, f"fvv view runs the script: {r.stderr[-800:]}"):
        return
    check(all(os.path.exists(p) for p in shots.values()), "every screenshot written")
    check(png_size(shots["a"]) == (400, 300), f"free view at the window size: {png_size(shots['a'])}")
    check(digest(shots["a"]) != digest(shots["orbit"]), "a drag orbits the camera")
    check(digest(shots["a"]) == digest(shots["back"]), "dragging back returns to the same picture")
    check(png_size(shots["cam2"]) == (320, 240), f"key 3 looks through cam2 at its own size: {png_size(shots['cam2'])}")
    check(digest(shots["step"]) != digest(shots["a"]), "stepping changes the frame")
    check(digest(shots["play"]) != digest(shots["step"]), "playing moves time on")
    first = {k: digest(p) for k, p in shots.items()}
    r2 = run("xvfb-run", "-a", "-s", "-screen 0 1024x768x24", fvv, "view", session, "--script", script,
             "--size", "400x300")
    check(r2.returncode == 0 and all(digest(p) == first[k] for k, p in shots.items()),
          "the same script gives the same pictures")


# Catches: a silhouette overlay that is misregistered (rows flipped, another camera's mask, the
# wrong frame: thousands of XOR pixels where the true poses leave only the outline) or that does
# nothing, and a free view that pretends to have one.
def test_silhouette_overlay(fvv, session, tmp):
    r = run(fvv, "silhouettes", session, "--no-contact-sheet")
    if not check(r.returncode == 0, f"silhouettes: {r.stderr[-500:]}"):
        return
    plain, over = os.path.join(tmp, "cam2.png"), os.path.join(tmp, "cam2_o.png")
    script = os.path.join(tmp, "overlay.script")
    with open(script, "w") as f:
        f.write(f"key space\nkey o\nwait 1\nkey 3\nkey o\nscreenshot {plain}\nkey o\nscreenshot {over}\nquit\n")
    r = run("xvfb-run", "-a", "-s", "-screen 0 1024x768x24", fvv, "view", session, "--script", script,
            "--size", "400x300")
    if not check(r.returncode == 0, f"fvv view with the overlay: {r.stderr[-800:]}"):
        return
    check("look through a camera" in r.stderr, f"the free view says where the overlay is: {r.stderr[-400:]}")
    xor = [int(line.split()[1]) for line in r.stderr.splitlines() if line.strip().startswith("XOR ")]
    check(len(xor) == 1 and 0 < xor[0] < 800,
          f"cam2's silhouette against the true poses' model differs on the outline only: {xor}")
    check(os.path.exists(over) and digest(over) != digest(plain), "the overlay changes the picture")


# Catches: a crash or a vague message with no display and with a malformed script.
def test_bad_input(fvv, session, tmp):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    r = run(fvv, "view", session, env=env)
    check(r.returncode == 1 and "DISPLAY" in r.stderr and "fvv render" in r.stderr,
          f"no display: {r.stderr.strip()}")
    bad = os.path.join(tmp, "bad.script")
    with open(bad, "w") as f:
        f.write("key space\nspin 3\n")
    r = run("xvfb-run", "-a", fvv, "view", session, "--script", bad)
    check(r.returncode == 1 and "bad.script:2" in r.stderr, f"a bad script line is named: {r.stderr.strip()}")


def main():
    ap = arg_parser()
    a = ap.parse_args()
    if shutil.which("xvfb-run") is None:
        print("SKIP: xvfb-run (xvfb) is not installed")
        return 77
    with tempfile.TemporaryDirectory() as tmp:
        session = os.path.join(tmp, "walk")
        r = run(a.fvv, "sim", "render", "--motion", "builtin", "--out", session, "--frames", "6", "--close-views", "0")
        if not check(r.returncode == 0, f"sim render: {r.stderr[-500:]}"):
            return finish("view")
        write_true_shape(session)
        r = run(a.fvv, "texture", session, "--poses", os.path.join(session, "truth", "poses.jsonl"),
                "--masks", "truth")
        if check(r.returncode == 0, f"texture: {r.stderr[-500:]}"):
            test_controls(a.fvv, session, tmp)
            test_silhouette_overlay(a.fvv, session, tmp)
            test_bad_input(a.fvv, session, tmp)
    return finish("view")


if __name__ == "__main__":
    sys.exit(main())
