#!/usr/bin/env python3
"""The rig coordinator for real: 4 fvv-captured daemons with 2 sim cameras each, one per network
namespace, joined by veth pairs to a fifth namespace where `fvv rig` runs. All traffic stays in
namespaces this test creates (10.77.x.0/24 on veth pairs), and they are deleted at the end.
Each case states the fault it catches.
"""
import json
import os
import subprocess
import sys
import tempfile
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from testlib import arg_parser, check, finish  # noqa: E402

SKIP = 77
HOSTS = 4


def sh(*args, check_rc=True):
    r = subprocess.run(list(args), capture_output=True, text=True)
    if check_rc and r.returncode != 0:
        raise RuntimeError(f"{' '.join(args)}: {r.stderr}")
    return r


class Rig:
    def __init__(self, captured, tmp):
        tag = str(os.getpid())
        self.coord = f"fvvc{tag}"
        self.hosts = [f"fvvh{i}x{tag}" for i in range(HOSTS)]
        self.tmp = tmp
        self.procs = []
        sh("ip", "netns", "add", self.coord)
        sh("ip", "netns", "exec", self.coord, "ip", "link", "set", "lo", "up")
        token = os.path.join(tmp, "token")
        with open(token, "w") as f:
            f.write("rig-test-token-1234567890\n")
        os.chmod(token, 0o600)
        rig = ['[rig]\nname = "nsrig"\ntrigger_host = "host0"\nclock_offset_warn_ms = 5.0\n']
        for i, ns in enumerate(self.hosts):
            sh("ip", "netns", "add", ns)
            sh("ip", "link", "add", f"vc{i}x{tag}"[:15], "type", "veth", "peer", "name", f"vh{i}x{tag}"[:15])
            sh("ip", "link", "set", f"vc{i}x{tag}"[:15], "netns", self.coord)
            sh("ip", "link", "set", f"vh{i}x{tag}"[:15], "netns", ns)
            sh("ip", "netns", "exec", self.coord, "ip", "addr", "add", f"10.77.{i}.1/24", "dev", f"vc{i}x{tag}"[:15])
            sh("ip", "netns", "exec", self.coord, "ip", "link", "set", f"vc{i}x{tag}"[:15], "up")
            sh("ip", "netns", "exec", ns, "ip", "addr", "add", f"10.77.{i}.2/24", "dev", f"vh{i}x{tag}"[:15])
            sh("ip", "netns", "exec", ns, "ip", "link", "set", f"vh{i}x{tag}"[:15], "up")
            sh("ip", "netns", "exec", ns, "ip", "link", "set", "lo", "up")
            cfg = os.path.join(tmp, f"host{i}.toml")
            with open(cfg, "w") as f:
                f.write(f'[daemon]\nname = "host{i}"\nrecording_root = "{tmp}/rec{i}"\n'
                        f'[api]\nbind = "10.77.{i}.2"\nport = 8700\ntoken_file = "{token}"\n'
                        '[trigger]\nbackend = "sim"\nrole = "generator"\nrate_hz = 30\n'
                        '[recording]\nbuffer_pool_mb = 32\no_direct = false\n')
                for c in (2 * i, 2 * i + 1):
                    f.write(f'[[cameras]]\nid = "cam{c}"\nbackend = "sim"\npixel_format = "mono8"\n'
                            'width = 320\nheight = 240\nfps = 30\nexposure_us = 5000\n')
            rig.append(f'[[hosts]]\nname = "host{i}"\naddress = "10.77.{i}.2"\nport = 8700\n'
                       f'token_file = "{token}"\ncameras = ["cam{2 * i}", "cam{2 * i + 1}"]\n')
            log = open(os.path.join(tmp, f"host{i}.log"), "w")
            self.procs.append(subprocess.Popen(["ip", "netns", "exec", ns, captured, "--config", cfg],
                                               stdout=log, stderr=log))
        self.rig_file = os.path.join(tmp, "rig.toml")
        with open(self.rig_file, "w") as f:
            f.write("".join(rig))
        time.sleep(1.5)

    def fvv(self, fvv, *args, timeout=120, env=None):
        r = subprocess.run(["ip", "netns", "exec", self.coord, fvv, "rig", *args, "--rig", self.rig_file, "--json"],
                           capture_output=True, text=True, timeout=timeout, env=env)
        try:
            doc = json.loads(r.stdout)
        except ValueError:
            doc = None
        return r.returncode, doc, r.stderr

    def cut(self, i):
        tag = str(os.getpid())
        sh("ip", "netns", "exec", self.hosts[i], "ip", "link", "set", f"vh{i}x{tag}"[:15], "down")

    def close(self):
        for p in self.procs:
            p.terminate()
        for p in self.procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
        for ns in self.hosts + [self.coord]:
            sh("ip", "netns", "del", ns, check_rc=False)


