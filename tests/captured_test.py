#!/usr/bin/env python3
"""fvv-captured end to end: takes on the sim trigger with sim cameras, recorded to disk.

Each case states the fault it catches. Run by CTest with --fvv, --captured and --data.
"""
import json
import os
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from testlib import arg_parser, check, finish, sim_daemon_config  # noqa: E402


def write_config(folder, root, cams, rate, pool_mb=64, o_direct=False):
    recording = f"[recording]\nbuffer_pool_mb = {pool_mb}\no_direct = {'true' if o_direct else 'false'}"
    return sim_daemon_config(os.path.join(folder, "daemon.toml"), "test-host", root, cameras=cams,
                             rate=rate, recording=recording)


def run(cmd, **kw):
    return subprocess.run(cmd, capture_output=True, text=True, **kw)


def inspect(fvv, session):
    r = run([fvv, "inspect", session, "--json"])
    check(r.returncode == 0, f"fvv inspect {session} exits 0: {r.stderr}")
    return json.loads(r.stdout) if r.returncode == 0 else None


def take_logs(doc):
    return {c["id"]: c for c in doc["logs"]["take"]["cameras"]}


# Catches: a preflight that lets a take start that cannot fit on the disk (it would end aborted
# halfway), or that refuses without saying which check failed and by how much.
def test_preflight_refuses(captured, tmp):
    mnt = os.path.join(tmp, "tiny")
    os.makedirs(mnt)
    if run(["mount", "-t", "tmpfs", "-o", "size=64m", "tmpfs", mnt]).returncode != 0:
        print("SKIP preflight: cannot mount a tmpfs here (needs root)", file=sys.stderr)
        return
    try:
        cfg = write_config(tmp, mnt, [("cam0", "mono8", 640, 480), ("cam1", "mono8", 640, 480)], 30)
        r = run([captured, "--config", cfg, "--record", "60", "--session", "nofit"], timeout=60)
        check(r.returncode == 1 and "refusing to record" in r.stderr and "disk_space" in r.stderr
              and "FAIL" in r.stderr, f"a take that cannot fit is refused before it starts: {r.stderr[-800:]}")
        check(not os.path.exists(os.path.join(mnt, "nofit")), "no session is created for a refused take")
        # Catches: a bad session id found only after the preflight (a second of cameras and disk),
        # and as a runtime error (exit 1) where the docs say 2 for bad arguments.
        r = run([captured, "--config", cfg, "--record", "1", "--session", "a b"], timeout=60)
        check(r.returncode == 2 and "--session" in r.stderr and "preflight" not in r.stderr,
              f"a bad --session is refused before the preflight, exit 2: {r.returncode} {r.stderr[-400:]}")
        r = run([captured, "--config", cfg, "--record", "1", "--session", "fits"], timeout=60)
        check(r.returncode == 0 and "preflight cameras" in r.stderr and "ok" in r.stderr,
              f"a take that fits passes every check: {r.stderr[-800:]}")
    finally:
        run(["umount", mnt])


# Catches: a sim camera that does not record the simulated studio it is given (wrong camera's
# frames, frames out of step with the pulses, altered pixels): two cameras playing back a session
# of `fvv sim render` must record, for every pulse k, exactly take frame k mod N of that camera.
def test_studio_playback(fvv, captured, tmp):
    studio = os.path.join(tmp, "studio")
    r = run([fvv, "sim", "render", "--out", studio, "--cameras", "2", "--size", "160x120", "--frames", "4",
             "--close-views", "0"])
    if not check(r.returncode == 0, f"a small simulated session: {r.stderr[-500:]}"):
        return
    root = os.path.join(tmp, "rec")
    os.makedirs(root)
    cfg = write_config(tmp, root, [("cam0", "rgb8", 160, 120), ("cam1", "rgb8", 160, 120)], 15)
    with open(cfg) as f:
        text = f.read()
    text = text.replace('backend = "sim"\npixel_format', f'backend = "sim"\nsession = "{studio}"\npixel_format')
    with open(cfg, "w") as f:
        f.write(text)
    r = run([captured, "--config", cfg, "--record", "2", "--session", "play", "--no-preflight"])
    if not check(r.returncode == 0, f"recording the simulated studio: {r.stderr[-500:]}"):
        return
    for cam in ("cam0", "cam1"):
        src, rec = os.path.join(tmp, "src-" + cam), os.path.join(tmp, "rec-" + cam)
        run([fvv, "export", studio, "--camera", cam, "--format", "ppm", "--out", src])
        run([fvv, "export", os.path.join(root, "play"), "--camera", cam, "--format", "ppm", "--out", rec])
        n = len(os.listdir(src))
        r = run([fvv, "inspect", os.path.join(root, "play"), "--json"])
        logs = {c["id"]: c for c in json.loads(r.stdout)["logs"]["take"]["cameras"]}
        first = logs[cam]["first_trigger"]
        recorded = sorted(os.listdir(rec))
        check(len(recorded) >= 25, f"{cam}: {len(recorded)} frames recorded")
        same = 0
        for k, name in enumerate(recorded):
            with open(os.path.join(rec, name), "rb") as a, \
                 open(os.path.join(src, f"{(first + k) % n:06d}.ppm"), "rb") as b:
                same += a.read() == b.read()
        check(same == len(recorded), f"{cam}: every recorded frame is the studio's frame of its pulse ({same} of {len(recorded)})")
    bad = cfg.replace(".toml", "-bad.toml")
    with open(bad, "w") as f:
        f.write(text.replace("width = 160", "width = 320", 1))
    r = run([captured, "--config", bad, "--record", "1", "--no-preflight"])
    check(r.returncode == 1 and "the config says" in r.stderr, f"a session of another size is refused: {r.stderr[-300:]}")


