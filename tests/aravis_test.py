#!/usr/bin/env python3
"""fvv-captured with the aravis backend against real GigE Vision peers (arv-fake-gv-camera-0.8).

Aravis discovery broadcasts on every interface, so everything here runs inside a network
namespace of its own (the script re-runs itself under `unshare -n`); the cameras listen on
127.0.0.1 and 127.0.0.2 of that namespace's loopback. Each case states the fault it catches.
"""
import json
import os
import shutil
import socket
import struct
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from testlib import arg_parser, check, finish  # noqa: E402
SKIP = 77


def config(folder, root, seconds_fps=30, trigger_source="Off"):
    text = f"""[daemon]
name = "gv-host"
recording_root = "{root}"
[trigger]
backend = "sim"
role = "generator"
rate_hz = {seconds_fps}
[recording]
buffer_pool_mb = 128
o_direct = false
"""
    for cid, addr, fmt in (("gv0", "127.0.0.1", "mono8"), ("gv1", "127.0.0.2", "bayer_rggb8")):
        text += f"""
[[cameras]]
id = "{cid}"
backend = "aravis"
address = "{addr}"
trigger_source = "{trigger_source}"
pixel_format = "{fmt}"
width = 640
height = 480
fps = {seconds_fps}
exposure_us = 5000
"""
    path = os.path.join(folder, "gv.toml")
    with open(path, "w") as f:
        f.write(text)
    return path


