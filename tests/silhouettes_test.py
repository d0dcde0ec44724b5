#!/usr/bin/env python3
"""fvv silhouettes and fvv process on a simulated session, against the simulator's true masks.
Each case states the fault it catches."""
import json
import os
import shutil
import struct
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from testlib import arg_parser, check, finish, write_true_shape  # noqa: E402


def run(*args):
    return subprocess.run(list(args), capture_output=True, text=True, timeout=300)


def silhouettes(fvv, session, *extra):
    r = run(fvv, "silhouettes", session, "--json", *extra)
    try:
        return r, json.loads(r.stdout)
    except ValueError:
        return r, None


# Catches: a background model, threshold or shadow test that loses the actor or keeps the floor
# shadow (IoU against the exact true masks), a shadow test that does nothing (it must beat the
# same pipeline without it), and a result worse than OpenCV's MOG2 baseline by a wide margin.
def test_quality(fvv, session):
    r, doc = silhouettes(fvv, session, "--mog2")
    if not check(r.returncode == 0 and doc, f"fvv silhouettes runs: {r.stderr[-800:]}"):
        return
    for cam in doc["cameras"]:
        t = cam["truth"]
        check(t["mean_iou"] >= 0.88 and t["min_iou"] >= 0.8,
              f"{cam['id']}: IoU against the true masks {t['mean_iou']:.3f} (min {t['min_iou']:.3f})")
    check(doc["mean_iou"] >= doc["mean_iou_mog2"] - 0.01,
          f"at least as good as MOG2: {doc['mean_iou']:.3f} vs {doc['mean_iou_mog2']:.3f}")
    r2, no_shadow = silhouettes(fvv, session, "--no-shadows", "--no-contact-sheet")
    check(r2.returncode == 0 and no_shadow and doc["mean_iou"] > no_shadow["mean_iou"] + 0.04,
          f"the shadow test removes the floor shadow: {doc['mean_iou']:.3f} with, "
          f"{no_shadow and no_shadow['mean_iou']:.3f} without")
    # Leave the default result in place for the log checks.
    silhouettes(fvv, session)


# Catches: mask logs that do not line up with the take (a frame missing, trigger indices not
# carried over), a wrong size, and a missing picture for the technician.
def test_outputs(fvv, session):
    r = run(fvv, "inspect", session, "--json")
    if not check(r.returncode == 0, f"inspect: {r.stderr[-500:]}"):
        return
    doc = json.loads(r.stdout)
    take = {c["id"]: c for c in doc["logs"]["take"]["cameras"]}
    sil = {c["id"]: c for c in doc["logs"].get("silhouettes", {}).get("cameras", [])}
    check(set(sil) == set(take), f"one silhouette log per camera: {sorted(sil)}")
    for cid, c in sil.items():
        t = take[cid]
        check(c["frames"] == t["frames"] and c["first_trigger"] == t["first_trigger"] and
              c["last_trigger"] == t["last_trigger"], f"{cid}: the silhouettes follow the take's frames")
    png = os.path.join(session, "silhouettes", "contact_sheet.png")
    if check(os.path.exists(png), "contact sheet written"):
        with open(png, "rb") as f:
            head = f.read(24)
        w, h = struct.unpack(">II", head[16:24])
        check(head[:8] == b"\x89PNG\r\n\x1a\n" and w == 3 * 320 and h == 8 * 240,
              f"contact sheet: 3 instants x 8 cameras at 320x240 ({w}x{h})")


# Catches: a crash or a vague message on bad input, and a failed run that leaves half a log.
def test_bad_input(fvv, session, tmp):
    r = run(fvv, "silhouettes", os.path.join(tmp, "nowhere"))
    check(r.returncode == 1 and "no such session" in r.stderr, f"missing session: {r.stderr.strip()}")
    r = run(fvv, "silhouettes", session, "--lower", "10", "--upper", "5")
    check(r.returncode == 2 and "lower" in r.stderr, f"inconsistent thresholds: {r.stderr.strip()}")
    broken = os.path.join(tmp, "no-background")
    shutil.copytree(session, broken)
    shutil.rmtree(os.path.join(broken, "silhouettes"))
    os.remove(os.path.join(broken, "background", "cam3.frames"))
    r = run(fvv, "silhouettes", broken)
    check(r.returncode == 1 and "cam3" in r.stderr and "background" in r.stderr,
          f"a camera without background frames is named: {r.stderr.strip()}")
    check(not os.path.exists(os.path.join(broken, "silhouettes", "cam3.frames")),
          "no silhouette log for the camera that failed")
    # Catches: a failed run that leaves the camera's log of an earlier run beside the others'
    # new ones (the tracker would then fit masks made with other settings, or of another take).
    stale = os.path.join(tmp, "stale")
    shutil.copytree(session, stale)
    os.remove(os.path.join(stale, "background", "cam3.frames"))
    r = run(fvv, "silhouettes", stale, "--no-contact-sheet")
    check(r.returncode == 1 and not os.path.exists(os.path.join(stale, "silhouettes", "cam3.frames")),
          f"the failed camera's earlier log is removed: {r.stderr.strip()[-200:]}")


