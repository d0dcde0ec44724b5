#!/usr/bin/env python3
"""fvv texture, fvv render and fvv eval render on a simulated session, with the true poses and
shape (so that only texturing and rendering are measured). Each case states the fault it catches."""
import json
import os
import shutil
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from testlib import arg_parser, check, double_calibrated_size, finish, write_true_shape  # noqa: E402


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
    # A quote and a space in the name: ffmpeg gets the path as one argument, no shell (it was
    # once spliced into a quoted shell command line).
    mp4 = os.path.join(tmp, "Sam's orbit.mp4")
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
    # Catches textures cut with the shadow test's losses: the soles in the contact shadow are
    # given back inside the posed model (fvv texture's default), which is worth > 0.3 dB here.
    psnr = {}
    for extra in ([], ["--no-reclaim"]):
        r, d = fvv_json(fvv, "eval", "render", session, "--leave-out", "cam3", "--poses", poses,
                        "--frames", "4", "--weightings", "eq2", *extra)
        psnr[bool(extra)] = d["results"]["eq2"]["psnr_db"] if r.returncode == 0 and d else None
    check(None not in psnr.values() and psnr[False] > psnr[True] + 0.3,
          f"extracted silhouettes: reclaiming shadow-test pixels inside the model helps: {psnr}")
    # Catches: an empty or misspelt weighting list found only after minutes of work, or an
    # empty one answered with exit 0 and no result.
    for weightings, needle in (("", "--weightings is empty"), ("eq2,,eq1", "an empty name"), ("eq2,foo", "foo")):
        r = run(fvv, "eval", "render", session, "--leave-out", "cam3", "--poses", poses, "--weightings", weightings)
        check(r.returncode != 0 and needle in r.stderr and "without cam3" not in r.stderr,
              f"--weightings {weightings!r} refused before the work: {r.stderr.strip()[-200:]}")


def raw_rgb(png, w, h):
    r = subprocess.run(["ffmpeg", "-loglevel", "error", "-i", png, "-f", "rawvideo", "-pix_fmt", "rgb24", "-"],
                       capture_output=True, timeout=60)
    data = r.stdout
    return data if len(data) == w * h * 3 else None


