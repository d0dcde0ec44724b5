#!/usr/bin/env python3
"""fvv demo, the README's first command: the whole flow on the simulated studio (4 capture
daemons, the coordinator, calibration, silhouettes, tracking, texture, fly-through). Each case
states the fault it catches."""
import json
import os
import struct
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from testlib import arg_parser, check, finish  # noqa: E402


# Catches: a broken link anywhere in the chain (a stage that fails, or hands the next one
# nothing), daemons left running after the demo, a take that lost frames between the daemons and
# the collected session, and quality numbers that show a stage silently doing the wrong thing
# (loose bounds: each stage's own tests hold the tight ones).
def test_demo(fvv, tmp):
    out = os.path.join(tmp, "demo")
    r = subprocess.run([fvv, "demo", "--out", out, "--frames", "20", "--size", "640x360", "--json"],
                       capture_output=True, text=True, timeout=900)
    if not check(r.returncode == 0, f"fvv demo runs: {r.stderr[-1500:]}"):
        return
    doc = json.loads(r.stdout)
    leftover = subprocess.run(["pgrep", "-f", os.path.join(out, "rig")], capture_output=True, text=True)
    check(leftover.stdout.strip() == "", f"no capture daemon left running: {leftover.stdout}")
    take = doc["files"]["session"]
    ins = subprocess.run([fvv, "inspect", take, "--json"], capture_output=True, text=True)
    if check(ins.returncode == 0, f"the collected take inspects: {ins.stderr[-500:]}"):
        logs = json.loads(ins.stdout)["logs"]["take"]["cameras"]
        check(len(logs) == 8 and all(l["missing_count"] == 0 and l["first_trigger"] == 0 for l in logs),
              "8 cameras from pulse 0 with no pulse missing")
    cal = doc.get("calibration", {})
    check(cal and cal["max_camera_centre_error_mm"] < 30 and cal["max_rotation_error_deg"] < 0.5,
          f"calibration near the true cameras: {cal and {k: cal[k] for k in cal if k != 'report'}}")
    check(doc["silhouettes_mean_iou"] > 0.88, f"silhouettes: IoU {doc['silhouettes_mean_iou']:.3f}")
    check(doc["tracking"]["mean_mm"] < 80, f"tracking: mean joint error {doc['tracking']['mean_mm']:.1f} mm")
    psnr = doc["leave_one_out"]["results"]["eq2"]["psnr_db"]
    check(psnr > 18, f"a left-out camera's view is reproduced: {psnr:.1f} dB")
    v = subprocess.run(["ffprobe", "-v", "error", "-count_frames", "-select_streams", "v:0", "-show_entries",
                        "stream=nb_read_frames,width,height", "-of", "json", doc["files"]["fly_through"]],
                       capture_output=True, text=True)
    s = json.loads(v.stdout)["streams"][0] if v.returncode == 0 else {}
    check(s.get("width") == 640 and s.get("height") == 360 and int(s.get("nb_read_frames", 0)) > 20,
          f"the fly-through is a playable 640x360 video: {s}")
    with open(doc["files"]["contact_sheet"], "rb") as f:
        head = f.read(24)
    check(struct.unpack(">II", head[16:24]) == (1920, 720), "contact sheet: 4 input over 4 novel views")
    check(os.path.exists(doc["files"].get("calibration_check", "")), "the calibration's check picture is named and there")
    with open(doc["files"]["gltf"], "rb") as f:
        glb = f.read()
    check(glb[:4] == b"glTF", "an animated glTF of the tracked model")
    # Catches an untextured export: every segment's mesh carries the baked colours (COLOR_0), and
    # the tracked frames are its animation.
    n = struct.unpack("<I", glb[12:16])[0]
    gltf = json.loads(glb[20:20 + n])
    prims = [p for m in gltf.get("meshes", []) for p in m["primitives"]]
    check(len(prims) == 16 and all("COLOR_0" in p["attributes"] for p in prims),
          "the glTF's 16 segment meshes carry vertex colours baked from the package")
    check(len(gltf.get("animations", [])) == 1, "the glTF is animated")


# Catches: a demo that empties an --out holding a person's files (it removes its own take/,
# logs/, rig/ and studio/ before it starts), and a bad --size found only minutes later.
def test_refusals(fvv, tmp):
    out = os.path.join(tmp, "mine")
    os.makedirs(os.path.join(out, "take"))
    with open(os.path.join(out, "take", "notes.txt"), "w") as f:
        f.write("a person's file\n")
    r = subprocess.run([fvv, "demo", "--out", out], capture_output=True, text=True, timeout=60)
    check(r.returncode != 0 and "did not write" in r.stderr, f"a foreign --out is refused: {r.stderr[-300:]}")
    check(os.path.exists(os.path.join(out, "take", "notes.txt")), "and its files are kept")
    r = subprocess.run([fvv, "demo", "--out", os.path.join(tmp, "new"), "--size", "0x0"],
                       capture_output=True, text=True, timeout=60)
    check(r.returncode != 0 and "--size" in r.stderr and not os.path.exists(os.path.join(tmp, "new", "studio")),
          f"--size 0x0 is refused before any work: {r.stderr[-300:]}")
    # Catches: a flag's value out of range answered with exit 1 (an error of the work) where a
    # malformed one gets 2 (bad arguments): scripts tell the two apart by the status.
    for flags in (["--size", "abc"], ["--size", "0x10"], ["--size", "100000x20"]):
        r = subprocess.run([fvv, "sim", "render", "--motion", "builtin", "--out", os.path.join(tmp, "s"), *flags],
                           capture_output=True, text=True, timeout=60)
        check(r.returncode == 2 and flags[0] in r.stderr and not os.path.exists(os.path.join(tmp, "s")),
              f"sim render {' '.join(flags)}: exit 2 naming the flag: {r.returncode} {r.stderr.strip()[-200:]}")


def main():
    ap = arg_parser()
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        test_refusals(a.fvv, tmp)
        test_demo(a.fvv, tmp)
    return finish("demo")


if __name__ == "__main__":
    sys.exit(main())
