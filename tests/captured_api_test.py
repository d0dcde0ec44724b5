#!/usr/bin/env python3
"""fvv-captured as a service: the HTTP control API, the status page, tokens and hostile input.

The daemon runs on loopback with sim cameras. Each case states the fault it catches.
"""
import hashlib
import http.client
import json
import os
import random
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from testlib import arg_parser, check, finish  # noqa: E402


def write_config(folder, port, token_file=None, bind="127.0.0.1"):
    root = os.path.join(folder, "rec")
    os.makedirs(root, exist_ok=True)
    text = f"""[daemon]
name = "api-host"
recording_root = "{root}"
[api]
bind = "{bind}"
port = {port}
"""
    if token_file:
        text += f'token_file = "{token_file}"\n'
    text += """[trigger]
backend = "sim"
role = "generator"
rate_hz = 30
[recording]
buffer_pool_mb = 32
o_direct = false
"""
    for cid, fmt in (("cam0", "bayer_rggb8"), ("cam1", "mono8")):
        text += f"""[[cameras]]
id = "{cid}"
backend = "sim"
pixel_format = "{fmt}"
width = 320
height = 240
fps = 30
exposure_us = 5000
"""
    path = os.path.join(folder, f"api-{port}.toml")
    with open(path, "w") as f:
        f.write(text)
    return path, root


