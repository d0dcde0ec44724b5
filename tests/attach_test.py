#!/usr/bin/env python3
"""`fvv attach`: a recorded take given the studio's recordings and its initialization frame.

A rig records the empty studio and the calibration targets as sessions of their own (their take
logs); `fvv attach TAKE --background BG --calibration CAL --init-frame N` makes them the take's
background/ and calibration/ and writes TAKE/init.json, so that `fvv process TAKE` can run every
stage of a take that has no simulator's truth. The test splits a simulated session the way a rig
records it (the take alone, without truth/; the background and calibration logs as two sessions)
and checks:
  - before: calibrate, silhouettes and track (without an init frame) refuse the take, naming
    `fvv attach`;
  - bad input refused before anything is written: the take as its own background, a background
    session lacking a camera, an init frame past the take, nothing to attach;
  - attached: every camera's log hard-linked (the same file, no copy), the init frame in
    init.json (or by `fvv process --init-frame`); attaching again needs --force;
  - after: `fvv calibrate rig` and `fvv silhouettes` run on the attached logs (every camera
    centre within 20 mm of the truth: no close views), and `fvv track` without --init-frame
    starts at init.json's frame (the one the simulator's truth names) — catches attach writing
    the wrong folders or file names, and track ignoring init.json; a damaged init.json is named.

Usage: attach_test.py --fvv BIN [--data DIR]   (exit 77 = skipped: no headless GL).
"""
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from testlib import arg_parser, check, finish  # noqa: E402


def run(*args):
    return subprocess.run(list(args), capture_output=True, text=True, timeout=600)


def as_session(src_session, logs_folder, dst, new_id):
    """A session folder `dst` whose take logs are `logs_folder`'s (moved), with src's session.json."""
    os.makedirs(dst)
    with open(os.path.join(src_session, "session.json")) as f:
        info = json.load(f)
    info["id"] = new_id
    with open(os.path.join(dst, "session.json"), "w") as f:
        json.dump(info, f)
    for name in os.listdir(logs_folder):
        os.rename(os.path.join(logs_folder, name), os.path.join(dst, name))
    os.rmdir(logs_folder)


def variant(src, dst, edit=None, symlinks=False, copies=False):
    """A session `dst` with `src`'s logs (hard links, relative symbolic links or copies) and
    its session.json passed through `edit`."""
    os.makedirs(dst)
    with open(os.path.join(src, "session.json")) as f:
        info = json.load(f)
    info["id"] = os.path.basename(dst)
    if edit:
        edit(info)
    with open(os.path.join(dst, "session.json"), "w") as f:
        json.dump(info, f)
    for name in os.listdir(src):
        if name.endswith(".frames"):
            if symlinks:
                os.symlink(os.path.relpath(os.path.join(src, name), dst), os.path.join(dst, name))
            elif copies:
                shutil.copy(os.path.join(src, name), os.path.join(dst, name))
            else:
                os.link(os.path.join(src, name), os.path.join(dst, name))


def center(cam):
    R, t = cam["R"], cam["t"]
    return [-sum(R[r][c] * t[r] for r in range(3)) for c in range(3)]


