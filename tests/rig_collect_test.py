#!/usr/bin/env python3
"""`fvv rig collect` against hosts that answer wrongly: fake capture daemons on loopback (a small
HTTP server in this script, one port per host), each listing a session in a way a broken or
hostile host could. Everything stays on 127.0.0.1. Each case states the fault it catches.
"""
import http.server
import json
import os
import random
import subprocess
import sys
import tempfile
import threading

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from testlib import arg_parser, check, finish, sim_daemon_config, wait_for_port  # noqa: E402


def crc32c(data):
    table = []
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ 0x82F63B78 if c & 1 else c >> 1
        table.append(c)
    crc = 0xFFFFFFFF
    for b in data:
        crc = table[(crc ^ b) & 0xFF] ^ (crc >> 8)
    return crc ^ 0xFFFFFFFF


BODY = b"frames"


def listing(paths, bytes_field=None):
    files = [{"path": p, "bytes": len(BODY) if bytes_field is None else bytes_field, "crc32c": crc32c(BODY)}
             for p in paths]
    return {"session": {"id": "t1", "state": "complete"}, "files": files}


def serve(answer):
    """A fake host: GET /v1/sessions/t1 answers `answer` (a dict), every file is BODY."""
    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self):
            if self.path.startswith("/v1/sessions/t1/files/"):
                body = BODY
            elif self.path.startswith("/v1/sessions/t1"):
                body = json.dumps(answer).encode()
            else:
                self.send_response(404)
                self.end_headers()
                return
            self.send_response(200)
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

        def log_message(self, *a):
            pass

    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    return srv


# Catches: a host's listing that writes outside the collected session (an absolute path, "..",
# the hosts/ folder of another host's session.json), a listing of the wrong shape that aborts
# the coordinator (one bad host must fail alone), and two hosts delivering the same file (one
# camera id on two hosts) silently overwriting each other.
def test_hostile_listings(fvv, tmp):
    out = os.path.join(tmp, "out")
    victim = os.path.join(tmp, "victim")
    answers = {
        "abs": listing([victim + "_abs"]),
        "dotdot": listing(["../../victim_rel"]),
        "hosts": listing(["hosts/other/session.json"]),
        "shape": listing(["cam9.frames"], bytes_field="6"),
        "nofiles": {"session": {"state": "complete"}},
        "twin1": listing(["cam0.frames"]),
        "twin2": listing(["cam0.frames"]),
    }
    servers = {name: serve(a) for name, a in answers.items()}
    rig = os.path.join(tmp, "rig.toml")
    with open(rig, "w") as f:
        f.write('[rig]\nname = "hostile"\ntrigger_host = "abs"\n')
        for i, (name, srv) in enumerate(servers.items()):
            f.write(f'[[hosts]]\nname = "{name}"\naddress = "127.0.0.1"\nport = {srv.server_address[1]}\n'
                    f'cameras = ["c{i}"]\n')
    try:
        r = subprocess.run([fvv, "rig", "collect", "--rig", rig, "--session", "t1", "--out", out, "--json",
                            "--process", "none"], capture_output=True, text=True, timeout=120)
    finally:
        for srv in servers.values():
            srv.shutdown()
    check(r.returncode == 1, f"collect fails (exit 1, not an abort): {r.returncode} {r.stderr[-600:]}")
    try:
        doc = json.loads(r.stdout)
    except ValueError:
        doc = None
    if not check(doc is not None, f"one JSON document on stdout: {r.stdout[:300]}"):
        return
    hosts = doc["hosts"]
    for name in ("abs", "dotdot", "hosts", "shape", "nofiles"):
        check(not hosts[name]["ok"], f"host {name} fails: {hosts[name]}")
    check("not a session file" in hosts["abs"].get("error", ""), f"the path is named: {hosts['abs']}")
    check("cannot read" in hosts["shape"].get("error", ""), f"the malformed answer is named: {hosts['shape']}")
    twins = [hosts["twin1"]["ok"], hosts["twin2"]["ok"]]
    check(sorted(twins) == [False, True], f"of two hosts listing cam0.frames one delivers it: {twins}")
    failed = [h for h in ("twin1", "twin2") if not hosts[h]["ok"]]
    if failed:
        check("delivers too" in hosts[failed[0]]["error"], f"the clash is named: {hosts[failed[0]]}")
    check(not os.path.exists(victim + "_abs"), "nothing written at the absolute path")
    check(not os.path.exists(os.path.join(tmp, "victim_rel")) and not os.path.exists(os.path.join(out, "..", "victim_rel")),
          "nothing written above the output folder")
    check(not os.path.exists(os.path.join(out, "t1", "hosts", "other")), "nothing written for another host")

    # Catches: an invalid --session that ends in a JSON library's message instead of naming it.
    r = subprocess.run([fvv, "rig", "collect", "--rig", rig, "--session", "../x", "--out", out],
                       capture_output=True, text=True, timeout=60)
    check(r.returncode != 0 and "--session" in r.stderr and "json" not in r.stderr.lower(),
          f"a bad --session is named: {r.stderr[-300:]}")


