#!/usr/bin/env python3
"""`fvv track` and `fvv eval track` end to end, against the simulator's ground truth.

Renders a short simulated session driven by a real mocap clip (DATA/mocap/cmu-cc/007_01.bvh, a
walk; 8 cameras at 320x240, 10 frames of motion after the initialization pose), runs
`fvv track SESSION --json`, then `fvv eval track SESSION --json`, and checks:
  - the tracked joints against truth/poses.jsonl: mean < 40 mm and 95th percentile < 150 mm
    (measured 29.6 and 106.6 mm with the default 6 passes, the shape given, the ankles worst; docs/tracking.md;
    a tracker that loses the actor scores hundreds of mm) — catches a broken
    tracker, a frame offset between poses.jsonl and the logs, joints computed with the wrong shape;
  - poses.jsonl follows ARCHITECTURE.md's schema (every frame, 35 params, the 15 evaluation
    joints, an energy) — catches a contract break with the texture stage and the viewer;
  - motion.bvh reads back with `fvv motion inspect` and has one BVH frame per session frame;
  - the error plot PNG exists; `--json` prints one JSON document on stdout;
  - the arms' reach search runs by default and not with `--no-arm-search` (the evaluations it
    adds, and the JSON's arm_search);
  - passes (the default 6 against `--passes 1 --bridge 0`): no frame ends with a higher energy
    than the one causal pass gave it, and the JSON says how many ran — catches a later pass
    overwriting a better fit with a worse one; `--passes 0` is refused;
  - the bridge (the default 1 against `--bridge 0`, both 6 passes): no frame's energy higher, the
    frames whose energy it lowered are the JSON's `bridged` — catches the bridge keeping a worse
    fit, or not wired to the command line; `--bridge 4` is refused;
  - the shape fitted once and given to every later run (`--shape`, as for the takes of one
    actor): a missing, malformed or folder argument and --shape with --no-shape or
    --no-pelvis-width refused naming the option, the given shape kept exactly, the shape
    search's ~200,000 evaluations not spent, one pass under 40 mm with it — catches a given
    shape ignored or refitted, and the initialization pose found with the generic shape not
    carried over to the given one (one pass lost the walk's arms: 97.6 mm mean); `fvv process
    --shape` hands a shape no fit gives to its track stage, refuses it without that stage;
  - bad input: a missing session and `eval track` before `track` fail with one
    "fvv: error: ..." line naming what to do, and a non-zero exit.

Usage: track_test.py --fvv BIN --data DATADIR   (exit 77 = skipped: no mocap data or no GL).
"""
import json
import os
import shutil
import struct
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from testlib import arg_parser, double_calibrated_size  # noqa: E402

EVAL_JOINTS = ["pelvis", "neck", "head", "l_shoulder", "l_elbow", "l_wrist", "r_shoulder",
               "r_elbow", "r_wrist", "l_hip", "l_knee", "l_ankle", "r_hip", "r_knee", "r_ankle"]
failures = []


def check(cond, msg):
    if not cond:
        failures.append(msg)
        print("FAIL: " + msg, file=sys.stderr)


def run(cmd, **kw):
    return subprocess.run(cmd, capture_output=True, text=True, **kw)


def damage_record(path, k):
    """Flips a byte of record k's pixels in a closed frame log (docs/frame_log.md: the footer
    gives the index, whose entries give each record's offset); returns the record's trigger."""
    b = bytearray(open(path, "rb").read())
    index_offset = struct.unpack_from("<Q", b, len(b) - 32 + 8)[0]
    _, offset, trigger = struct.unpack_from("<QQQ", b, index_offset + 96 + 24 * k)
    b[offset + 96 + 20] ^= 0xFF
    open(path, "wb").write(bytes(b))
    return trigger


