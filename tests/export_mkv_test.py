#!/usr/bin/env python3
"""fvv export --format mkv: one lossless FFV1 video per camera log, decoded back by FFmpeg and
compared byte for byte with the stored frames. Each case states the fault it catches."""
import os
import shutil
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from testlib import arg_parser, check, finish  # noqa: E402

SKIP = 77


def netpbm_payload(path):
    with open(path, "rb") as f:
        data = f.read()
    # "P6\nW H\n255\n" then the samples
    parts = data.split(b"\n", 3)
    return parts[3]


# Catches: a video that is not lossless (a codec or pixel format that rounds), swapped colour
# channels, a wrong stride or size, frames dropped or repeated by the encoder, and a side table
# whose trigger indices do not match the frames: each camera's MKV, decoded by FFmpeg, must equal
# the stored samples of every frame exactly, and the CSV must list every frame's trigger.
def test_round_trip(fvv, captured, tmp):
    root = os.path.join(tmp, "rec")
    cfg = os.path.join(tmp, "d.toml")
    with open(cfg, "w") as f:
        f.write(f'[daemon]\nname = "mkv"\nrecording_root = "{root}"\n[trigger]\nbackend = "sim"\n'
                'role = "generator"\nrate_hz = 30\n[recording]\nbuffer_pool_mb = 16\no_direct = false\n')
        for cid, fmt in (("rgb", "rgb8"), ("bayer", "bayer_rggb8"), ("mono", "mono8")):
            f.write(f'[[cameras]]\nid = "{cid}"\nbackend = "sim"\npixel_format = "{fmt}"\n'
                    'width = 160\nheight = 120\nfps = 30\nexposure_us = 5000\n')
    r = subprocess.run([captured, "--config", cfg, "--record", "1", "--session", "s", "--no-preflight"],
                       capture_output=True, text=True)
    if not check(r.returncode == 0, f"a 1 s take to export: {r.stderr[-500:]}"):
        return
    session = os.path.join(root, "s")
    for cid, pix, bpp in (("rgb", "rgb24", 3), ("bayer", "gray", 1), ("mono", "gray", 1)):
        out = os.path.join(tmp, "take's mkv-" + cid)  # a quote and a space reach ffmpeg as they are
        r = subprocess.run([fvv, "export", session, "--camera", cid, "--format", "mkv", "--out", out],
                           capture_output=True, text=True)
        if not check(r.returncode == 0, f"{cid}: export exits 0: {r.stderr}"):
            continue
        mkv = os.path.join(out, f"{cid}-take.mkv")
        decoded = subprocess.run(["ffmpeg", "-v", "error", "-i", mkv, "-f", "rawvideo", "-pix_fmt", pix, "-"],
                                 capture_output=True).stdout
        ppm = os.path.join(tmp, "ppm-" + cid)
        subprocess.run([fvv, "export", session, "--camera", cid, "--format", "ppm", "--out", ppm],
                       capture_output=True, check=True)
        frames = sorted(os.listdir(ppm))
        stored = b"".join(netpbm_payload(os.path.join(ppm, p)) for p in frames)
        check(len(frames) >= 20, f"{cid}: {len(frames)} frames recorded")  # 26-31 in 1 s at 30 fps
        check(len(decoded) == len(frames) * 160 * 120 * bpp, f"{cid}: {len(decoded)} decoded bytes for {len(frames)} frames")
        check(decoded == stored, f"{cid}: the decoded video equals the stored samples exactly")
        with open(os.path.join(out, f"{cid}-take.csv")) as f:
            rows = f.read().strip().split("\n")
        triggers = [int(row.split(",")[1]) for row in rows[1:]]
        check(len(triggers) == len(frames) and triggers == list(range(triggers[0], triggers[0] + len(frames))),
              f"{cid}: the CSV lists every frame's trigger in order")
    r = subprocess.run([fvv, "export", session, "--camera", "nope", "--format", "mkv", "--out", tmp],
                       capture_output=True, text=True)
    check(r.returncode != 0 and "nope" in r.stderr, "an unknown camera is a clear error")


def main():
    ap = arg_parser(__doc__, captured_required=True)
    args = ap.parse_args()
    if shutil.which("ffmpeg") is None:
        print("SKIP: no ffmpeg (apt-get install ffmpeg)", file=sys.stderr)
        return SKIP
    with tempfile.TemporaryDirectory(prefix="fvv_mkv_") as tmp:
        test_round_trip(args.fvv, args.captured, tmp)
    return finish("mkv export")


if __name__ == "__main__":
    sys.exit(main())
