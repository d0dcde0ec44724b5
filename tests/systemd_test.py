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
from testlib import arg_parser, check, finish, sim_daemon_config  # noqa: E402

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
    cfg = sim_daemon_config(os.path.join(tmp, "d.toml"), "notify-host", root, port)
    env = dict(os.environ, NOTIFY_SOCKET=sock_path, WATCHDOG_USEC="1000000")
    p = subprocess.Popen([captured, "--config", cfg], env=env, stderr=subprocess.PIPE, text=True)
    messages = []

    def drain(seconds, until=None):
        """Collects messages for `seconds`, or until one contains `until` (then at most
        `seconds`: a loaded machine may start the daemon late, but not never)."""
        end = time.time() + seconds
        while time.time() < end:
            try:
                messages.append(sock.recv(4096).decode())
                if until and until in messages[-1]:
                    return
            except socket.timeout:
                pass

    try:
        drain(20, until="READY=1")
        at_ready = len(messages)
        drain(1.5)  # 0.1 s pings: 15 expected
        ready = [m for m in messages if "READY=1" in m]
        check(len(ready) == 1 and "STATUS=idle: 1 cameras open" in ready[0], f"READY=1 with a status: {messages[:3]}")
        # The API is up when READY=1 says so.
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/v1/status", timeout=5) as r:
            check(json.load(r)["state"] == "idle", "READY means the API answers")
        pings = sum("WATCHDOG=1" in m for m in messages[at_ready:])
        check(pings >= 5, f"watchdog pings in the 1.5 s after READY: {pings}")
        req = urllib.request.Request(f"http://127.0.0.1:{port}/v1/takes", data=b'{"session": "n1"}', method="POST")
        urllib.request.urlopen(req, timeout=5).close()
        drain(10, until="STATUS=recording n1")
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


# Catches: `--check` (the unit's ExecStartPre) passing configs the daemon then always rejects,
# so that systemd restarts it every 2 s (or every take fails): a listener on a trigger that can
# only generate, a buffer pool too small for the frames, a missing token file, a sim camera's
# missing session, a recording root that cannot be written (named as the lock file before).
def test_check_refuses(captured, tmp):
    root = os.path.join(tmp, "check_root")
    cases = [
        ("listener", dict(trigger='role = "listener"'), "trigger.role"),
        ("pool", dict(recording="[recording]\nbuffer_pool_mb = 16",
                     cameras=[("cam0", "mono8", 4096, 4096)]), "buffer_pool_mb"),
        ("token", dict(api=f'token_file = "{tmp}/no_token"'), "api.token_file"),
        ("sim_session", dict(camera=f'session = "{tmp}/no_session"'), "no_session"),
    ]
    for name, kw, expect in cases:
        cfg = sim_daemon_config(os.path.join(tmp, name + ".toml"), name, root, 18000, **kw)
        r = subprocess.run([captured, "--config", cfg, "--check"], capture_output=True, text=True)
        check(r.returncode != 0 and expect in r.stderr, f"--check refuses {name}, naming {expect}: {r.stderr.strip()[-300:]}")
    blocker = os.path.join(tmp, "a_file")
    open(blocker, "w").close()
    cfg = sim_daemon_config(os.path.join(tmp, "root.toml"), "root", os.path.join(blocker, "rec"), 18000)
    for args in (["--check"], ["--record", "1", "--no-preflight"]):
        r = subprocess.run([captured, "--config", cfg] + args, capture_output=True, text=True)
        check(r.returncode != 0 and "daemon.recording_root" in r.stderr and "a_file" in r.stderr,
              f"{args[0]}: a recording root that cannot be made is named: {r.stderr.strip()[-300:]}")


# Catches: a SIGTERM while the daemon starts (systemctl stop or restart then) leaving it hung
# in cpp-httplib's accept() until SIGKILL: the server's stop() did nothing before its loop ran.
def test_stop_while_starting(captured, tmp):
    port = random.randint(20000, 60000)
    cfg = sim_daemon_config(os.path.join(tmp, "race.toml"), "race", os.path.join(tmp, "race_rec"), port)
    hung = 0
    for i in range(12):
        p = subprocess.Popen([captured, "--config", cfg], stderr=subprocess.DEVNULL)
        time.sleep(0.01 * i)
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            hung += 1
            p.kill()
            p.wait()
    check(hung == 0, f"SIGTERM during start-up: {hung} of 12 daemons hung")


# Catches: the start-up recovery of a take a crash left "recording" running before READY=1 (a
# long take's scan outlasts TimeoutStartSec, systemd kills the start and the next one begins
# again, for ever), and the recovery not happening at all in the service's mode.
def test_recovery_after_ready(captured, tmp):
    port = random.randint(20000, 60000)
    root = os.path.join(tmp, "crash_rec")
    cfg = sim_daemon_config(os.path.join(tmp, "crash.toml"), "crash", root, port)
    r = subprocess.run([captured, "--config", cfg, "--record", "1", "--no-preflight", "--session", "cut"],
                       capture_output=True, text=True)
    if not check(r.returncode == 0, f"a take to cut: {r.stderr[-300:]}"):
        return
    session = os.path.join(root, "cut")
    with open(os.path.join(session, "session.json")) as f:
        doc = json.load(f)
    doc["state"] = "recording"
    with open(os.path.join(session, "session.json"), "w") as f:
        json.dump(doc, f)
    log = os.path.join(session, "cam0.frames")
    os.truncate(log, os.path.getsize(log) - 1000)  # the index and a piece of the last record
    sock_path = os.path.join(tmp, "notify_crash.sock")
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(sock_path)
    sock.settimeout(10)
    p = subprocess.Popen([captured, "--config", cfg], env=dict(os.environ, NOTIFY_SOCKET=sock_path),
                         stderr=subprocess.PIPE, text=True)
    try:
        first = sock.recv(4096).decode()
        check("READY=1" in first, f"READY=1 first: {first}")
        state = {}
        for _ in range(100):
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/v1/status", timeout=5) as resp:
                state = json.load(resp)
            if "cut" in state.get("recovered_at_start", []):
                break
            time.sleep(0.1)
        check("cut" in state.get("recovered_at_start", []) and state.get("recovering") == [],
              f"the crashed take is recovered after READY: {state.get('recovered_at_start')} {state.get('recovering')}")
        with open(os.path.join(session, "session.json")) as f:
            check(json.load(f)["state"] == "recovered", "its session.json says recovered")
    finally:
        p.send_signal(signal.SIGTERM)
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
        p.communicate()
        sock.close()


def main():
    ap = arg_parser(__doc__, captured_required=True)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="fvv_systemd_") as tmp:
        test_verify(args.fvv, args.captured, tmp)
        test_notify(args.captured, tmp)
        test_check_refuses(args.captured, tmp)
        test_stop_while_starting(args.captured, tmp)
        test_recovery_after_ready(args.captured, tmp)
    return finish("systemd")


if __name__ == "__main__":
    sys.exit(main())