class Daemon:
    def __init__(self, captured, folder, token_file=None):
        for _ in range(20):
            self.port = random.randint(20000, 60000)
            self.config, self.root = write_config(folder, self.port, token_file)
            self.proc = subprocess.Popen([captured, "--config", self.config],
                                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            deadline = time.time() + 10
            while time.time() < deadline and self.proc.poll() is None:
                try:
                    socket.create_connection(("127.0.0.1", self.port), timeout=0.2).close()
                    return
                except OSError:
                    time.sleep(0.05)
            if self.proc.poll() is None:
                self.proc.kill()
            err = self.proc.communicate()[1]
            if "cannot listen" not in err:
                raise RuntimeError("fvv-captured did not start: " + err)
        raise RuntimeError("no free port")

    def request(self, method, path, body=None, headers=None, timeout=10):
        c = http.client.HTTPConnection("127.0.0.1", self.port, timeout=timeout)
        c.request(method, path, body=body, headers=headers or {})
        r = c.getresponse()
        data = r.read()
        c.close()
        return r.status, dict(r.getheaders()), data

    def json(self, method, path, body=None, headers=None):
        status, _, data = self.request(method, path, body, headers)
        try:
            return status, json.loads(data)
        except ValueError:
            return status, None

    def stop(self):
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            out, err = self.proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, err = self.proc.communicate()
        return self.proc.returncode, err


# Catches: an API that cannot run a take end to end, reports counts that disagree with the logs,
# serves files wrongly (a Range request that returns the wrong bytes would corrupt a resumed
# collection), has no live preview or metrics, or loses the take on SIGTERM.
def test_take_through_the_api(captured, tmp):
    d = Daemon(captured, tmp)
    try:
        s, st = d.json("GET", "/v1/status")
        check(s == 200 and st["state"] == "idle" and [c["id"] for c in st["cameras"]] == ["cam0", "cam1"],
              f"status before a take: {s} {st}")
        # The preflight: what fits passes every check; a day does not fit on this disk (412, naming it).
        s, pf = d.json("POST", "/v1/preflight", json.dumps({"seconds": 10}))
        check(s == 200 and pf["ok"] and all(pf[k]["ok"] for k in ("disk_space", "write_speed", "trigger", "cameras")),
              f"preflight of 10 s: {s} {pf}")
        check(s == 200 and pf["cameras"]["frames"]["cam0"] >= 24, f"the cameras streamed in the preflight: {pf}")
        # Catches: a preflight that holds the host for its 3 s (status, metrics and the systemd
        # watchdog's main loop all wait on it; six at once kept the watchdog silent for 10 s), and
        # two preflights or a take and a preflight at once on the same cameras.
        first = {}
        th = threading.Thread(target=lambda: first.update(r=d.json("POST", "/v1/preflight", json.dumps({"seconds": 10}))))
        th.start()
        # (Bounds with room for a loaded machine: the fault held every request for the whole 3 s.)
        running, waited, deadline = False, 0.0, time.time() + 5.0
        while time.time() < deadline and not running:  # until the preflight has begun
            t0 = time.time()
            s, mid = d.json("GET", "/v1/status")
            waited = max(waited, time.time() - t0)
            running = s == 200 and mid.get("preflight_running") is True
            time.sleep(0.05)
        check(running and waited < 2.0,
              f"status answers during a preflight (slowest {waited:.2f} s; seen running: {running})")
        s, body = d.json("POST", "/v1/preflight", json.dumps({"seconds": 10}))
        check(s == 409 and "another preflight" in body.get("error", ""), f"a second preflight at once is 409: {s} {body}")
        s, body = d.json("POST", "/v1/takes", json.dumps({"session": "during"}))
        check(s == 409 and "preflight" in body.get("error", ""), f"a take during a preflight is 409: {s} {body}")
        th.join(timeout=30)
        check(first.get("r", (0,))[0] == 200, f"the first preflight passes: {first.get('r')}")
        s, pf = d.json("POST", "/v1/preflight", json.dumps({"seconds": 86400 * 10}))
        check(s == 400, f"a preflight beyond a day is 400: {s}")
        s, pf = d.json("POST", "/v1/preflight", json.dumps({"seconds": 86400}))
        free = st["disk_free_bytes"]
        if free < 86400 * 2 * 320 * 240 * 30:
            check(s == 412 and not pf["disk_space"]["ok"] and "MB are free" in pf["error"],
                  f"a day of recording does not fit: {s} {pf}")
        s, body = d.json("POST", "/v1/takes", json.dumps({"session": "api1"}), {"Content-Type": "application/json"})
        check(s == 201 and body == {"session": "api1", "state": "recording"}, f"start: {s} {body}")
        s, body = d.json("POST", "/v1/takes", json.dumps({"session": "api2"}))
        check(s == 409 and "api1" in body["error"], f"a second take while one runs is 409 naming it: {s} {body}")
        time.sleep(2.0)
        s, st = d.json("GET", "/v1/status")
        check(st["state"] == "recording" and all(c["frames"] > 30 for c in st["cameras"]),
              f"frames counted live: {[c['frames'] for c in st['cameras']]}")
        # Catches: logs never synced during a take (a power cut loses the kernel's 30 s of
        # writeback) or syncs an operator cannot see: every camera's log synced (sync_after 1 s)
        # within 10 s, status and /metrics saying how far.
        deadline = time.time() + 10
        cams = st.get("cameras", [])
        while not (cams and all(c["synced_frames"] > 0 for c in cams)) and time.time() < deadline:
            time.sleep(0.1)
            s, st = d.json("GET", "/v1/status")
            cams = st.get("cameras", []) if s == 200 else []
        check(cams and all(c["syncs"] >= 1 and 0 < c["synced_frames"] <= c["frames"] for c in cams),
              f"the logs are synced during the take: {[(c['syncs'], c['synced_frames']) for c in cams]}")
        s, _, metrics = d.request("GET", "/metrics")
        text = metrics.decode()
        check(s == 200 and 'fvv_camera_frames_total{host="api-host",camera="cam0"}' in text
              and "# TYPE fvv_recorder_queue_depth gauge" in text
              and 'fvv_camera_synced_frames_total{host="api-host",camera="cam1"}' in text,
              f"Prometheus metrics: {text[:300]}")
        for cam in ("cam0", "cam1"):
            s, h, jpg = d.request("GET", f"/v1/cameras/{cam}/preview.jpg")
            check(s == 200 and h.get("Content-Type") == "image/jpeg" and jpg[:2] == b"\xff\xd8" and len(jpg) > 1000,
                  f"{cam} preview JPEG ({s}, {len(jpg)} bytes)")
        s, rep = d.json("POST", "/v1/takes/stop")
        check(s == 200 and rep["state"] == "complete", f"stop: {s} {rep and rep.get('state')}")
        for cam in ("cam0", "cam1"):
            c = rep["cameras"][cam]
            check(c["frames"] == rep["triggers"] and c["missing_pulses"] == [] and c["dropped"] == 0,
                  f"{cam}: every pulse ({c['frames']} of {rep['triggers']})")
            check(c.get("syncs", 0) >= 1, f"{cam}: the report counts the take's syncs: {c.get('syncs')}")
        s, body = d.json("POST", "/v1/takes/stop")
        check(s == 404, f"stop with no take is 404: {s}")
        s, lst = d.json("GET", "/v1/sessions")
        check(s == 200 and {"id": "api1", "state": "complete", "triggers": rep["triggers"]} in lst["sessions"],
              f"session list: {lst}")
        s, one = d.json("GET", "/v1/sessions/api1")
        files = {f["path"]: f["bytes"] for f in one["files"]} if s == 200 else {}
        check("cam0.frames" in files and "session.json" in files and not any(p.startswith(".") for p in files),
              f"session files: {files}")
        path = os.path.join(d.root, "api1", "cam0.frames")
        with open(path, "rb") as f:
            whole = f.read()
        s, _, got = d.request("GET", "/v1/sessions/api1/files/cam0.frames")
        check(s == 200 and hashlib.sha256(got).digest() == hashlib.sha256(whole).digest(),
              f"whole-file download equals the file ({s}, {len(got)} of {len(whole)} bytes)")
        s, h, part = d.request("GET", "/v1/sessions/api1/files/cam0.frames", headers={"Range": "bytes=1000-1999"})
        check(s == 206 and part == whole[1000:2000], f"Range request: {s}, {len(part)} bytes")
        tail = len(whole) - 500
        s, h, part = d.request("GET", "/v1/sessions/api1/files/cam0.frames", headers={"Range": f"bytes={tail}-"})
        check(s == 206 and part == whole[tail:], f"open-ended Range: {s}, {len(part)} bytes")
        # A start past the end (cpp-httplib alone answers 206 with a length it cannot send), or
        # several ranges: 416. An end past the file is clamped, a suffix range is the tail.
        for rng in (f"bytes={len(whole)}-", f"bytes={len(whole) + 10**9}-", "bytes=0-9,20-29"):
            s, h, _ = d.request("GET", "/v1/sessions/api1/files/cam0.frames", headers={"Range": rng})
            check(s == 416 and h.get("Content-Range") == f"bytes */{len(whole)}",
                  f"Range {rng} past the end or several is 416: {s} {h.get('Content-Range')}")
        s, h, part = d.request("GET", "/v1/sessions/api1/files/cam0.frames",
                               headers={"Range": f"bytes={tail}-{len(whole) + 1000}"})
        check(s == 206 and part == whole[tail:], f"an end past the file is clamped: {s}, {len(part)} bytes")
        s, h, part = d.request("GET", "/v1/sessions/api1/files/cam0.frames", headers={"Range": "bytes=-300"})
        check(s == 206 and part == whole[-300:], f"a suffix range is the last bytes: {s}, {len(part)} bytes")
        # SIGTERM in the middle of a take: the take ends cleanly, the daemon exits 0.
        d.json("POST", "/v1/takes", json.dumps({"session": "api3"}))
        time.sleep(1.0)
    finally:
        rc, err = d.stop()
    check(rc == 0, f"SIGTERM exits 0: {rc} {err[-500:]}")
    with open(os.path.join(d.root, "api3", "session.json")) as f:
        check(json.load(f)["state"] == "complete", "a take running at SIGTERM is complete")


# Catches: hostile requests that crash the daemon, hang it, or reach files outside the recording
# root: oversized bodies, bad JSON, session names and file paths with "..", a client that sends
# its request a byte at a time (slowloris); afterwards the daemon still answers.
def test_hostile_input(captured, tmp):
    d = Daemon(captured, tmp)
    try:
        s, _, _ = d.request("POST", "/v1/takes", body=b"x" * (200 * 1024))
        check(s == 413, f"a 200 KiB body is 413: {s}")
        s, body = d.json("POST", "/v1/takes", "{not json")
        check(s == 400 and "JSON" in body["error"], f"bad JSON is 400: {s} {body}")
        s, body = d.json("POST", "/v1/takes", json.dumps({"session": "../../etc"}))
        check(s == 400, f"a session name with .. is 400: {s} {body}")
        s, body = d.json("POST", "/v1/takes", json.dumps({"session": 42}))
        check(s == 400, f"a non-string session is 400: {s}")
        for path in ["/v1/sessions/..%2F..%2Fetc", "/v1/sessions/x/files/..%2F..%2Fetc%2Fpasswd",
                     "/v1/sessions/x/files/../../session.json", "/v1/sessions/%2e%2e/files/passwd"]:
            s, _, data = d.request("GET", path)
            check(s in (400, 404) and b"root:" not in data, f"{path} is refused: {s}")
        # A chunked body is refused before it is read (the 64 KiB limit only sees Content-Length):
        # 200 MiB streamed in chunks used to be read whole into memory.
        sock = socket.create_connection(("127.0.0.1", d.port))
        sock.sendall(b"POST /v1/takes HTTP/1.1\r\nHost: x\r\nTransfer-Encoding: chunked\r\n\r\n"
                     b"10000\r\n" + b"x" * 0x10000 + b"\r\n")
        sock.settimeout(10)
        answer = b""
        try:
            while b"\r\n\r\n" not in answer:
                chunk = sock.recv(4096)
                if not chunk:
                    break
                answer += chunk
        except (socket.timeout, ConnectionResetError):
            pass
        sock.close()
        check(answer.startswith(b"HTTP/1.1 411"), f"a chunked body is 411: {answer[:40]!r}")
        # Slowloris: a request that never finishes is cut off.
        sock = socket.create_connection(("127.0.0.1", d.port))
        sock.sendall(b"GET /v1/status HTTP/1.1\r\nHost: x\r\n")
        sock.settimeout(15)
        t0 = time.time()
        try:
            while sock.recv(4096):
                pass
            closed = True
        except socket.timeout:
            closed = False
        check(closed and time.time() - t0 < 12, f"a stalled request is dropped ({time.time() - t0:.1f} s)")
        sock.close()
        s, st = d.json("GET", "/v1/status")
        check(s == 200, "the daemon still answers after all that")
    finally:
        rc, err = d.stop()
    check(rc == 0, f"exits 0: {err[-300:]}")
    check("413" in err or "400" in err, "rejections are logged")


# Catches: a token that is not enforced, a token file others can read, and a daemon that listens
# on the network without any token.
def test_tokens(captured, tmp):
    token_file = os.path.join(tmp, "token")
    with open(token_file, "w") as f:
        f.write("s3cret-token-0123456789\n")
    os.chmod(token_file, 0o600)
    d = Daemon(captured, tmp, token_file)
    try:
        s, _ = d.json("GET", "/v1/status")
        check(s == 401, f"no token: 401 ({s})")
        s, _ = d.json("GET", "/v1/status", headers={"Authorization": "Bearer wrong"})
        check(s == 401, f"wrong token: 401 ({s})")
        s, st = d.json("GET", "/v1/status", headers={"Authorization": "Bearer s3cret-token-0123456789"})
        check(s == 200 and st["host"] == "api-host", f"right token: 200 ({s})")
        s, _, _ = d.request("GET", "/metrics")
        check(s == 401, f"metrics need the token too ({s})")
        s, _, page = d.request("GET", "/")
        check(s == 200 and b"fvv-captured" in page and b"Bearer" in page, "the page loads and asks for the token")
    finally:
        d.stop()
    os.chmod(token_file, 0o644)
    cfg, _ = write_config(tmp, 1, token_file)
    r = subprocess.run([captured, "--config", cfg], capture_output=True, text=True, timeout=20)
    check(r.returncode == 1 and "chmod 600" in r.stderr, f"a world-readable token file is refused: {r.stderr}")
    cfg, _ = write_config(tmp, 1, None, bind="0.0.0.0")
    r = subprocess.run([captured, "--config", cfg], capture_output=True, text=True, timeout=20)
    check(r.returncode != 0 and "token_file" in r.stderr, f"a network bind without a token is refused: {r.stderr}")


def main():
    ap = arg_parser(__doc__, captured_required=True)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="fvv_api_") as tmp:
        for name, fn in [("take", test_take_through_the_api), ("hostile", test_hostile_input),
                         ("tokens", test_tokens)]:
            d = os.path.join(tmp, name)
            os.makedirs(d)
            fn(args.captured, d)
    return finish("fvv-captured API")


if __name__ == "__main__":
    sys.exit(main())
