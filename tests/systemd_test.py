#!/usr/bin/env python3
"""The systemd integration: the units pass `systemd-analyze verify`, and fvv-captured speaks the
sd_notify protocol (READY=1 once it can record, STATUS= lines, WATCHDOG=1, STOPPING=1) to a
notification socket of the test's own. Each case states the fault it catches.
"""
import json
import os
import random
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from testlib import arg_parser, check, finish  # noqa: E402

SOURCE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


# Catches: a unit with an unknown key, a bad value or a section typo (systemd ignores them with
# a warning, so a hardening line could silently do nothing): verify must print nothing at all.
def test_verify(fvv, captured, tmp):
    if shutil.which("systemd-analyze") is None:
        print("SKIP verify: no systemd-analyze", file=sys.stderr)
        return
    for unit in ("fvv-captured.service", "fvv-process@.service"):
        with open(os.path.join(SOURCE, "systemd", unit)) as f:
            text = f.read()
        # The units name the installed binaries; point them at this build's.
        text = text.replace("/usr/bin/fvv-captured", os.path.abspath(captured))
        text = text.replace("/usr/bin/fvv ", os.path.abspath(fvv) + " ")
        path = os.path.join(tmp, unit)
        with open(path, "w") as f:
            f.write(text)
        r = subprocess.run(["systemd-analyze", "verify", path], capture_output=True, text=True)
        out = (r.stdout + r.stderr).strip()
        check(r.returncode == 0 and out == "", f"systemd-analyze verify {unit}: {out}")


# Catches: READY=1 sent before the cameras are open (systemd would report the service up while
# it cannot record), no watchdog pings (systemd would kill a healthy daemon), no STATUS= for a
# take, no STOPPING=1 on SIGTERM.
def test_notify(captured, tmp):
    sock_path = os.path.join(tmp, "notify.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(sock_path)
    sock.settimeout(0.2)
    port = random.randint(20000, 60000)
    root = os.path.join(tmp, "rec")
    cfg = os.path.join(tmp, "d.toml")
    with open(cfg, "w") as f:
        f.write(f"""[daemon]
name = "notify-host"
recording_root = "{root}"
[api]
bind = "127.0.0.1"
port = {port}
[trigger]
backend = "sim"
role = "generator"
rate_hz = 30
[[cameras]]
id = "cam0"
backend = "sim"
pixel_format = "mono8"
width = 320
height = 240
fps = 30
exposure_us = 5000
""")
    env = dict(os.environ, NOTIFY_SOCKET=sock_path, WATCHDOG_USEC="1000000")
    p = subprocess.Popen([captured, "--config", cfg], env=env, stderr=subprocess.PIPE, text=True)
    messages = []

    def drain(seconds):
        end = time.time() + seconds
        while time.time() < end:
            try:
                messages.append(sock.recv(4096).decode())
            except socket.timeout:
                pass

    try:
        drain(1.5)
        ready = [m for m in messages if "READY=1" in m]
        check(len(ready) == 1 and "STATUS=idle: 1 cameras open" in ready[0], f"READY=1 with a status: {messages[:3]}")
        # The API is up when READY=1 says so.
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/v1/status", timeout=5) as r:
            check(json.load(r)["state"] == "idle", "READY means the API answers")
        check(sum("WATCHDOG=1" in m for m in messages) >= 5, f"watchdog pings: {sum('WATCHDOG=1' in m for m in messages)}")
        req = urllib.request.Request(f"http://127.0.0.1:{port}/v1/takes", data=b'{"session": "n1"}', method="POST")
        urllib.request.urlopen(req, timeout=5).close()
        drain(0.6)
        check(any("STATUS=recording n1" in m for m in messages), "STATUS= names the take")
        p.send_signal(signal.SIGTERM)
        p.wait(timeout=20)
        drain(0.3)
        check(any("STOPPING=1" in m for m in messages), "STOPPING=1 on SIGTERM")
        check(p.returncode == 0, f"exit 0 after SIGTERM ({p.returncode})")
    finally:
        if p.poll() is None:
            p.kill()
        p.communicate()
        sock.close()


def main():
    ap = arg_parser(__doc__, captured_required=True)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="fvv_systemd_") as tmp:
        test_verify(args.fvv, args.captured, tmp)
        test_notify(args.captured, tmp)
    return finish("systemd")


if __name__ == "__main__":
    sys.exit(main())