# Catches: a config checker that accepts a bad file, or one whose error does not name the key;
# a daemon that silently does nothing when asked for a mode it does not have.
def test_check(captured, tmp, source_dir):
    r = run([captured, "--config", os.path.join(source_dir, "examples", "daemon-sim.toml"), "--check"])
    check(r.returncode == 0 and "OK" in r.stderr, f"--check of the sim example: {r.stderr}")
    bad = os.path.join(tmp, "bad.toml")
    with open(bad, "w") as f:
        f.write('[daemon]\nname = "x"\nrecording_root = "/tmp"\n[trigger]\nbackend = "sim"\n'
                'role = "generator"\nrate_hz = 30\n[[cameras]]\nid = "c0"\nbackend = "sim"\n'
                'pixel_format = "mono8"\nwidth = 320\nheight = 240\nfps = 30\nexposre_us = 1\n')
    r = run([captured, "--config", bad, "--check"])
    check(r.returncode == 1 and "exposre_us" in r.stderr, f"--check names the unknown key: {r.stderr}")
    r = run([captured, "--config", bad])
    check(r.returncode != 0 and "error" in r.stderr, "a config error is reported without --check too")


# Catches: frames lost or duplicated between the trigger, the cameras and the disk over a long
# take (a pool that leaks buffers, a writer that falls behind, a pulse counter that drifts): a
# 20-second take of two 640x480 cameras at 30 fps (1,200 frames against a 64 MiB pool of 218
# frame buffers: a writer that failed to return one buffer in five frames would run it dry;
# `--seconds` for a longer soak, which finds slower leaks) must hold every pulse on both
# cameras, and fvv inspect must find no gap.
def test_long_take(fvv, captured, tmp, seconds):
    root = os.path.join(tmp, "rec")
    os.makedirs(root)
    cfg = write_config(tmp, root, [("cam0", "bayer_rggb8", 640, 480), ("cam1", "mono8", 640, 480)], 30)
    t0 = time.time()
    r = run([captured, "--config", cfg, "--record", str(seconds), "--session", "long", "--json"])
    wall = time.time() - t0
    if not check(r.returncode == 0, f"{seconds} s take exits 0: {r.stderr[-2000:]}"):
        return
    rep = json.loads(r.stdout)
    triggers = rep["triggers"]
    # The first pulse comes 50-150 ms after the take's start and --record ends at the first
    # 100 ms step past the time: up to 5 pulses either way, more with a late stop under load.
    check(abs(triggers - 30 * seconds) <= 8, f"about {30 * seconds} pulses in {seconds} s, got {triggers}")
    for cid in ("cam0", "cam1"):
        c = rep["cameras"][cid]
        check(c["frames"] == triggers, f"{cid}: {c['frames']} frames for {triggers} pulses")
        check(c["dropped"] == 0 and c["lost_by_camera"] == 0, f"{cid}: nothing dropped ({c})")
        check(c["missing_pulses"] == [], f"{cid}: no missing pulse")
    doc = inspect(fvv, os.path.join(root, "long"))
    if doc:
        check(doc["state"] == "complete", f"session complete, not {doc['state']}")
        for cid, log in take_logs(doc).items():
            check(log["frames"] == triggers and log["missing_count"] == 0 and log["bad_record_count"] == 0,
                  f"inspect {cid}: {log['frames']} frames, {log['missing_count']} missing")
            check(log["last_trigger"] - log["first_trigger"] + 1 == triggers, f"inspect {cid}: contiguous")
            check(not log["index"]["rebuilt"], f"inspect {cid}: the log was closed with its index")
    print(f"long take: {triggers} pulses on 2 cameras in {wall:.1f} s, max queue {rep['max_queued']}"
          f" of {rep['buffers']} buffers, trigger jitter mean {rep['trigger_jitter_mean_us']:.0f} us"
          f" max {rep['trigger_jitter_max_us']:.0f} us", file=sys.stderr)