def main():
    a = arg_parser(__doc__).parse_args()
    fvv = a.fvv
    with tempfile.TemporaryDirectory(prefix="fvv_attach_") as tmp:
        take = os.path.join(tmp, "take")
        # The folder with a trailing slash, as tab completion writes it.
        r = run(fvv, "sim", "render", "--motion", "builtin", "--out", take + "/", "--frames", "3", "--close-views", "0")
        if r.returncode != 0:
            if "EGL" in r.stderr or "display" in r.stderr:
                print("skip: no headless GL: " + r.stderr.strip())
                return 77
            check(False, "sim render: " + r.stderr[-300:])
            return finish("attach")
        bg, cal = os.path.join(tmp, "studio-bg"), os.path.join(tmp, "studio-cal")
        as_session(take, os.path.join(take, "background"), bg, "studio-bg")
        as_session(take, os.path.join(take, "calibration"), cal, "studio-cal")
        truth = os.path.join(tmp, "truth")
        os.rename(os.path.join(take, "truth"), truth)
        with open(os.path.join(truth, "actor.json")) as f:
            actor = json.load(f)
        init = actor["init_frame"]
        shape = os.path.join(tmp, "shape.json")
        with open(shape, "w") as f:
            json.dump({"bone_scale": actor["bone_scale"], "bezier": actor["bezier"]}, f)

        # Before: each stage names what is missing and how to give it.
        r = run(fvv, "calibrate", "rig", take)
        check(r.returncode != 0 and "calibration frame log" in r.stderr and "fvv attach" in r.stderr,
              f"calibrate before attach names fvv attach: {r.stderr[-300:]}")
        shutil.copy(os.path.join(truth, "calibration.json"), os.path.join(take, "calibration.json"))
        r = run(fvv, "silhouettes", take, "--no-contact-sheet")
        check(r.returncode != 0 and "--background BG" in r.stderr,
              f"silhouettes before attach names fvv attach --background: {r.stderr[-300:]}")
        os.remove(os.path.join(take, "calibration.json"))

        # Bad input, refused before anything is written.
        r = run(fvv, "attach", take, "--background", take)
        check(r.returncode != 0 and "that is the take itself" in r.stderr, f"the take as its background: {r.stderr[-300:]}")
        # Catches: logs written as they are checked (the background placed, the calibration then
        # refused): the calibration source lacks cam5, and the background must not be there.
        lacking = os.path.join(tmp, "lacking")
        variant(cal, lacking)
        os.remove(os.path.join(lacking, "cam5.frames"))
        r = run(fvv, "attach", take, "--background", bg, "--calibration", lacking)
        check(r.returncode != 0 and "cam5" in r.stderr and not os.path.exists(os.path.join(take, "background")),
              f"a calibration lacking cam5 is refused, and nothing attached: {r.stderr[-300:]}")
        aborted = os.path.join(tmp, "aborted")
        variant(bg, aborted, lambda i: i.update(state="aborted"))
        r = run(fvv, "attach", take, "--background", aborted)
        check(r.returncode != 0 and "aborted" in r.stderr, f"an aborted recording is refused: {r.stderr[-300:]}")
        other = os.path.join(tmp, "other-camera")
        variant(bg, other, lambda i: i["cameras"][2].update(serial="SWAPPED-2"))
        r = run(fvv, "attach", take, "--background", other)
        check(r.returncode != 0 and "cam2" in r.stderr and "SWAPPED-2" in r.stderr,
              f"a background of another camera (serial) is refused: {r.stderr[-300:]}")
        r = run(fvv, "attach", take, "--background", bg, "--calibration", bg)
        check(r.returncode != 0 and "same session" in r.stderr, f"one session for both: {r.stderr[-300:]}")
        # Catches: an init frame checked in the first camera's log alone (the tracker needs it in
        # every camera's): cam7's log cut before the take's last frame.
        r = run(fvv, "inspect", take, "--json", "--quick")
        last = json.loads(r.stdout)["logs"]["take"]["cameras"][0]["frames"] - 1
        cam7 = os.path.join(take, "cam7.frames")
        whole = open(cam7, "rb").read()
        with open(cam7, "r+b") as f:
            f.truncate(len(whole) * 3 // 4)
        r = run(fvv, "attach", take, "--init-frame", str(last))
        check(r.returncode != 0 and "cam7" in r.stderr and "did not record that pulse" in r.stderr,
              f"an init frame one camera lacks is refused, naming it: {r.stderr[-300:]}")
        with open(cam7, "wb") as f:
            f.write(whole)
        r = run(fvv, "attach", take, "--init-frame", "99999")
        check(r.returncode != 0 and "--init-frame 99999" in r.stderr and "take frames 0.." in r.stderr,
              f"an init frame past the take: {r.stderr[-300:]}")
        r = run(fvv, "attach", take)
        check(r.returncode != 0 and "nothing to attach" in r.stderr, f"nothing to attach: {r.stderr[-300:]}")
        # Catches: a parse error pointing at `fvv --help`, where the subcommand's options are not.
        r = run(fvv, "attach", "--init-frame", "3")
        check(r.returncode == 2 and "SESSION is required" in r.stderr and "(see 'fvv attach --help')" in r.stderr,
              f"a missing SESSION points at the subcommand's help: {r.stderr[-300:]}")

        # The background through relative symbolic links (as a person may gather the day's logs):
        # the take gets the files, not links that resolve only from there.
        linked_bg = os.path.join(tmp, "linked-bg")
        variant(bg, linked_bg, symlinks=True)
        r = run(fvv, "attach", take, "--background", linked_bg, "--calibration", cal, "--json")
        doc = json.loads(r.stdout) if r.returncode == 0 else {}
        check(r.returncode == 0 and "init_frame" not in doc and doc["background"]["cameras"] == 8 and
              doc["calibration"]["linked"] is True, f"attach: {r.stderr[-400:]}")
        for kind, src in (("background", bg), ("calibration", cal)):
            for c in range(8):
                a_, b_ = os.path.join(take, kind, f"cam{c}.frames"), os.path.join(src, f"cam{c}.frames")
                check(os.path.exists(a_) and not os.path.islink(a_) and os.path.samefile(a_, b_),
                      f"{kind}/cam{c}.frames is {src}'s log, hard-linked")
        r = run(fvv, "attach", take, "--background", bg, "--calibration", other_cal := cal + "-2")
        check(r.returncode != 0, f"a calibration session that does not exist: {r.stderr[-300:]}")
        variant(cal, other_cal, copies=True)  # other files: a second calibration take
        r = run(fvv, "attach", take, "--calibration", other_cal)
        check(r.returncode != 0 and "--force" in r.stderr, f"attaching again needs --force: {r.stderr[-300:]}")
        r = run(fvv, "attach", take, "--background", bg, "--calibration", other_cal, "--force")
        check(r.returncode == 0 and sorted(os.listdir(os.path.join(take, "calibration"))) == [f"cam{c}.frames" for c in range(8)],
              f"--force attaches again, leaving nothing else in the folder: {os.listdir(os.path.join(take, 'calibration'))} {r.stderr[-300:]}")
        # A copy attach made (as across file systems: one name only) is replaced by --force;
        # catches: every later attach refused once a copy was made.
        only = os.path.join(take, "background", "cam0.frames")
        os.remove(only)
        shutil.copy(os.path.join(bg, "cam0.frames"), only)
        r = run(fvv, "attach", take, "--background", bg, "--force")
        check(r.returncode == 0 and os.path.samefile(only, os.path.join(bg, "cam0.frames")),
              f"--force replaces a copy attach made (attached.json lists it): {r.stderr[-300:]}")
        # Catches: --force deleting a recording whose only copy is in the take (one attach did not
        # put there: another size than attached.json says).
        os.remove(only)
        shutil.copy(os.path.join(cal, "cam0.frames"), only)
        r = run(fvv, "attach", take, "--background", bg, "--force")
        check(r.returncode != 0 and "only copy" in r.stderr and os.path.getsize(only) == os.path.getsize(os.path.join(cal, "cam0.frames")),
              f"--force refuses to replace the only copy of a recording: {r.stderr[-300:]}")
        os.remove(only)
        r = run(fvv, "attach", take, "--background", bg, "--force")
        check(r.returncode == 0, f"and attaches once it is moved away: {r.stderr[-300:]}")

        # After: the stages run on the attached logs.
        r = run(fvv, "calibrate", "rig", take, "--json")
        if check(r.returncode == 0, f"calibrate rig on the attached calibration take: {r.stderr[-400:]}"):
            est = {c["id"]: c for c in json.load(open(os.path.join(take, "calibration.json")))["cameras"]}
            tru = {c["id"]: c for c in json.load(open(os.path.join(truth, "calibration.json")))["cameras"]}
            worst = max(1000 * math.dist(center(est[i]), center(tru[i])) for i in tru)
            # Without the close views (--close-views 0) the intrinsics are looser: 8 mm measured.
            check(worst < 20, f"every camera centre within 20 mm of the truth: {worst:.1f} mm")
        r = run(fvv, "silhouettes", take, "--no-contact-sheet")
        check(r.returncode == 0 and len(os.listdir(os.path.join(take, "silhouettes"))) >= 8,
              f"silhouettes on the attached background: {r.stderr[-400:]}")
        track = ["--frames", "1", "--passes", "1", "--bridge", "0", "--no-arm-search", "--shape", shape]
        r = run(fvv, "track", take, *track)
        check(r.returncode != 0 and f"fvv attach {take} --init-frame" in r.stderr,
              f"track without an init frame names fvv attach: {r.stderr[-300:]}")
        # `fvv process --init-frame` keeps it in init.json as attach does (calibrate: done by hand).
        r = run(fvv, "process", take, "--stages", "calibrate", "--init-frame", str(init))
        got = json.load(open(os.path.join(take, "init.json"))) if os.path.exists(os.path.join(take, "init.json")) else {}
        check(r.returncode == 0 and got == {"init_frame": init}, f"process --init-frame: {got} {r.stderr[-300:]}")
        r = run(fvv, "track", take, *track, "--json")
        doc = json.loads(r.stdout) if r.returncode == 0 else {}
        check(doc.get("init_frame") == init and f"initialization at frame {init}" in r.stderr,
              f"track starts at init.json's frame {init}: {doc.get('init_frame')} {r.stderr[-300:]}")
        r = run(fvv, "attach", take, "--init-frame", str(init + 1))
        check(r.returncode != 0 and "--force" in r.stderr, f"a second init frame needs --force: {r.stderr[-300:]}")
        with open(os.path.join(take, "init.json"), "w") as f:
            f.write('{"init_frame": "soon"}')
        r = run(fvv, "track", take, "--frames", "1", "--passes", "1")
        check(r.returncode != 0 and "init.json" in r.stderr and "--force" in r.stderr,
              f"a damaged init.json is named: {r.stderr[-300:]}")
    return finish("attach")


if __name__ == "__main__":
    sys.exit(main())