# Catches: composite scenes that drop the added actor or put it in the wrong place, an OBJ scene
# that is not drawn, drawn with the wrong up axis or without its material colour.
def test_composite(fvv, session, tmp):
    path = os.path.join(tmp, "still.txt")
    with open(path, "w") as f:  # one still: the camera 6 m out on -Y, looking at (0.75, 0, 0.9)
        f.write("0 10  0.75 -6 1.2  0.75 0 0.9 40\n0.1 10  0.75 -6 1.2  0.75 0 0.9 40\n")
    counts = {}
    for name, extra in (("one", []), ("two", ["--add", f"{session}@1.5,0,90"])):
        out = os.path.join(tmp, name)
        r = run(fvv, "render", session, "--path", path, "--out", out, "--size", "320x240", "--no-floor",
                "--samples", "1", *extra)
        if not check(r.returncode == 0, f"render {name}: {r.stderr[-500:]}"):
            return
        px = raw_rgb(os.path.join(out, "000000.png"), 320, 240)
        bg = px[0:3]
        counts[name] = sum(1 for i in range(0, len(px), 3) if px[i:i + 3] != bg)
        right = sum(1 for i in range(0, len(px), 3) if px[i:i + 3] != bg and (i // 3) % 320 > 200)
        counts[name + "_right"] = right
    # The second actor is turned 90 degrees: seen from its side it covers less than the first.
    check(1.35 * counts["one"] < counts["two"] < 2.4 * counts["one"],
          f"a second actor about doubles the covered pixels: {counts}")
    check(counts["one_right"] == 0 and counts["two_right"] > 0.3 * counts["one"],
          f"the added actor stands 1.5 m to the right: {counts}")
    # A red box 1 m on a side, +Y up in the file (OBJ convention), 1.5 m behind the actors.
    obj = os.path.join(tmp, "box.obj")
    with open(os.path.join(tmp, "box.mtl"), "w") as f:
        f.write("newmtl red\nKd 0.9 0.1 0.1\n")
    v = [(x, y, z) for x in (0.25, 1.25) for y in (0, 1) for z in (-2, -3)]
    faces = [(1, 2, 4, 3), (5, 7, 8, 6), (1, 5, 6, 2), (3, 4, 8, 7), (1, 3, 7, 5), (2, 6, 8, 4)]
    with open(obj, "w") as f:
        f.write("mtllib box.mtl\nusemtl red\n")
        for p in v:
            f.write("v %g %g %g\n" % p)
        for q in faces:
            f.write("f %d %d %d\nf %d %d %d\n" % (q[0], q[1], q[2], q[0], q[2], q[3]))
    out = os.path.join(tmp, "scene")
    r = run(fvv, "render", session, "--path", path, "--out", out, "--size", "320x240", "--no-floor",
            "--samples", "1", "--scene", obj)
    if check(r.returncode == 0, f"render with an OBJ scene: {r.stderr[-500:]}"):
        px = raw_rgb(os.path.join(out, "000000.png"), 320, 240)
        reds = sum(1 for i in range(0, len(px), 3) if px[i] > 2 * px[i + 1] + 40 and px[i] > 2 * px[i + 2] + 40)
        check(reds > 800, f"the box is drawn in its material's red: {reds} red pixels")
    r = run(fvv, "render", session, "--out", os.path.join(tmp, "x"), "--add", f"{session}@one,two")
    check(r.returncode == 2 and "SESSION@X,Y" in r.stderr, f"a malformed placement: {r.stderr.strip()}")
    # Catches: --add taking the SESSION after it too ("SESSION is required").
    r = run(fvv, "render", "--add", f"{session}@one,two", session, "--out", os.path.join(tmp, "x"))
    check(r.returncode == 2 and "SESSION@X,Y" in r.stderr, f"--add before SESSION takes one value: {r.stderr.strip()}")
    # Catches: a placement with trailing text read as its leading numbers ("1,2x" as 1,2).
    r = run(fvv, "render", session, "--out", os.path.join(tmp, "x"), "--add", f"{session}@1,2x")
    check(r.returncode == 2 and "SESSION@X,Y" in r.stderr, f"a placement with trailing text: {r.stderr.strip()}")
    # Catches: --out fly.mkv (or .MP4 in capitals) silently becoming a folder of PNG frames.
    r = run(fvv, "render", session, "--out", os.path.join(tmp, "fly.mkv"))
    check(r.returncode == 2 and ".mp4" in r.stderr and not os.path.exists(os.path.join(tmp, "fly.mkv")),
          f"an .mkv --out is refused: {r.stderr.strip()}")
    r = run(fvv, "render", session, "--out", os.path.join(tmp, "y"), "--scene", os.path.join(tmp, "none.obj"))
    check(r.returncode == 1 and "none.obj" in r.stderr, f"a missing scene file: {r.stderr.strip()}")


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
    # Catches: outputs named wrong done silently: a folder made named x.png, a render of a
    # folder that does not exist told to run fvv texture, two model outputs into one file (the
    # second replaced the first), --animate with no glTF to animate (ignored).
    r = run(fvv, "render", session, "--out", os.path.join(tmp, "x.png"))
    check(r.returncode == 2 and ".png is neither" in r.stderr and not os.path.exists(os.path.join(tmp, "x.png")),
          f"--out x.png is refused: {r.stderr.strip()}")
    r = run(fvv, "render", os.path.join(tmp, "no_such_take"), "--out", os.path.join(tmp, "n.mp4"))
    check(r.returncode == 1 and "no such session" in r.stderr, f"a folder that does not exist: {r.stderr.strip()}")
    one = os.path.join(tmp, "one.glb")
    r = run(fvv, "model", "export", "--obj", one, "--gltf", one)
    check(r.returncode == 2 and "same file" in r.stderr and not os.path.exists(one), f"two outputs, one file: {r.stderr.strip()}")
    r = run(fvv, "model", "export", "--animate", "builtin", "--obj", os.path.join(tmp, "a.obj"))
    check(r.returncode == 2 and "--gltf" in r.stderr, f"--animate without --gltf: {r.stderr.strip()}")

    # Catches: a texture run that fails on a damaged take log and leaves the package of the run
    # before it broken (weights.frames was rewritten before any camera log was opened, so
    # `fvv render` then found no weights), or leaves its half-written folder behind.
    damaged = os.path.join(tmp, "damaged")
    shutil.copytree(session, damaged, ignore=shutil.ignore_patterns("eval"))
    pkg = os.path.join(damaged, "texture")

    def listing():
        return {n: (os.path.getsize(os.path.join(pkg, n)), open(os.path.join(pkg, n), "rb").read(4096))
                for n in sorted(os.listdir(pkg))}

    before = listing()
    with open(os.path.join(damaged, "cam5.frames"), "r+b") as f:
        f.truncate(100)
    r = run(fvv, "texture", damaged, "--poses", os.path.join(damaged, "truth", "poses.jsonl"))
    check(r.returncode != 0 and "cam5" in r.stderr, f"texture names the damaged log: {r.stderr.strip()[-300:]}")
    check(listing() == before, "the package of the run before is untouched")
    check(sorted(os.listdir(damaged)) == sorted(n for n in os.listdir(damaged) if not n.startswith(".")),
          f"no staging folder is left: {sorted(os.listdir(damaged))}")

    # Catches: a package written over a folder of other files (the package replaces its folder
    # whole: `--out SESSION` would have removed the take).
    mine = os.path.join(tmp, "mine")
    os.makedirs(mine)
    with open(os.path.join(mine, "notes.txt"), "w") as f:
        f.write("a person's file\n")
    r = run(fvv, "texture", session, "--poses", os.path.join(session, "truth", "poses.jsonl"), "--out", mine)
    check(r.returncode != 0 and "package.json" in r.stderr and os.path.exists(os.path.join(mine, "notes.txt")),
          f"texture --out a folder of other files is refused: {r.stderr.strip()[-200:]}")

    # Catches: a calibration.json of another resolution reaching OpenCV (an assertion message) or
    # rendering silently wrong texture lookups instead of naming the camera and both sizes.
    other = os.path.join(tmp, "other_size")
    shutil.copytree(session, other, ignore=shutil.ignore_patterns("eval", "texture"))
    double_calibrated_size(other, "cam2")
    r = run(fvv, "texture", other, "--poses", os.path.join(other, "truth", "poses.jsonl"))
    check(r.returncode != 0 and "cam2" in r.stderr and "640x480" in r.stderr and "320x240" in r.stderr,
          f"a calibration of another size names the camera and sizes: {r.stderr.strip()[-300:]}")

    # Catches: a top-down keyframe accepted, then the render aborting half way ("a vertical view
    # has no up"), and a path time so large that the frame count overflows.
    top = os.path.join(tmp, "top.txt")
    with open(top, "w") as f:
        f.write("0 0  0 0 4  0 0 0.9\n0.5 5  0 0.01 4  0 0 0.9\n")
    r = run(fvv, "render", session, "--path", top, "--out", os.path.join(tmp, "top"), "--size", "64x48",
            "--samples", "1")
    check(r.returncode == 0 and len(os.listdir(os.path.join(tmp, "top"))) >= 8,
          f"a path straight down renders: {r.stderr.strip()[-300:]}")
    with open(top, "w") as f:
        f.write("0 0  3 0 1.6  0 0 0.9\n1e300 5  0 3 1.6  0 0 0.9\n")
    r = run(fvv, "render", session, "--path", top, "--out", os.path.join(tmp, "top2"))
    check(r.returncode == 1 and "top.txt:2" in r.stderr, f"a path time of 1e300 s is refused: {r.stderr.strip()}")

    # Catches: a package whose fps is 0 rendering nothing and reporting success.
    pkg0 = os.path.join(tmp, "fps0")
    shutil.copytree(os.path.join(session, "texture"), pkg0)
    with open(os.path.join(pkg0, "package.json")) as f:
        doc = json.load(f)
    doc["fps"] = 0
    with open(os.path.join(pkg0, "package.json"), "w") as f:
        json.dump(doc, f)
    r = run(fvv, "render", pkg0, "--out", os.path.join(tmp, "fps0.mp4"))
    check(r.returncode == 1 and "fps" in r.stderr, f"a package with fps 0 is refused: {r.stderr.strip()[-300:]}")

    # Catches: a render that fails half way (here a path whose eye meets its target at 0.5 s:
    # each keyframe valid) replacing a good video with a broken one (ffmpeg -y wrote the final
    # path from the start).
    good = os.path.join(tmp, "good.mp4")
    r = run(fvv, "render", session, "--out", good, "--size", "64x48", "--fps", "2", "--samples", "1")
    before = open(good, "rb").read() if r.returncode == 0 else b""
    check(r.returncode == 0 and frames_in_video(good)[0] > 2, f"a small video renders: {r.stderr.strip()[-300:]}")
    meet = os.path.join(tmp, "meet.txt")
    with open(meet, "w") as f:
        f.write("0 0  3 0 1.6  0 0 1.6\n1 5  0 0 1.6  3 0 1.6\n")
    r = run(fvv, "render", session, "--path", meet, "--out", good, "--size", "64x48", "--samples", "1")
    check(r.returncode != 0 and open(good, "rb").read() == before and
          not [n for n in os.listdir(tmp) if "partial" in n],
          f"a failed render leaves the earlier video as it was and no partial file: {r.stderr.strip()[-300:]}")

    # Catches: frames of an earlier, longer render left among a shorter one's in the same folder
    # (000010.png... from the first run), and a folder of someone's other files written into;
    # "frames/" with its slash is that folder.
    frames_dir = os.path.join(tmp, "frames") + os.sep
    run(fvv, "render", session, "--out", frames_dir, "--size", "64x48", "--fps", "4", "--samples", "1")
    first = len(os.listdir(frames_dir))
    r = run(fvv, "render", session, "--out", frames_dir, "--size", "64x48", "--fps", "1", "--samples", "1")
    second = sorted(os.listdir(frames_dir))
    check(r.returncode == 0 and first > len(second) > 1 and second[-1] == "%06d.png" % (len(second) - 1),
          f"a second render replaces the folder's frames ({first} then {len(second)}): {r.stderr.strip()[-200:]}")
    # Catches: a render that fails half way (a damaged record of the package) leaving the
    # folder a mix of its new frames and the earlier render's.
    damaged = os.path.join(tmp, "damaged_package")
    shutil.copytree(session, damaged, ignore=lambda d, names: [n for n in names if n.endswith(".frames") and d == session])
    tex = os.path.join(damaged, "texture", "cam2.frames")
    with open(tex, "r+b") as f:
        for k in range(1, 10):  # records all through the take
            f.seek(os.path.getsize(tex) * k // 10)
            b = f.read(1)
            f.seek(-1, os.SEEK_CUR)
            f.write(bytes([b[0] ^ 0xFF]))
    before = {n: open(os.path.join(frames_dir, n), "rb").read() for n in os.listdir(frames_dir)}
    r = run(fvv, "render", damaged, "--out", frames_dir, "--size", "32x24", "--samples", "1")
    after = {n: open(os.path.join(frames_dir, n), "rb").read() for n in os.listdir(frames_dir)}
    check(r.returncode != 0 and after == before and not [n for n in os.listdir(tmp) if "partial" in n],
          f"a render failing half way leaves the folder's frames as they were: {r.stderr.strip()[-200:]}")
    shutil.rmtree(damaged)
    # Catches: a folder that cannot be renamed whole (here the working directory: a shell left
    # in a deleted folder) replaced anyway: its frames are staged inside it and moved in.
    inode = os.stat(frames_dir).st_ino
    r = subprocess.run([fvv, "render", os.path.abspath(session), "--out", ".", "--size", "32x24", "--fps", "2",
                        "--samples", "1"], cwd=frames_dir, capture_output=True, text=True, timeout=300)
    names = sorted(os.listdir(frames_dir))
    check(r.returncode == 0 and os.stat(frames_dir).st_ino == inode and names and
          all(n.endswith(".png") for n in names) and names[-1] == "%06d.png" % (len(names) - 1),
          f"--out . renders into the working directory itself: {names[:3]}.. {r.stderr.strip()[-200:]}")
    with open(os.path.join(frames_dir, "notes.txt"), "w") as f:
        f.write("mine\n")
    r = run(fvv, "render", session, "--out", frames_dir, "--size", "64x48", "--fps", "1", "--samples", "1")
    check(r.returncode == 2 and "notes.txt" in r.stderr and os.path.exists(os.path.join(frames_dir, "notes.txt")),
          f"a folder holding other files is refused and kept: {r.stderr.strip()[-200:]}")

    # Catches: keyframes each valid whose eye passes through the target between them (the render
    # stopped half way with "eye and target coincide", naming no line), and a path file from a
    # Windows editor (byte-order mark, CR LF) refused with its raw bytes echoed.
    r = run(fvv, "render", session, "--path", meet, "--out", os.path.join(tmp, "meet.mp4"), "--size", "64x48")
    check(r.returncode == 1 and "meet.txt:1-2" in r.stderr and not os.path.exists(os.path.join(tmp, "meet.mp4")),
          f"a path through its target names both lines before writing: {r.stderr.strip()[-300:]}")
    crlf = os.path.join(tmp, "crlf.txt")
    with open(crlf, "wb") as f:
        f.write(b"\xef\xbb\xbf0 0  3 0 1.6  0 0 0.9\r\n1 5  0 3 1.6  0 0 0.9\r\n")
    r = run(fvv, "render", session, "--path", crlf, "--out", os.path.join(tmp, "crlf"), "--size", "64x48",
            "--samples", "1")
    check(r.returncode == 0, f"a path file with a byte-order mark and CR LF renders: {r.stderr.strip()[-300:]}")

    # Catches: a .glb that cannot be written reported as written (tinygltf's binary writer does
    # not check its stream), and --gltf M.GLB written as JSON text.
    r = run(fvv, "model", "export", "--gltf", os.path.join(tmp, "no_such_folder", "m.glb"))
    check(r.returncode == 1 and "no_such_folder" in r.stderr and "wrote" not in r.stderr,
          f"an unwritable .glb is an error: {r.stderr.strip()}")
    upper = os.path.join(tmp, "M.GLB")
    r = run(fvv, "model", "export", "--gltf", upper)
    check(r.returncode == 0 and open(upper, "rb").read(4) == b"glTF", f"M.GLB is binary glTF: {r.stderr.strip()}")
    r = run(fvv, "model", "export", "--gltf", os.path.join(tmp, "m.txt"))
    check(r.returncode == 2 and ".glb" in r.stderr, f"--gltf m.txt is refused: {r.stderr.strip()}")

    # Catches: a session folder whose name holds '@' read as SESSION@X,Y, and --count 0 blamed
    # on --first.
    at = os.path.join(tmp, "take@studio2")
    shutil.copytree(os.path.join(session, "texture"), at)
    r = run(fvv, "render", session, "--add", at, "--out", os.path.join(tmp, "at"), "--size", "64x48",
            "--fps", "1", "--samples", "1")
    check(r.returncode == 0, f"--add of a folder named with '@': {r.stderr.strip()[-300:]}")
    r = run(fvv, "export", session, "--camera", "cam0", "--format", "png", "--out", os.path.join(tmp, "ex"),
            "--count", "0")
    check(r.returncode == 2 and "--count" in r.stderr, f"--count 0 is named: {r.stderr.strip()}")


def main():
    ap = arg_parser()
    a = ap.parse_args()
    if shutil.which("ffprobe") is None:
        print("SKIP: ffprobe (ffmpeg) is not installed")
        return 77
    with tempfile.TemporaryDirectory() as tmp:
        session = os.path.join(tmp, "walk")
        r = run(a.fvv, "sim", "render", "--motion", "builtin", "--out", session, "--frames", "12", "--close-views", "0")
        if not check(r.returncode == 0, f"sim render: {r.stderr[-800:]}"):
            return finish("render")
        write_true_shape(session)
        r = run(a.fvv, "silhouettes", session, "--no-contact-sheet")
        check(r.returncode == 0, f"silhouettes: {r.stderr[-500:]}")
        if test_package_and_video(a.fvv, session, tmp):
            test_leave_one_out(a.fvv, session, tmp)
            test_composite(a.fvv, session, tmp)
            test_bad_input(a.fvv, session, tmp)
    return finish("render")


if __name__ == "__main__":
    sys.exit(main())