# Catches: pulses the line did not carry that go unreported, or are reported under the wrong
# index: the sim trigger leaves out pulses 0, 1, 5 and 17; both cameras must report exactly
# those (the take's first pulses too: the take starts at the trigger's first pulse, not at the
# first frame a camera got), and fvv inspect must find the gaps inside the logs.
def test_missing_pulses(fvv, captured, tmp):
    root = os.path.join(tmp, "miss")
    os.makedirs(root)
    cfg = write_config(tmp, root, [("cam0", "mono8", 320, 240), ("cam1", "rgb8", 320, 240)], 30)
    r = run([captured, "--config", cfg, "--record", "1.5", "--session", "gaps", "--json",
             "--sim-missing-pulses", "0", "1", "5", "17"])
    if not check(r.returncode == 0, f"take with missing pulses exits 0: {r.stderr}"):
        return
    rep = json.loads(r.stdout)
    for cid in ("cam0", "cam1"):
        c = rep["cameras"][cid]
        check(c["missing_pulses"] == [0, 1, 5, 17], f"{cid}: the four left-out pulses reported, got {c['missing_pulses']}")
        check(rep["triggers"] == c["frames"] + 4, f"{cid}: the take's {rep['triggers']} pulses are its "
              f"{c['frames']} frames and the 4 missing")
    check(rep["trigger_missing"] == [0, 1, 5, 17], f"the trigger reports pulses 0, 1, 5 and 17, got {rep['trigger_missing']}")
    doc = inspect(fvv, os.path.join(root, "gaps"))
    if doc:
        for cid, log in take_logs(doc).items():
            check(log["missing"] == [[5, 5], [17, 17]], f"inspect {cid}: gaps at 5 and 17, got {log['missing']}")