def start_fake(addr, serial):
    return subprocess.Popen(["arv-fake-gv-camera-0.8", "-i", addr, "-s", serial],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def wait_answering(addrs, timeout=15.0):
    """Waits until a GigE Vision device answers a GVCP READREG (register 0, the version) on UDP
    3956 at each address (in this test's own network namespace), instead of guessing how long a
    fake camera takes to start. Returns whether all did."""
    deadline = time.monotonic() + timeout
    for addr in addrs:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.settimeout(0.2)
            while True:
                # GVCP header: key 0x42, flags (ack wanted), READREG_CMD 0x0080, length, req_id.
                s.sendto(struct.pack(">BBHHHI", 0x42, 0x01, 0x0080, 4, 1, 0), (addr, 3956))
                try:
                    data, _ = s.recvfrom(64)
                    if len(data) >= 8 and struct.unpack(">H", data[2:4])[0] == 0x0081:
                        break
                except (socket.timeout, ConnectionRefusedError):
                    pass
                if time.monotonic() > deadline:
                    return False
                time.sleep(0.05)
    return True


def gaps_inside(log):
    """Missing pulse ranges between the log's own first and last frame. (Free-running cameras
    count frames on their own clocks, so where their first and last frames fall against the
    host's pulses differs by a frame or two from camera to camera; a gap inside is a lost frame.)"""
    return [r for r in log["missing"] if r[0] > log["first_trigger"] and r[1] < log["last_trigger"]]


def inspect_take(fvv, session):
    r = subprocess.run([fvv, "inspect", session, "--json"], capture_output=True, text=True)
    check(r.returncode == 0, f"fvv inspect {session}: {r.stderr}")
    if r.returncode != 0:
        return {}
    return {c["id"]: c for c in json.loads(r.stdout)["logs"]["take"]["cameras"]}


# Catches: frames lost between two real GigE Vision cameras and the disk over a long take (the
# stream's buffers not recycled, frame ids misread, a writer that falls behind): 20 s of two
# 640x480 cameras at 30 fps (each camera's 16 stream buffers go round 37 times; `--seconds` for
# a soak) must arrive without a lost frame and with no gap in either log.
def test_long_take(fvv, captured, tmp, seconds):
    fakes = [start_fake("127.0.0.1", "FVV-GV0"), start_fake("127.0.0.2", "FVV-GV1")]
    try:
        if not check(wait_answering(["127.0.0.1", "127.0.0.2"]), "the fake cameras answer GVCP"):
            return
        cfg = config(tmp, os.path.join(tmp, "rec"))
        os.makedirs(os.path.join(tmp, "rec"))
        r = subprocess.run([captured, "--config", cfg, "--record", str(seconds), "--session", "gv", "--json"],
                           capture_output=True, text=True, timeout=seconds + 60)
        if not check(r.returncode == 0, f"the take exits 0: {r.stderr[-1500:]}"):
            return
        rep = json.loads(r.stdout)
        logs = inspect_take(fvv, os.path.join(tmp, "rec", "gv"))
        for cid in ("gv0", "gv1"):
            c = rep["cameras"][cid]
            check(c["dropped"] == 0 and c["lost_by_camera"] == 0 and c["disconnects"] == 0,
                  f"{cid}: nothing dropped or lost ({c['dropped']}, {c['lost_by_camera']}, {c['disconnects']})")
            # The fake runs on its own clock: about 30 fps, and on until every camera has the
            # host's last pulse.
            check(abs(c["frames"] - 30 * seconds) <= 10 + 0.01 * 30 * seconds,
                  f"{cid}: {c['frames']} frames in {seconds} s at 30 fps")
            log = logs.get(cid)
            if check(log is not None, f"{cid}: a take log"):
                check(gaps_inside(log) == [] and log["bad_record_count"] == 0,
                      f"{cid}: no gap in the log ({log['missing_count']} missing: {log['missing'][:5]}, frames {log['first_trigger']}..{log['last_trigger']})")
                check(log["frames"] == c["frames"], f"{cid}: the log holds what the daemon reports")
        print(f"aravis long take: {rep['cameras']['gv0']['frames']} and {rep['cameras']['gv1']['frames']}"
              f" frames in {seconds} s", file=sys.stderr)
    finally:
        for f in fakes:
            f.kill()
            f.wait()


# Catches: a daemon that hangs, dies or stops the other camera when one camera disappears, or
# that never picks the camera up again: the second fake camera is killed 1 s into a 12 s take
# and restarted 3 s later. The first camera must record every frame; the second must be reported
# disconnected, its outage reported as missing pulses, and frames recorded again after it returns.
def test_camera_disappears(fvv, captured, tmp):
    fake0 = start_fake("127.0.0.1", "FVV-GV0")
    fake1 = start_fake("127.0.0.2", "FVV-GV1")
    try:
        if not check(wait_answering(["127.0.0.1", "127.0.0.2"]), "the fake cameras answer GVCP"):
            return
        root = os.path.join(tmp, "rec2")
        os.makedirs(root)
        cfg = config(tmp, root)
        p = subprocess.Popen([captured, "--config", cfg, "--record", "12", "--session", "gone", "--json"],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        # gv1 goes 1 s into the take itself (its log growing), not at a fixed time after the
        # daemon's start: the preflight before it takes about 3 s, more on a busy machine.
        log1 = os.path.join(root, "gone", "gv1.frames")
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and p.poll() is None and \
                not (os.path.exists(log1) and os.path.getsize(log1) > 65536):
            time.sleep(0.05)
        time.sleep(1.0)
        fake1.kill()
        fake1.wait()
        time.sleep(3.0)
        fake1 = start_fake("127.0.0.2", "FVV-GV1")
        out, err = p.communicate(timeout=60)
        if not check(p.returncode == 0, f"the take with a vanishing camera exits 0: {err[-1500:]}"):
            return
        rep = json.loads(out)
        c0, c1 = rep["cameras"]["gv0"], rep["cameras"]["gv1"]
        # Free-running cameras count frames on their own clock, so the first and the last few
        # pulses of the host's trigger may have no frame (the camera's first frame can come a
        # pulse or two after the take starts); what matters is no gap while gv1 is gone.
        check(all(k < 10 or k >= rep["triggers"] - 10 for k in c0["missing_pulses"]),
              f"gv0 records on while gv1 is gone (missing {c0['missing_pulses'][:10]})")
        check(c0["disconnects"] == 0, "gv0 never disconnected")
        check(c1["disconnects"] >= 1, f"gv1's disappearance is reported ({c1['disconnects']} disconnects)")
        check(len(c1["missing_pulses"]) >= 30, f"gv1's outage is reported as missing pulses ({len(c1['missing_pulses'])})")
        check("stopped answering" in err and "is back" in err, f"the log says it went and came back: {err[-1500:]}")
        logs = inspect_take(fvv, os.path.join(root, "gone"))
        if "gv0" in logs:
            check(gaps_inside(logs["gv0"]) == [], f"gv0's log has no gap ({logs['gv0']['missing'][:5]})")
        if "gv1" in logs:
            check(logs["gv1"]["last_trigger"] >= rep["triggers"] - 30,
                  f"gv1 records again after it returns (last pulse {logs['gv1']['last_trigger']} of {rep['triggers']})")
    finally:
        for f in (fake0, fake1):
            f.kill()
            f.wait()


def main():
    ap = arg_parser(__doc__, captured_required=True)
    ap.add_argument("--seconds", type=float, default=20)
    args = ap.parse_args()
    if shutil.which("arv-fake-gv-camera-0.8") is None:
        print("SKIP: arv-fake-gv-camera-0.8 is not installed (apt-get install aravis-tools)", file=sys.stderr)
        return SKIP
    if os.environ.get("FVV_IN_NETNS") != "1":
        # Into a network namespace of our own: nothing Aravis sends can leave it.
        cmd = ["unshare", "-n", "sh", "-c",
               'ip link set lo up && ip addr add 127.0.0.2/8 dev lo && exec "$@"', "sh",
               sys.executable] + sys.argv
        env = dict(os.environ, FVV_IN_NETNS="1")
        r = subprocess.run(cmd, env=env)
        if r.returncode == 126 or r.returncode == 127:
            print("SKIP: cannot make a network namespace here (unshare -n needs root)", file=sys.stderr)
            return SKIP
        return r.returncode
    with tempfile.TemporaryDirectory(prefix="fvv_aravis_") as tmp:
        test_camera_disappears(args.fvv, args.captured, tmp)
        test_long_take(args.fvv, args.captured, tmp, args.seconds)
    return finish("aravis")


if __name__ == "__main__":
    sys.exit(main())
