#!/usr/bin/env python3
"""fvv-captured against GStreamer's aravissrc on the same Aravis fake GigE camera, as a table.

Both record 640x480 Mono8 from one `arv-fake-gv-camera-0.8` streaming at --fps for --seconds, to
files in the same folder, one after the other; reported: frames written, frames per second,
frames lost (fvv-captured counts frame-id gaps; GStreamer does not say), CPU seconds.
Everything runs inside a network namespace of its own (re-runs itself under `unshare -n`).

  python3 bench/aravis_vs_gst.py --captured build/release/daemon/fvv-captured [--fps 300] [--seconds 10]
"""
import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time


def cpu_of_children():
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--captured", required=True)
    ap.add_argument("--fps", type=float, default=300)
    ap.add_argument("--seconds", type=float, default=10)
    args = ap.parse_args()
    if os.environ.get("FVV_IN_NETNS") != "1":
        cmd = ["unshare", "-n", "sh", "-c", 'ip link set lo up && exec "$@"', "sh", sys.executable] + sys.argv
        return subprocess.run(cmd, env=dict(os.environ, FVV_IN_NETNS="1")).returncode
    w, h = 640, 480
    fake = subprocess.Popen(["arv-fake-gv-camera-0.8", "-i", "127.0.0.1", "-s", "BENCH"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    time.sleep(1.0)
    rows = []
    try:
        with tempfile.TemporaryDirectory(prefix="fvv_gst_", dir=os.environ.get("TMPDIR", "/tmp")) as tmp:
            cfg = os.path.join(tmp, "d.toml")
            with open(cfg, "w") as f:
                f.write(f'[daemon]\nname = "bench"\nrecording_root = "{tmp}/rec"\n'
                        f'[trigger]\nbackend = "sim"\nrole = "generator"\nrate_hz = {args.fps}\n'
                        '[recording]\nbuffer_pool_mb = 256\no_direct = false\n'
                        f'[[cameras]]\nid = "gv"\nbackend = "aravis"\naddress = "127.0.0.1"\n'
                        f'trigger_source = "Off"\npixel_format = "mono8"\nwidth = {w}\nheight = {h}\n'
                        f'fps = {args.fps}\nexposure_us = 1000\n')
            c0, t0 = cpu_of_children(), time.time()
            r = subprocess.run([args.captured, "--config", cfg, "--record", str(args.seconds), "--session", "b",
                                "--json", "--no-preflight"], capture_output=True, text=True)
            wall, cpu = time.time() - t0, cpu_of_children() - c0
            rep = json.loads(r.stdout)["cameras"]["gv"] if r.returncode == 0 else {"frames": 0, "lost_by_camera": -1}
            rows.append(("fvv-captured (frame log)", rep["frames"], args.seconds, rep["lost_by_camera"], cpu, wall))

            n = int(args.fps * args.seconds)
            out = os.path.join(tmp, "gst.raw")
            c0, t0 = cpu_of_children(), time.time()
            g = subprocess.run(["gst-launch-1.0", "-q", "aravissrc", "camera-name=127.0.0.1", f"num-buffers={n}",
                                f"features=AcquisitionFrameRate={args.fps} ExposureTimeAbs=1000", "!",
                                f"video/x-raw,format=GRAY8,width={w},height={h}", "!", "filesink",
                                f"location={out}"], capture_output=True, text=True)
            wall, cpu = time.time() - t0, cpu_of_children() - c0
            frames = os.path.getsize(out) // (w * h) if os.path.exists(out) else 0
            rows.append(("gst-launch aravissrc ! filesink", frames, wall, None, cpu, wall))
            if g.returncode != 0:
                print("gst-launch failed:", g.stderr[-500:], file=sys.stderr)
    finally:
        fake.kill()
        fake.wait()
    print(f"\nAravis fake GigE camera, {w}x{h} Mono8 at {args.fps:.0f} fps for {args.seconds:.0f} s, loopback\n")
    print("| recorder | frames | frames/s | lost (frame ids) | CPU s | CPU s per 100 MB |")
    print("|---|---|---|---|---|---|")
    for name, frames, secs, lost, cpu, wall in rows:
        mb = frames * w * h / 1e6
        print(f"| {name} | {frames} | {frames / secs:.1f} | {'-' if lost is None else lost} | {cpu:.2f} |"
              f" {cpu / mb * 100 if mb else 0:.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