def start_take(captured, cfg, root, session, min_bytes):
    """A 60 s take in the background, returned once cam0's log holds `min_bytes` (or after 20 s)."""
    p = subprocess.Popen([captured, "--config", cfg, "--record", "60", "--session", session],
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    log0 = os.path.join(root, session, "cam0.frames")
    deadline = time.time() + 20
    while time.time() < deadline and (not os.path.exists(log0) or os.path.getsize(log0) < min_bytes):
        time.sleep(0.1)
    return p


# Catches: a daemon restarted after a crash (systemd does) that leaves the crashed take in state
# "recording" with no index, uncollectable until a person runs fvv recover; and two daemons on
# one recording root (each would write into the other's sessions, and the start-up recovery
# would cut the other's live take).
def test_restart_recovers(fvv, captured, tmp):
    root = os.path.join(tmp, "restart")
    os.makedirs(root)
    cfg = write_config(tmp, root, [("cam0", "mono8", 320, 240), ("cam1", "mono8", 320, 240)], 30)
    p = start_take(captured, cfg, root, "crashed", 40 * 320 * 240)
    r = run([captured, "--config", cfg, "--record", "1", "--session", "second"])
    check(r.returncode != 0 and "another fvv-captured" in r.stderr,
          f"a second daemon on the same root is refused: {r.stderr[-300:]}")
    p.send_signal(signal.SIGKILL)
    p.wait()
    r = run([captured, "--config", cfg, "--record", "1", "--session", "next", "--json"])
    check(r.returncode == 0 and "crashed" in r.stderr and "recovered" in r.stderr,
          f"the restarted daemon says it recovered the crashed take: {r.stderr[-400:]}")
    doc = inspect(fvv, os.path.join(root, "crashed"))
    if doc:
        check(doc["state"] == "recovered", f"the crashed take is marked recovered: {doc['state']}")
        for cid, log in take_logs(doc).items():
            check(log["frames"] >= 30 and not log["index"]["rebuilt"], f"{cid}: {log['frames']} frames, indexed again")
        check(not os.path.exists(os.path.join(root, "crashed", ".fvv-reserve")), "its reserve file is gone")


# Catches: a crash that loses frames that were on disk, or a recovery that keeps torn records:
# the daemon is killed with SIGKILL mid-take; fvv recover must keep exactly the frames a
# scanning reader finds intact, mark the session recovered, and change nothing when run again.
def test_kill_and_recover(fvv, captured, tmp):
    root = os.path.join(tmp, "crash")
    os.makedirs(root)
    cfg = write_config(tmp, root, [("cam0", "mono8", 640, 480), ("cam1", "mono8", 640, 480)], 30)
    p = start_take(captured, cfg, root, "crash", 20 * 640 * 480)
    time.sleep(0.7)
    p.send_signal(signal.SIGKILL)
    p.wait()
    session = os.path.join(root, "crash")
    before = inspect(fvv, session)
    if not before:
        return
    check(before["state"] == "recording", f"a killed take is still 'recording', not {before['state']}")
    scanned = {cid: log["frames"] for cid, log in take_logs(before).items()}
    check(all(n >= 20 for n in scanned.values()), f"frames reached the disk before the kill: {scanned}")
    # Catches: a session marked "recovered" (so never tried again) although a log could not be,
    # with the other cameras' counts left at 0: a copy whose cam1 log is cut inside its file
    # header, recovered, must stay "recording", name the log, and count cam0 as scanned.
    cut = os.path.join(root, "crash_cut")
    shutil.copytree(session, cut)
    os.truncate(os.path.join(cut, "cam1.frames"), 60)
    r = run([fvv, "recover", cut, "--json"])
    part = json.loads(r.stdout) if r.stdout.strip() else {}
    with open(os.path.join(cut, "session.json")) as f:
        cut_info = json.load(f)
    check(r.returncode == 1 and part.get("state") == "recording" and "could not be recovered" in r.stderr and
          cut_info["state"] == "recording" and cut_info["counts"]["cameras"]["cam0"]["frames"] == scanned["cam0"],
          f"a log that cannot be recovered keeps the session recording, cam0 counted: {part.get('state')} "
          f"{cut_info['counts']} {r.stderr[-300:]}")
    shutil.rmtree(cut)
    r = run([fvv, "recover", session, "--json"])
    if not check(r.returncode == 0, f"fvv recover exits 0: {r.stderr}"):
        return
    rep = json.loads(r.stdout)
    check(rep["state"] == "recovered", "the session is marked recovered")
    after = inspect(fvv, session)
    if after:
        check(after["state"] == "recovered", "session.json says recovered")
        for cid, log in take_logs(after).items():
            check(log["frames"] == scanned[cid], f"{cid}: {log['frames']} frames kept of {scanned[cid]} intact")
            check(log["bad_record_count"] == 0 and log["tail_garbage_bytes"] == 0 and not log["index"]["rebuilt"],
                  f"{cid}: whole again after recover ({log['index']}, {log['tail_garbage_bytes']} tail bytes)")
            # The kill cuts each log at its own last flush (0.2 s old, the recorder's flush_after,
            # or as old as a sync its writer was in, which a loaded disk can stretch): a shorter
            # log's tail counts as missing, but nothing inside it.
            inside = [m for m in log["missing"] if m[0] <= log["last_trigger"]]
            check(not inside, f"{cid}: no gap inside what was recorded: {log['missing']}")
            check(log["missing_count"] <= 30, f"{cid}: at most 1 s of its tail lost in the kill: "
                  f"{log['missing_count']} pulses")
            check(after["counts"]["cameras"][cid]["frames"] == scanned[cid], f"{cid}: counts updated")
    again = run([fvv, "recover", session, "--json"])
    check(again.returncode == 0 and json.loads(again.stdout)["changed"] is False, "recover twice changes nothing")
    # Every frame reads back: export them all.
    out = os.path.join(tmp, "export")
    r = run([fvv, "export", session, "--camera", "cam0", "--format", "ppm", "--out", out])
    check(r.returncode == 0 and len(os.listdir(out)) == scanned["cam0"], f"every kept frame exports: {r.stderr}")


# Catches: a full disk that crashes the daemon, hangs it, leaves a session nothing can read, or
# is reported vaguely: on a 64 MB tmpfs the take must stop with an error naming the full disk,
# session.json must say aborted, and every frame written before must be readable.
def test_full_disk(fvv, captured, tmp):
    mnt = os.path.join(tmp, "small")
    os.makedirs(mnt)
    if run(["mount", "-t", "tmpfs", "-o", "size=64m", "tmpfs", mnt]).returncode != 0:
        print("SKIP full disk: cannot mount a tmpfs here (needs root)", file=sys.stderr)
        return
    try:
        cfg = write_config(tmp, mnt, [("cam0", "mono8", 640, 480), ("cam1", "mono8", 640, 480)], 30)
        # Without the preflight (which would refuse: 30 s do not fit) the take runs into the wall.
        r = run([captured, "--config", cfg, "--record", "30", "--session", "full", "--json",
                 "--no-preflight"], timeout=60)
        check(r.returncode == 1, f"a full disk fails the take (exit {r.returncode})")
        check(("disk is full" in r.stderr or "space" in r.stderr.lower()) and "aborted" in r.stderr,
              f"the error names the full disk: {r.stderr[-800:]}")
        doc = inspect(fvv, os.path.join(mnt, "full"))
        if doc:
            check(doc["state"] == "aborted", f"session aborted, not {doc['state']}")
            for cid, log in take_logs(doc).items():
                check(log["frames"] > 10 and log["bad_record_count"] == 0,
                      f"{cid}: the frames before the full disk are readable ({log['frames']})")
    finally:
        run(["umount", mnt])
    # Catches: a disk that another writer fills mid-take (not the daemon's own writes, which its
    # free-space check stops in time): the logs' last flushes used the reserve meant for
    # session.json, which then still said "recording" with zero counts while the report said
    # "aborted"; and a start refused for want of space leaving an empty "aborted" session.
    if run(["mount", "-t", "tmpfs", "-o", "size=64m", "tmpfs", mnt]).returncode != 0:
        return
    try:
        cfg = write_config(tmp, mnt, [("cam0", "mono8", 640, 480), ("cam1", "mono8", 640, 480)], 30)
        p = subprocess.Popen([captured, "--config", cfg, "--record", "20", "--session", "filled", "--json",
                              "--no-preflight"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        # The take must be running (its logs growing) before the disk fills: a start refused
        # for space is the other case, below.
        started = os.path.join(mnt, "filled", "cam0.frames")
        deadline = time.time() + 20
        while time.time() < deadline and not (os.path.exists(started) and os.path.getsize(started) > (1 << 20)):
            time.sleep(0.05)
        try:
            with open(os.path.join(mnt, "filler"), "wb") as f:
                while True:
                    f.write(b"\0" * (1 << 16))
        except OSError:
            pass
        out, err = p.communicate(timeout=60)
        report = json.loads(out) if out.strip() else {}
        doc = inspect(fvv, os.path.join(mnt, "filled"))
        if doc:
            check(doc["state"] == report.get("state") == "aborted",
                  f"session.json says what the report says: {doc['state']} / {report.get('state')}: {err[-300:]}")
            for cid, log in take_logs(doc).items():
                check(report.get("cameras", {}).get(cid, {}).get("frames") == log["frames"],
                      f"{cid}: the report's {report.get('cameras', {}).get(cid, {}).get('frames')} frames are "
                      f"the {log['frames']} on disk")
        r = run([captured, "--config", cfg, "--record", "1", "--session", "nospace", "--no-preflight"], timeout=30)
        check(r.returncode != 0 and "MiB free" in r.stderr and not os.path.exists(os.path.join(mnt, "nospace")),
              f"a start refused for space leaves no session: {r.stderr[-300:]}")
    finally:
        run(["umount", mnt])


def limit_file_size(nbytes):
    """For preexec_fn: the child's largest file is `nbytes` (ulimit -f, systemd's LimitFSIZE).
    (subprocess gives the child SIGXFSZ at its default, killing, as systemd starts a service.)"""
    def apply():
        resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, resource.getrlimit(resource.RLIMIT_FSIZE)[1]))
    return apply


# Catches: a take that runs into the largest file allowed (a FAT32 disk's 4 GiB, LimitFSIZE):
# the preflight must refuse it, naming the camera, the limit and what to do; a take that runs on
# toward it anyway (no preflight, or an open-ended take) must end before it, aborted, naming the
# limit, with every log closed whole (its index written, no cut record) and counted as on the
# disk; and where a file does hit the limit the daemon must not be killed by SIGXFSZ (no
# session.json, no report) but report "File too large".
def test_file_size_limit(fvv, captured, tmp):
    root = os.path.join(tmp, "rec")
    os.makedirs(root)
    cfg = write_config(tmp, root, [("cam0", "mono8", 640, 480), ("cam1", "mono8", 320, 240)], 30)
    r = subprocess.run([captured, "--config", cfg, "--record", "10", "--session", "toobig"],
                       capture_output=True, text=True, timeout=60, preexec_fn=limit_file_size(32 << 20))
    check(r.returncode == 1 and "file_size" in r.stderr and "FAIL" in r.stderr and "camera 'cam0'" in r.stderr
          and "RLIMIT_FSIZE" in r.stderr and "LimitFSIZE=infinity" in r.stderr,
          f"a take past the largest file is refused by the preflight, saying to raise the limit: {r.stderr[-800:]}")
    check(not os.path.exists(os.path.join(root, "toobig")), "no session is created for a refused take")
    # 48 MiB: cam0 writes 9.2 MB/s; the take ends about a second of frames before the limit.
    r = subprocess.run([captured, "--config", cfg, "--record", "10", "--session", "cut", "--json",
                        "--no-preflight"], capture_output=True, text=True, timeout=60,
                       preexec_fn=limit_file_size(48 << 20))
    check(r.returncode == 1 and "camera 'cam0'" in r.stderr and "RLIMIT_FSIZE" in r.stderr
          and "the take was ended before it" in r.stderr and "File too large" not in r.stderr,
          f"the take ends before the limit, naming it (exit {r.returncode}): {r.stderr[-800:]}")
    report = json.loads(r.stdout) if r.stdout.strip() else {}
    doc = inspect(fvv, os.path.join(root, "cut"))
    if doc:
        check(doc["state"] == report.get("state") == "aborted",
              f"session.json and the report say aborted: {doc['state']} / {report.get('state')}")
        logs = take_logs(doc)
        # 48 MiB hold 163 frames of 640x480: 1 s of them (30) and the pool's queue are the margin.
        check(100 <= logs["cam0"]["frames"] <= 163, f"cam0 recorded up to near the limit: {logs['cam0']['frames']}")
        for cid, log in logs.items():
            check(log["bad_record_count"] == 0 and log["index"]["used"],
                  f"{cid}: the log is closed whole (index written, no cut record): {log['index']}")
            check(report.get("cameras", {}).get(cid, {}).get("frames") == log["frames"],
                  f"{cid}: the report's frames are those on the disk ({log['frames']})")
    # 256 KiB: the take's first files hit the limit (the 1 MiB reserve): an error, not SIGXFSZ.
    r = subprocess.run([captured, "--config", cfg, "--record", "10", "--session", "tiny", "--no-preflight"],
                       capture_output=True, text=True, timeout=60, preexec_fn=limit_file_size(256 << 10))
    check(r.returncode == 1 and "File too large" in r.stderr,
          f"a file at the limit is an error, the daemon not killed (exit {r.returncode}): {r.stderr[-800:]}")


def main():
    ap = arg_parser(__doc__, captured_required=True)
    ap.add_argument("--seconds", type=float, default=20)
    args = ap.parse_args()
    source_dir = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    with tempfile.TemporaryDirectory(prefix="fvv_captured_") as tmp:
        for name, fn in [("check", lambda d: test_check(args.captured, d, source_dir)),
                         ("missing", lambda d: test_missing_pulses(args.fvv, args.captured, d)),
                         ("crash", lambda d: test_kill_and_recover(args.fvv, args.captured, d)),
                         ("restart", lambda d: test_restart_recovers(args.fvv, args.captured, d)),
                         ("full", lambda d: test_full_disk(args.fvv, args.captured, d)),
                         ("preflight", lambda d: test_preflight_refuses(args.captured, d)),
                         ("file_size", lambda d: test_file_size_limit(args.fvv, args.captured, d)),
                         ("studio", lambda d: test_studio_playback(args.fvv, args.captured, d)),
                         ("long", lambda d: test_long_take(args.fvv, args.captured, d, args.seconds))]:
            d = os.path.join(tmp, name)
            os.makedirs(d)
            fn(d)
    return finish("fvv-captured")


if __name__ == "__main__":
    sys.exit(main())