# Catches: `fvv process` that does not record its stages, runs a finished stage again (it must
# resume), or accepts a misspelt stage.
def test_process(fvv, session):
    r = run(fvv, "process", session, "--stages", "silhouettes", "--json")
    state = json.loads(r.stdout) if r.returncode == 0 else {}
    check(r.returncode == 0 and state["stages"]["silhouettes"]["state"] == "done",
          f"fvv process runs the silhouettes stage: {r.stderr[-500:]}")
    path = os.path.join(session, "process.json")
    if check(os.path.exists(path), "process.json kept on disk"):
        with open(path) as f:
            check(json.load(f)["stages"]["silhouettes"]["state"] == "done", "process.json says done")
    r = run(fvv, "process", session, "--stages", "silhouettes")
    check(r.returncode == 0 and "done before" in r.stderr, f"a finished stage is not run again: {r.stderr}")
    # Catches: a stage whose input changed since it ran (calibration.json, re-calibrated by
    # hand) taken as done: its output is of the old input.
    # A file touched but not changed (a copy that did not keep the times) is not a change.
    cal = os.path.join(session, "calibration.json")
    st = os.stat(cal)
    os.utime(cal, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    r = run(fvv, "process", session, "--stages", "silhouettes")
    check(r.returncode == 0 and "done before" in r.stderr and "changed" not in r.stderr,
          f"an input touched, not changed, runs nothing again: {r.stderr[-300:]}")
    doc = json.load(open(cal))
    doc["cameras"][0]["rms_px"] += 0.001
    with open(cal, "w") as f:
        json.dump(doc, f)
    r = run(fvv, "process", session, "--stages", "silhouettes")
    check(r.returncode == 0 and "calibration.json changed since" in r.stderr and "done in" in r.stderr,
          f"a stage whose input changed runs again: {r.stderr[-300:]}")
    r = run(fvv, "process", session, "--stages", "silhouettes")
    check(r.returncode == 0 and "done before" in r.stderr and "changed" not in r.stderr,
          f"and then is done: {r.stderr[-300:]}")
    r = run(fvv, "process", session, "--stages", "silhouette")
    check(r.returncode == 2 and "unknown stage" in r.stderr, f"a misspelt stage: {r.stderr.strip()}")
    # Catches: an empty --stages (an unset variable in a script) taken as every stage.
    r = run(fvv, "process", session, "--stages", "", "--force")
    check(r.returncode != 0 and "--stages" in r.stderr and "empty" in r.stderr and "  calibrate " not in r.stderr,
          f"an empty --stages is refused: {r.stderr.strip()[-300:]}")

    # Catches: a hand-edited process.json of another shape ending in a JSON library's type
    # error instead of a warning naming the file (the stage then runs again).
    for bad in ('{"stages": []}', '{"stages": {"silhouettes": {"state": null}}}', '{"stages": "x"}'):
        with open(path, "w") as f:
            f.write(bad)
        r = run(fvv, "process", session, "--stages", "silhouettes", "--json")
        state = json.loads(r.stdout) if r.returncode == 0 else {}
        check(r.returncode == 0 and "process.json" in r.stderr and "warning" in r.stderr and
              state.get("stages", {}).get("silhouettes", {}).get("state") == "done",
              f"process.json {bad} is warned about and the stage runs: {r.stderr[-300:]}")


# Catches: a stage run by hand that `fvv process` runs once more (texture after a hand-run
# texture), a stage whose inputs changed taken as done because the change is invisible to the
# check (two silhouette runs' logs of one take have the same size and the same CRC-32C: a frame
# log is a chain of blocks ending in their own CRC, whose CRC depends on the lengths alone), and
# a calibration take shot again that leaves the old calibration.json (calibrate had no inputs).
def test_process_hand_runs(fvv, session, tmp):
    s = os.path.join(tmp, "hand")
    shutil.copytree(session, s, ignore=shutil.ignore_patterns("process.json"))
    shutil.copy(os.path.join(s, "truth", "poses.jsonl"), os.path.join(s, "poses.jsonl"))
    write_true_shape(s)
    stages = ("--stages", "calibrate,silhouettes,texture")
    r = run(fvv, "process", s, *stages)
    if not check(r.returncode == 0 and "every stage done" in r.stderr, f"process: {r.stderr[-500:]}"):
        return

    def said(r, stage):
        return next((l.strip() for l in r.stderr.splitlines() if l.startswith(f"  {stage} ")), "")

    cal = os.path.join(s, "calibration.json")
    doc = json.load(open(cal))
    doc["cameras"][0]["rms_px"] += 0.001
    with open(cal, "w") as f:
        json.dump(doc, f)
    r = run(fvv, "silhouettes", s, "--shadow-angle", "3", "--no-contact-sheet")
    check(r.returncode == 0, f"silhouettes by hand: {r.stderr[-300:]}")
    r = run(fvv, "process", s, *stages)
    check(r.returncode == 0 and said(r, "silhouettes").startswith("silhouettes  done before, by hand: fvv silhouettes") and
          "--shadow-angle 3" in said(r, "silhouettes") and
          "silhouettes/ (8 files) changed since" in said(r, "texture") and "texture      done in" in r.stderr,
          f"a hand-run silhouettes is done (and said, with its flags); the texture of the masks before it "
          f"runs again: {r.stderr[-600:]}")
    # The poses changed (a track by hand, here the true poses 1 mm aside), then texture by hand.
    poses = os.path.join(s, "poses.jsonl")
    with open(poses) as f:
        records = [json.loads(l) for l in f if l.strip()]
    with open(poses, "w") as f:
        for j in records:
            j["params"][0] += 0.001
            f.write(json.dumps(j) + "\n")
    r = run(fvv, "texture", s)
    check(r.returncode == 0, f"texture by hand: {r.stderr[-300:]}")
    r = run(fvv, "process", s, *stages)
    check(r.returncode == 0 and said(r, "texture").startswith("texture      done before, by hand: fvv texture"),
          f"a hand-run texture is done: {r.stderr[-400:]}")
    # A package written elsewhere is not the session's: its entry stays.
    def texture_entry():
        with open(os.path.join(s, "process.json")) as f:
            return json.load(f)["stages"]["texture"]
    before = texture_entry()
    r = run(fvv, "texture", s, "--out", os.path.join(tmp, "elsewhere"))
    check(r.returncode == 0 and texture_entry() == before,
          f"a texture by hand into another folder is not recorded: {r.stderr[-300:]}")
    # Catches: a hand run that failed half way left "done" (some cameras' masks rewritten).
    bg = os.path.join(s, "background", "cam3.frames")
    os.rename(bg, bg + ".away")
    r = run(fvv, "silhouettes", s, "--no-contact-sheet")
    check(r.returncode == 1, f"silhouettes by hand without cam3's background fails: {r.stderr[-200:]}")
    os.rename(bg + ".away", bg)
    r = run(fvv, "process", s, "--stages", "silhouettes")
    check(r.returncode == 0 and "silhouettes  done in" in r.stderr,
          f"after a failed hand run the stage runs again: {r.stderr[-400:]}")
    # Catches: two `fvv process` on one session at once, or a hand run of a stage beside one (both
    # rewrote silhouettes/, and process recorded "done").
    import fcntl
    with open(os.path.join(s, ".process.lock"), "a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        r = run(fvv, "process", s, *stages)
        check(r.returncode == 1 and "another `fvv process`, or a stage run by hand, is running" in r.stderr,
              f"a second fvv process is refused: {r.stderr[-300:]}")
        before = json.load(open(os.path.join(s, "process.json")))
        r = run(fvv, "silhouettes", s, "--no-contact-sheet")
        check(r.returncode == 1 and "is running on" in r.stderr and
              json.load(open(os.path.join(s, "process.json"))) == before,
              f"a hand run while another runs is refused: {r.stderr[-300:]}")
        # Catches: inspect unable to tell a stage running now from one whose run was killed
        # (both `running` in process.json), and a hand run's command not quoted for the shell.
        edited = json.loads(json.dumps(before))
        edited["stages"]["track"] = {"state": "running", "by_hand": "fvv track",
                                     "args": ["track", "my take", "--passes", "1"]}
        with open(os.path.join(s, "process.json"), "w") as f:
            json.dump(edited, f)
        r = run(fvv, "inspect", s, "--json", "--quick")
        track = {p["stage"]: p for p in json.loads(r.stdout).get("processing", [])}.get("track", {})
        check(track.get("live") is True and track.get("pid") == os.getpid(),
              f"inspect: the stage runs now, in this process ({os.getpid()}): {track}")
        r = run(fvv, "inspect", s, "--quick")
        check(f"running now (pid {os.getpid()}), by hand: fvv track 'my take' --passes 1" in r.stderr,
              f"and its table says so, the command quoted: {r.stderr[-400:]}")
    r = run(fvv, "inspect", s, "--json", "--quick")
    track = {p["stage"]: p for p in json.loads(r.stdout).get("processing", [])}.get("track", {})
    check(track.get("state") == "running" and track.get("live") is False and "pid" not in track,
          f"inspect: with the lock gone the running stage was stopped before its end: {track}")
    r = run(fvv, "inspect", s, "--quick")
    check("stopped before its end" in r.stderr, f"and its table says so: {r.stderr[-400:]}")
    with open(os.path.join(s, "process.json"), "w") as f:
        json.dump(before, f)
    # Catches: a hand run into the session's own package but not as process would (the true
    # masks) leaving the stage "done": process then shipped that package.
    r = run(fvv, "texture", s, "--masks", "truth")
    check(r.returncode == 0, f"texture by hand with the true masks: {r.stderr[-200:]}")
    r = run(fvv, "process", s, "--stages", "texture")
    check(r.returncode == 0 and "texture      done in" in r.stderr,
          f"after it process textures again: {r.stderr[-300:]}")
    check(".process.lock" not in os.listdir(s), "the lock file goes with the run that held it")
    # Catches: a take recovered (its logs rewritten) after it was processed, taken as done.
    with open(os.path.join(s, "cam0.frames"), "ab") as f:
        f.write(b"\0")
    r = run(fvv, "process", s, "--stages", "silhouettes")
    check(r.returncode == 0 and "cam0.frames changed since" in said(r, "silhouettes"),
          f"a take whose logs changed is processed again: {r.stderr[-400:]}")
    # Catches: `fvv inspect` silent on what the offline stages did and what is stale (texture
    # read the take before it changed and the masks before they were redone).
    r = run(fvv, "inspect", s, "--json", "--quick")
    doc = json.loads(r.stdout) if r.stdout.strip().startswith("{") else {}
    by_stage = {p["stage"]: p for p in doc.get("processing", [])}
    check(by_stage.get("silhouettes", {}).get("state") == "done" and "changed" not in by_stage.get("silhouettes", {}) and
          "cam0.frames" in by_stage.get("texture", {}).get("changed", "") and
          by_stage.get("track", {}).get("state") == "not run",
          f"fvv inspect says which by_stage are done and which are stale: {by_stage}")
    r = run(fvv, "inspect", s, "--quick")
    check("processing (process.json" in r.stderr and "it runs again" in r.stderr,
          f"and its table says it: {r.stderr[-400:]}")
    with open(os.path.join(s, "calibration", "cam0.frames"), "ab") as f:
        f.write(b"\0")
    r = run(fvv, "process", s, *stages)
    check(r.returncode == 0 and "calibration/cam0.frames changed since" in said(r, "calibrate") and
          "calibrate    done in" in r.stderr,
          f"a calibration take changed since calibrate ran: it runs again: {r.stderr[-600:]}")


def main():
    ap = arg_parser()
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        session = os.path.join(tmp, "walk")
        r = run(a.fvv, "sim", "render", "--motion", "builtin", "--out", session, "--frames", "10", "--close-views", "0")
        if not check(r.returncode == 0, f"sim render: {r.stderr[-800:]}"):
            return finish("silhouettes")
        test_quality(a.fvv, session)
        test_outputs(a.fvv, session)
        test_bad_input(a.fvv, session, tmp)
        test_process(a.fvv, session)
        test_process_hand_runs(a.fvv, session, tmp)
    return finish("silhouettes")


if __name__ == "__main__":
    sys.exit(main())