# Catches: hosts whose takes do not start on the same pulse (a camera's first frame must be
# pulse 0 everywhere), pulses lost on any of 8 cameras across 4 hosts, a collection that does
# not put every host's logs into one session with one session.json, and a status that misses a
# host or its cameras.
def test_full_take(rig, fvv, tmp, seconds):
    # The daemons were started 1.5 s ago: on a loaded machine one may not listen yet.
    deadline = time.time() + 20
    while True:
        rc, st, err = rig.fvv(fvv, "status")
        if (rc == 0 and st and st["all_reachable"]) or time.time() > deadline:
            break
        time.sleep(0.5)
    check(rc == 0 and st and st["all_reachable"] and len(st["hosts"]) == HOSTS, f"status of 4 hosts: {err}")
    if st:
        check(all(len(h["cameras"]) == 2 and "clock_offset_ms" in h for h in st["hosts"].values()),
              "every host's cameras and clock offset")
    # Catches: a refused preflight whose hosts' reports of every check are lost (the JSON kept
    # only the error text), or a rig armed although the hosts refused. A day does not fit here.
    rc, rep, err = rig.fvv(fvv, "record", "--session", "day", "--seconds", "86400", timeout=120)
    check(rc == 1 and rep and rep.get("stage") == "preflight" and "nothing was armed" in rep.get("error", ""),
          f"a day's take is refused by the preflight: {err[-1500:]}")
    if rep and "preflight" in rep:
        for name, h in rep["preflight"].items():
            checks = h.get("checks", {})
            check(not h["ok"] and checks.get("disk_space", {}).get("ok") is False
                  and checks["disk_space"].get("seconds") == 86400 and "write_speed" in checks
                  and "MB are free" in h.get("error", ""),
                  f"{name}: its report of every check, disk_space failed: {h}")
    rc, rep, err = rig.fvv(fvv, "record", "--session", "full", "--seconds", str(seconds), timeout=seconds + 120)
    if not check(rc == 0 and rep and rep["ok"], f"the {seconds} s take on every host: {err[-1500:]}"):
        return
    for name, h in rep["hosts"].items():
        for cam, c in h["report"]["cameras"].items():
            check(c["missing_pulses"] == [] and c["dropped"] == 0, f"{name}/{cam}: every pulse")
    out = os.path.join(tmp, "collected")
    rc, col, err = rig.fvv(fvv, "collect", "--session", "full", "--out", out)
    check(rc == 0 and col and col["ok"] and col["state"] == "complete" and col["missing"] == {},
          f"collect: every host, nothing missing: {err[-1500:]}")
    r = subprocess.run([fvv, "inspect", os.path.join(out, "full"), "--json"], capture_output=True, text=True)
    if check(r.returncode == 0, f"the collected session inspects: {r.stderr[-500:]}"):
        doc = json.loads(r.stdout)
        logs = doc["logs"]["take"]["cameras"]
        check(len(logs) == 8 and len(doc["hosts"]) == HOSTS, "8 cameras on 4 hosts in one session.json")
        expected = round(30 * seconds)
        for log in logs:
            check(log["first_trigger"] == 0 and log["missing_count"] == 0 and abs(log["frames"] - expected) <= 6,
                  f"{log['id']}: from pulse 0, no gap, {log['frames']} frames (about {expected})")
    # Resumable and checksummed: a truncated copy is completed, a corrupted one replaced.
    cam0 = os.path.join(out, "full", "cam0.frames")
    with open(cam0, "rb") as f:
        original = f.read()
    with open(cam0, "r+b") as f:
        f.truncate(len(original) // 3)
    cam2 = os.path.join(out, "full", "cam2.frames")
    with open(cam2, "r+b") as f:
        f.seek(5000)
        f.write(b"\x00" * 64)
    rc, col, err = rig.fvv(fvv, "collect", "--session", "full", "--out", out)
    with open(cam0, "rb") as f:
        check(rc == 0 and f.read() == original, "a cut copy is resumed to the same bytes")
    r = subprocess.run([fvv, "inspect", os.path.join(out, "full"), "--json"], capture_output=True, text=True)
    check(r.returncode == 0 and all(l["bad_record_count"] == 0 for l in json.loads(r.stdout)["logs"]["take"]["cameras"]),
          "a corrupted copy is fetched again (no bad records)")
    test_attach_on_collect(rig, fvv, out)
    test_hand_off(rig, fvv, tmp, out)


# Catches: a take collected without the studio's recordings of the day (the empty studio and the
# calibration targets, recorded as sessions of their own), so that the hand-off's `fvv process`
# stops at calibrate; a studio session not collected yet taken silently.
def test_attach_on_collect(rig, fvv, out):
    for studio in ("studio-bg", "studio-cal"):
        rc, rep, err = rig.fvv(fvv, "record", "--session", studio, "--seconds", "1", timeout=120)
        if not check(rc == 0 and rep and rep["ok"], f"a 1 s studio recording: {err[-800:]}"):
            return
    rc, col, err = rig.fvv(fvv, "collect", "--session", "full", "--out", out, "--background", "studio-bg",
                           "--process", "none")
    check(rc != 0 and "collect it first" in err, f"a studio session not collected yet is named: {err[-500:]}")
    for studio in ("studio-bg", "studio-cal"):
        rc, col, err = rig.fvv(fvv, "collect", "--session", studio, "--out", out, "--process", "none")
        check(rc == 0, f"collect the studio session {studio}: {err[-500:]}")
    # Twice: collecting the take again attaches again (the same logs: nothing changes, no leftovers).
    for attempt in range(2):
        rc, col, err = rig.fvv(fvv, "collect", "--session", "full", "--out", out, "--background", "studio-bg",
                               "--calibration", "studio-cal", "--init-frame", "3", "--process", "none")
        ok = rc == 0 and col and col.get("attached", {}).get("init_frame") == 3 and "process" in col
        check(ok, f"collect {attempt + 1} attaches the studio sessions and the init frame, then hands off: {err[-800:]}")
    for kind, studio in (("background", "studio-bg"), ("calibration", "studio-cal")):
        folder = os.path.join(out, "full", kind)
        check(sorted(os.listdir(folder)) == [f"cam{c}.frames" for c in range(8)], f"{kind}/: the 8 logs alone: {os.listdir(folder)}")
        for c in range(8):
            p = os.path.join(folder, f"cam{c}.frames")
            check(os.path.samefile(p, os.path.join(out, studio, f"cam{c}.frames")),
                  f"full/{kind}/cam{c}.frames is {studio}'s log")


# Catches: a complete take that is not handed to the processor, a systemd hand-off that starts
# the wrong unit (the instance must be the session id), and a background `fvv process` that does
# not run or leaves no trace (process.json, process.log).
def test_hand_off(rig, fvv, tmp, out):
    fake_bin = os.path.join(tmp, "fake-bin")
    os.makedirs(fake_bin, exist_ok=True)
    calls = os.path.join(tmp, "systemctl-calls")
    with open(os.path.join(fake_bin, "systemctl"), "w") as f:
        f.write(f"#!/bin/sh\necho \"$@\" >> {calls}\n")
    os.chmod(os.path.join(fake_bin, "systemctl"), 0o755)
    env = dict(os.environ, PATH=fake_bin + os.pathsep + os.environ["PATH"], FVV_SESSIONS_ROOT=out)
    rc, col, err = rig.fvv(fvv, "collect", "--session", "full", "--out", out, "--process", "systemd", env=env)
    started = open(calls).read().split() if os.path.exists(calls) else []
    check(rc == 0 and col and col["process"]["started"] and started == ["start", "--no-block", "fvv-process@full.service"],
          f"systemd hand-off starts fvv-process@full.service: {started} {err[-500:]}")
    env["FVV_SESSIONS_ROOT"] = os.path.join(tmp, "elsewhere")
    rc, col, err = rig.fvv(fvv, "collect", "--session", "full", "--out", out, "--process", "systemd", env=env)
    check(rc == 0 and col and not col["process"]["started"] and "not in" in col["process"]["error"],
          f"a session outside the unit's folder is not handed to systemd: {col and col.get('process')}")
    rc, col, err = rig.fvv(fvv, "collect", "--session", "full", "--out", out, "--process", "exec")
    state_file = os.path.join(out, "full", "process.json")
    deadline = time.time() + 60
    state = {}
    while time.time() < deadline:
        try:
            with open(state_file) as f:
                state = json.load(f)
            if "complete" in state:
                break
        except (OSError, ValueError):
            pass
        time.sleep(0.5)
    # The test pattern session has no calibration views: `fvv process` must stop at its first
    # stage with the reason in its log, not claim the session processed.
    check(rc == 0 and col["process"]["started"] and state.get("complete") is False and
          state.get("stages", {}).get("calibrate", {}).get("state") in ("failed", "unavailable") and
          os.path.getsize(os.path.join(out, "full", "process.log")) > 0,
          f"exec hand-off runs fvv process in the background: {state}")


# Catches: a coordinator that hangs on a host whose network goes away, merges its partial take
# silently, or lets it spoil the other hosts' takes: host2's link is cut 4 s into a 12 s take;
# the take must be reported with host2 failed, the collected session marked aborted with host2
# named, and the other 6 cameras complete.
def test_cut_link(rig, fvv, tmp):
    result = {}

    def record():
        result["r"] = rig.fvv(fvv, "record", "--session", "cut", "--seconds", "12", timeout=180)

    t0 = time.time()
    th = threading.Thread(target=record)
    th.start()
    # 4 s into the take itself: the preflight (each host writes and syncs up to 256 MB) and the
    # arming before it take 3-5 s, longer on a slow disk; cut there, the record fails otherwise.
    log = os.path.join(tmp, "rec2", "cut", "cam4.frames")
    deadline = time.time() + 60
    while time.time() < deadline and not (os.path.exists(log) and os.path.getsize(log) > 65536):
        time.sleep(0.05)
    time.sleep(4.0)
    rig.cut(2)
    th.join(timeout=200)
    rc, rep, err = result.get("r", (None, None, ""))
    elapsed = time.time() - t0
    check(rc == 1 and rep and rep.get("failed_hosts") == ["host2"], f"host2 reported failed: {err[-1500:]}")
    check(elapsed < 60, f"the coordinator did not hang on the dead host ({elapsed:.0f} s)")
    if rep:
        check("FAILED" in err and "host2" in err, "the failure is said as it happens")
        for name in ("host0", "host1", "host3"):
            check(rep["hosts"][name]["ok"], f"{name} complete")
    rc, st, err = rig.fvv(fvv, "status")
    check(rc == 1 and st and not st["hosts"]["host2"]["reachable"] and st["hosts"]["host0"]["reachable"],
          "status names the unreachable host")
    # Catches: httplib's bare "Connection" as the reason, which tells a technician nothing.
    why = st["hosts"]["host2"].get("error", "") if st else ""
    check("fvv-captured running" in why or "down or unreachable" in why or "no answer" in why,
          f"and says what to check: {why}")
    out = os.path.join(tmp, "collected")
    rc, col, err = rig.fvv(fvv, "collect", "--session", "cut", "--out", out)
    check(rc == 1 and col and col["failed_hosts"] == ["host2"] and col["state"] == "aborted",
          f"the collected take is marked aborted with host2 named: {err[-800:]}")
    with open(os.path.join(out, "cut", "rig_report.json")) as f:
        check(json.load(f)["failed_hosts"] == ["host2"], "rig_report.json names host2")
    r = subprocess.run([fvv, "inspect", os.path.join(out, "cut"), "--json"], capture_output=True, text=True)
    if check(r.returncode == 0, f"the partial session inspects: {r.stderr[-300:]}"):
        doc = json.loads(r.stdout)
        check(doc["state"] == "aborted", "session.json says aborted")
        logs = {l["id"]: l for l in doc["logs"]["take"]["cameras"]}
        check(sorted(logs) == ["cam0", "cam1", "cam2", "cam3", "cam6", "cam7"], f"the other 6 cameras: {sorted(logs)}")
        for cid, log in logs.items():
            check(log["missing_count"] == 0 and log["frames"] >= 330, f"{cid} complete ({log['frames']} frames)")


def main():
    ap = arg_parser(__doc__, captured_required=True)
    ap.add_argument("--seconds", type=float, default=20)
    args = ap.parse_args()
    if os.geteuid() != 0 or subprocess.run(["ip", "netns", "list"], capture_output=True).returncode != 0:
        print("SKIP: network namespaces need root (ip netns)", file=sys.stderr)
        return SKIP
    with tempfile.TemporaryDirectory(prefix="fvv_rig_") as tmp:
        rig = Rig(os.path.abspath(args.captured), tmp)
        try:
            test_full_take(rig, os.path.abspath(args.fvv), tmp, args.seconds)
            test_cut_link(rig, os.path.abspath(args.fvv), tmp)
        finally:
            rig.close()
    return finish("rig")


if __name__ == "__main__":
    sys.exit(main())