# Catches: a host session holding an empty file (a log a crash left before its header) that no
# collect could ever finish (the empty file was never created locally, its checksum failed, and
# the host's other, intact logs were not fetched), and a collected log that cannot be read
# reported as a complete take ("ok": true, "next: fvv process").
def test_damaged_host_session(fvv, captured, tmp):
    root = os.path.join(tmp, "host_rec")
    port = random.randint(20000, 60000)
    cfg = sim_daemon_config(os.path.join(tmp, "host.toml"), "h1", root, port,
                            cameras=[("cam0", "mono8", 160, 120), ("cam1", "mono8", 160, 120), ("cam2", "mono8", 160, 120)])
    r = subprocess.run([captured, "--config", cfg, "--record", "1", "--session", "t2", "--no-preflight"],
                       capture_output=True, text=True, timeout=60)
    if not check(r.returncode == 0, f"a take to damage: {r.stderr[-300:]}"):
        return
    os.truncate(os.path.join(root, "t2", "cam1.frames"), 0)
    with open(os.path.join(root, "t2", "cam2.frames"), "r+b") as f:
        f.seek(20)  # inside the file header: the log cannot be read at all
        b = f.read(1)
        f.seek(20)
        f.write(bytes([b[0] ^ 0xFF]))
    rig = os.path.join(tmp, "rig1.toml")
    with open(rig, "w") as f:
        f.write(f'[rig]\nname = "r1"\ntrigger_host = "h1"\n[[hosts]]\nname = "h1"\naddress = "127.0.0.1"\n'
                f'port = {port}\ncameras = ["cam0", "cam1", "cam2"]\n')
    d = subprocess.Popen([captured, "--config", cfg], stderr=subprocess.DEVNULL)
    try:
        wait_for_port(port)
        out = os.path.join(tmp, "collected")
        r = subprocess.run([fvv, "rig", "collect", "--rig", rig, "--session", "t2", "--out", out, "--json",
                            "--process", "none"], capture_output=True, text=True, timeout=120)
    finally:
        d.terminate()
        d.wait(timeout=20)
    doc = json.loads(r.stdout) if r.stdout.strip() else {}
    got = os.path.join(out, "t2")
    check(os.path.getsize(os.path.join(got, "cam0.frames")) == os.path.getsize(os.path.join(root, "t2", "cam0.frames")),
          "the intact log is collected")
    check(os.path.exists(os.path.join(got, "cam1.frames")) and os.path.getsize(os.path.join(got, "cam1.frames")) == 0,
          "the empty file is collected as it is")
    check(doc.get("ok") is False and "unreadable" in str(doc.get("missing", {}).get("cam2", "")),
          f"the unreadable log is named and the take is not ok: {doc.get('missing')} {r.stderr[-300:]}")


def main():
    args = arg_parser(__doc__, captured_required=True).parse_args()
    with tempfile.TemporaryDirectory(prefix="fvv_rigcollect_") as tmp:
        test_hostile_listings(os.path.abspath(args.fvv), tmp)
        test_damaged_host_session(os.path.abspath(args.fvv), os.path.abspath(args.captured), tmp)
    return finish("rig collect")


if __name__ == "__main__":
    sys.exit(main())