def main():
    ap = arg_parser(data_required=True)
    a = ap.parse_args()
    clip = os.path.join(a.data, "mocap", "cmu-cc", "007_01.bvh")
    if not os.path.exists(clip):
        print("skip: no " + clip)
        return 77
    tmp = tempfile.mkdtemp(prefix="fvv_track_test_")
    try:
        session = os.path.join(tmp, "walk")
        r = run([a.fvv, "sim", "render", "--motion", clip, "--out", session, "--frames", "10",
                  "--close-views", "0"])
        if r.returncode != 0:
            if "EGL" in r.stderr or "display" in r.stderr:
                print("skip: no headless GL to render the session: " + r.stderr.strip())
                return 77
            check(False, "sim render failed: " + r.stderr)
            return 1

        # Bad input first: eval before track, a missing session.
        r = run([a.fvv, "eval", "track", session])
        check(r.returncode != 0 and "fvv track" in r.stderr and r.stderr.count("\n") == 1,
              "eval track before track must fail saying to run fvv track: " + r.stderr)
        r = run([a.fvv, "track", os.path.join(tmp, "nope")])
        check(r.returncode != 0 and "fvv: error:" in r.stderr and "warning" not in r.stderr,
              "track on a missing session must fail with fvv: error: (and no warning first) " + r.stderr)
        # Catches: a folder that is no session given a process.json before it was found out.
        empty = os.path.join(tmp, "empty")
        os.makedirs(empty)
        r = run([a.fvv, "track", empty])
        check(r.returncode != 0 and "session.json" in r.stderr and os.listdir(empty) == [],
              "track on a folder that is no session says so and leaves it empty: %s %s" % (os.listdir(empty), r.stderr))
        # Catches: an elbow limit too small to let any arm hang (every pose invalid) accepted.
        r = run([a.fvv, "track", session, "--elbow-twist-limit", "10"])
        check(r.returncode != 0 and "30..180" in r.stderr,
              "--elbow-twist-limit 10 must be refused naming the range: " + r.stderr)

        r = run([a.fvv, "track", session, "--passes", "0"])
        check(r.returncode != 0 and "--passes" in r.stderr,
              "--passes 0 must be refused naming the option: " + r.stderr)

        r = run([a.fvv, "track", session, "--bridge", "4"])
        check(r.returncode != 0 and "--bridge" in r.stderr,
              "--bridge 4 must be refused naming the option: " + r.stderr)

        # Catches: a calibration.json of another resolution than the masks fitted anyway (the
        # projections land on the wrong pixels) or refused without naming the camera and sizes.
        other = os.path.join(tmp, "other_size")
        shutil.copytree(session, other)
        double_calibrated_size(other, "cam5")
        r = run([a.fvv, "track", other, "--passes", "1"])
        check(r.returncode != 0 and "cam5" in r.stderr and "640x480" in r.stderr and "320x240" in r.stderr,
              "a calibration of another size names the camera and both sizes: " + r.stderr.strip()[-300:])
        shutil.rmtree(other)

        # Catches: a session it cannot write into (read-only, full) found only after the whole
        # tracking (45 s of 41 frames in the review), not before.
        ro = os.path.join(tmp, "read_only")
        shutil.copytree(session, ro)
        if subprocess.run(["mount", "--bind", ro, ro], capture_output=True).returncode == 0:
            try:
                if subprocess.run(["mount", "-o", "remount,bind,ro", ro], capture_output=True).returncode == 0:
                    r = run([a.fvv, "track", ro, "--passes", "1"])
                    check(r.returncode != 0 and "cannot write its outputs" in r.stderr and "initializ" not in r.stderr.lower(),
                          "a read-only session is refused before the tracking: " + r.stderr.strip()[-300:])
            finally:
                subprocess.run(["umount", ro], capture_output=True)
        else:
            print("skip: the read-only case needs mount --bind (root)")
        shutil.rmtree(ro, ignore_errors=True)

        # The shape fitted once (the one run that fits it: 18 of its 21 s), then given to every
        # later run with --shape, as a studio does for the takes of one actor.
        r = run([a.fvv, "track", session, "--passes", "1", "--bridge", "0", "--json"])
        check(r.returncode == 0, "fvv track --passes 1 (the shape fitted) failed: " + r.stderr)
        fitted = json.loads(r.stdout) if r.returncode == 0 else {}
        check(fitted.get("shape") == "fitted", "the JSON's shape is %s" % fitted.get("shape"))
        shape = os.path.join(tmp, "actor_shape.json")
        shutil.copy(os.path.join(session, "shape.json"), shape)
        # Catches: a broken shape fit (the C++ tests fit shapes on truth masks only).
        r = run([a.fvv, "eval", "track", session, "--json"])
        ev = json.loads(r.stdout) if r.returncode == 0 else {"all": {"mean_mm": 1e9}}
        check(ev["all"]["mean_mm"] < 40,
              "one pass with the shape fitted: mean joint error %.1f mm >= 40 (measured 30.0)"
              % ev["all"]["mean_mm"])
        # Catches: --shape read wrongly or not at all: a missing or malformed file, or one
        # given with --no-shape, refused naming the option; a given shape refitted (the session's
        # shape.json must come back unchanged) or the shape search run anyway (its evaluations).
        r = run([a.fvv, "track", session, "--shape", os.path.join(tmp, "none.json")])
        check(r.returncode != 0 and "--shape" in r.stderr and "none.json" in r.stderr,
              "a missing --shape file names the option and the file: " + r.stderr)
        bad = os.path.join(tmp, "bad_shape.json")
        with open(bad, "w") as f:
            f.write('{"bone_scale": [1, 2]}')
        r = run([a.fvv, "track", session, "--shape", bad])
        check(r.returncode != 0 and "--shape" in r.stderr and "bad_shape.json" in r.stderr,
              "a malformed --shape file names the option and the file: " + r.stderr)
        for other_flag in ("--no-shape", "--no-pelvis-width"):
            r = run([a.fvv, "track", session, "--shape", shape, other_flag])
            check(r.returncode != 0 and other_flag in r.stderr,
                  "--shape with %s must be refused: %s" % (other_flag, r.stderr))
        r = run([a.fvv, "track", session, "--shape", session])
        check(r.returncode != 0 and "--shape" in r.stderr and "directory" in r.stderr,
              "a session folder given to --shape is refused as a folder: " + r.stderr)

        r = run([a.fvv, "track", session, "--passes", "1", "--bridge", "0", "--shape", shape,
                 "--json"])
        check(r.returncode == 0, "fvv track --passes 1 --shape failed: " + r.stderr)
        one = json.loads(r.stdout) if r.returncode == 0 else {}
        check(one.get("shape") == "given", "the JSON's shape with --shape is %s" % one.get("shape"))
        check(json.load(open(os.path.join(session, "shape.json"))) == json.load(open(shape)),
              "the given shape was not kept as given")
        if one and fitted:
            check(fitted["evaluations"] - one["evaluations"] > 100000,
                  "the given shape saved %d evaluations (the shape search takes ~200,000)"
                  % (fitted["evaluations"] - one["evaluations"]))
        # Catches: the initialization's pose not carried over to the given shape (one pass lost
        # the walk's arms: 97.6 mm mean; the passes and the bridge below could hide it).
        r = run([a.fvv, "eval", "track", session, "--json"])
        ev = json.loads(r.stdout) if r.returncode == 0 else {"all": {"mean_mm": 1e9}}
        check(ev["all"]["mean_mm"] < 40,
              "one pass with the shape given: mean joint error %.1f mm >= 40 (measured 30.4)"
              % ev["all"]["mean_mm"])
        check(one.get("passes") == 1, "--passes 1 ran %s passes" % one.get("passes"))
        one_energy = {}
        if r.returncode == 0:
            one_energy = {p["frame"]: p["energy"]
                          for p in map(json.loads, open(os.path.join(session, "poses.jsonl")))}
        # Catches: the arms' reach search (TrackOptions::arm_search, on by default) not wired to
        # the command line, either way: with it a frame costs at least 1,000 more evaluations
        # (two arms' reach grids), and the JSON says which ran. (Not its worth: the tracker
        # answers small changes chaotically frame to frame, so one short take cannot show it;
        # docs/tracking.md has the four clips.)
        r = run([a.fvv, "track", session, "--passes", "1", "--bridge", "0", "--no-arm-search",
                 "--shape", shape, "--json"])
        check(r.returncode == 0, "fvv track --no-arm-search failed: " + r.stderr)
        if r.returncode == 0 and one:
            plain = json.loads(r.stdout)
            check(one.get("arm_search") is True and plain.get("arm_search") is False,
                  "arm_search reported %s by default, %s with --no-arm-search"
                  % (one.get("arm_search"), plain.get("arm_search")))
            # Catches: the torso box (--torso-box, measured worse on the mocap clips) on by default.
            check(one.get("torso_box") is False, "torso_box reported %s by default" % one.get("torso_box"))
            extra = (one["evaluations"] - plain["evaluations"]) / max(1, one["frames"] - 1)
            check(extra > 1000, "the arm search added %.0f evaluations a frame" % extra)

        r = run([a.fvv, "track", session, "--bridge", "0", "--shape", shape, "--json"])
        check(r.returncode == 0, "fvv track --bridge 0 failed: " + r.stderr)
        unbridged = {}
        if r.returncode == 0:
            check(json.loads(r.stdout).get("bridged") == 0, "--bridge 0 bridged frames")
            unbridged = {p["frame"]: p["energy"]
                         for p in map(json.loads, open(os.path.join(session, "poses.jsonl")))}

        r = run([a.fvv, "track", session, "--shape", shape, "--json"])
        check(r.returncode == 0, "fvv track failed: " + r.stderr)
        summary = json.loads(r.stdout)
        if unbridged:
            energy = {p["frame"]: p["energy"]
                      for p in map(json.loads, open(os.path.join(session, "poses.jsonl")))}
            higher = [f for f in energy if energy[f] > unbridged.get(f, float("inf"))]
            lowered = sum(1 for f in energy if energy[f] < unbridged.get(f, -1))
            check(not higher, "frames %s: higher energy with the bridge than without" % higher)
            check(summary.get("bridge") == 1 and summary.get("bridged") == lowered,
                  "bridge %s, bridged %s, but %d frames' energy lowered"
                  % (summary.get("bridge"), summary.get("bridged"), lowered))
        check(1 < summary["passes"] <= 6 and len(summary["improved_per_pass"]) ==
              summary["passes"] - 1, "passes %s, improved_per_pass %s"
              % (summary["passes"], summary["improved_per_pass"]))
        truth = [json.loads(l) for l in open(os.path.join(session, "truth", "poses.jsonl"))]
        check(summary["frames"] == len(truth),
              "tracked %d frames, the session has %d" % (summary["frames"], len(truth)))
        poses = [json.loads(l) for l in open(os.path.join(session, "poses.jsonl"))]
        check([p["frame"] for p in poses] == [t["frame"] for t in truth], "poses.jsonl frames")
        for p in poses:
            check(len(p["params"]) == 35, "frame %d: 35 params" % p["frame"])
            check(sorted(p["joints"]) == sorted(EVAL_JOINTS), "frame %d: joint names" % p["frame"])
            check(isinstance(p["energy"], (int, float)) and p["energy"] >= 0,
                  "frame %d: energy" % p["frame"])
            if p["frame"] in one_energy:
                check(p["energy"] <= one_energy[p["frame"]],
                      "frame %d: energy %s after the passes, %s after one" %
                      (p["frame"], p["energy"], one_energy[p["frame"]]))
        r = run([a.fvv, "motion", "inspect", os.path.join(session, "motion.bvh"), "--json"])
        check(r.returncode == 0, "motion.bvh does not read back: " + r.stderr)
        if r.returncode == 0:
            bvh = json.loads(r.stdout)
            check(bvh.get("frames") == len(truth),
                  "motion.bvh has %s frames, expected %d" % (bvh.get("frames"), len(truth)))

        r = run([a.fvv, "eval", "track", session, "--json"])
        check(r.returncode == 0, "fvv eval track failed: " + r.stderr)
        e = json.loads(r.stdout)
        print("tracked %d frames: mean %.1f mm, p95 %.1f mm, max %.1f mm; %.3f s per frame"
              % (e["frames"], e["all"]["mean_mm"], e["all"]["p95_mm"], e["all"]["max_mm"],
                 summary["seconds_per_frame"]))
        check(e["frames"] == len(truth), "eval frames")
        check(e["all"]["mean_mm"] < 40, "mean joint error %.1f mm >= 40" % e["all"]["mean_mm"])
        check(e["all"]["p95_mm"] < 150, "p95 joint error %.1f mm >= 150" % e["all"]["p95_mm"])
        check(os.path.getsize(e["plot"]) > 1000, "error plot missing: " + e["plot"])
        check(sorted(e["per_joint"]) == sorted(EVAL_JOINTS), "per-joint keys")

        # Catches: fvv process not handing --shape to its track stage (the shape fitted anew),
        # or checking the file only when the stage comes, after calibration and silhouettes.
        r = run([a.fvv, "process", session, "--stages", "track", "--shape", os.path.join(tmp, "none.json")])
        check(r.returncode != 0 and "--shape" in r.stderr and "none.json" in r.stderr
              and "the body model fitted" not in r.stderr,
              "fvv process --shape with a missing file fails before any stage: " + r.stderr)
        r = run([a.fvv, "process", session, "--stages", "silhouettes", "--shape", shape])
        check(r.returncode != 0 and "--stages leaves out" in r.stderr,
              "fvv process --shape without the track stage is refused: " + r.stderr)
        # A shape no fit of this session gives (3 % longer bones): the session's shape.json is
        # it only if the track stage was given it.
        given = json.load(open(shape))
        given["bone_scale"] = [round(v * 1.03, 6) for v in given["bone_scale"]]
        perturbed = os.path.join(tmp, "perturbed_shape.json")
        with open(perturbed, "w") as f:
            json.dump(given, f)
        r = run([a.fvv, "process", session, "--stages", "track", "--force", "--shape", perturbed, "--json"])
        check(r.returncode == 0 and json.loads(r.stdout)["stages"]["track"].get("shape") == os.path.abspath(perturbed)
              and json.load(open(os.path.join(session, "shape.json"))) == given,
              "fvv process --shape tracks with the given shape: " + r.stderr[-500:])

        # Catches: masks of different pulses fitted together when the cameras' logs lack
        # different records (a damaged take record is left out of that camera's silhouettes:
        # reading by position shifted the others against it), poses labelled with the wrong
        # frame or trigger, and eval matching them by position.
        damaged = os.path.join(tmp, "damaged")
        shutil.copytree(session, damaged, ignore=lambda d, names: [n for n in names if d == session and n in
                                                                   ("poses.jsonl", "motion.bvh", "silhouettes")])
        init = json.load(open(os.path.join(session, "truth", "actor.json")))["init_frame"]
        lost = {damage_record(os.path.join(damaged, "cam0.frames"), init + 2)}
        for c in range(1, 8):
            lost.add(damage_record(os.path.join(damaged, "cam%d.frames" % c), init + 4))
        r = run([a.fvv, "silhouettes", damaged, "--no-contact-sheet"])
        check(r.returncode == 0, "silhouettes of the damaged take: " + r.stderr[-300:])
        r = run([a.fvv, "track", damaged, "--passes", "1", "--bridge", "0", "--no-arm-search",
                 "--shape", shape, "--json"])
        check(r.returncode == 0 and "lacks 1" in r.stderr,
              "track of the damaged take warns of the pulses missing: " + r.stderr[-400:])
        if r.returncode == 0:
            frame_of = {t["trigger"]: t["frame"] for t in truth}
            got = [json.loads(l) for l in open(os.path.join(damaged, "poses.jsonl"))]
            check(not lost & {p["trigger"] for p in got} and len(got) == len(truth) - 2,
                  "the two pulses some camera lacks are left out: %s" % sorted(lost))
            check(all(frame_of[p["trigger"]] == p["frame"] for p in got),
                  "every pose carries its pulse's take frame number")
            r = run([a.fvv, "eval", "track", damaged, "--json"])
            ev = json.loads(r.stdout) if r.returncode == 0 else {}
            check(ev.get("frames") == len(truth) - 2 and ev["all"]["mean_mm"] < 60,
                  "eval matches the poses by trigger: %s frames, mean %s mm %s"
                  % (ev.get("frames"), ev.get("all", {}).get("mean_mm"), r.stderr[-300:]))
            # Catches: a run that scored fewer frames than the take has looking as good as any.
            check(ev.get("truth_frames") == len(truth) and "%d of the take's %d true frames" % (len(truth) - 2, len(truth))
                  in r.stderr, "eval says it scored 2 frames less than the truth has: " + r.stderr[-300:])
            # Catches: eval scoring the stored joints while texture and render pose the model
            # with the params (a root moved 1e3 mm in the params alone scored as before).
            lines = open(os.path.join(damaged, "poses.jsonl")).read().splitlines()
            edited = json.loads(lines[3])
            edited["params"][0] += 1.0
            lines[3] = json.dumps(edited)
            with open(os.path.join(damaged, "poses.jsonl"), "w") as f:
                f.write("\n".join(lines) + "\n")
            r = run([a.fvv, "eval", "track", damaged, "--json"])
            check(r.returncode != 0 and "frame %d: its joints lie up to 1000 mm from where its params put them"
                  % edited["frame"] in r.stderr, "eval refuses joints that are not its params': " + r.stderr[-300:])
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
