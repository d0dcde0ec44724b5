#!/usr/bin/env python3
"""`fvv calibrate intrinsics|points|rig` against published numbers and the simulator's truth.

Cases (each check names the fault it catches):
  - DATA/calib/opencv-left (OpenCV's left01..14.jpg, reference_results.txt B): Zhang with the
    reference's settings (9x6, cornerSubPix 11x11, default flags, no view rejected) must give
    fx, fy, cx, cy within 0.5 px of OpenCV's published numbers (a wrong corner refinement, object
    point order or flag set moves them by pixels); Tsai must land within 1 % on f with an RMS no
    worse than 1.25x Zhang's (a wrong RAC sign or distortion direction does not converge there);
    the default outlier rule must reject a view and say why.
  - DATA/calib/heikkila-3d (491 3-D points, 768x576): Tsai's non-coplanar method must reach an
    RMS under 0.2 px (OpenCV's DLT + calibrateCamera reaches 0.07 px on it).
  - A simulated 8-camera session (fvv sim render): `fvv calibrate rig` must keep the truth
    (truth/calibration.json), reach an RMS under 0.3 px per camera, put every camera near its
    true centre and rotation with NO alignment (the floor board defines the world in both: a
    wrong floor convention or a board turned by 180 degrees puts cameras metres off), triangulate
    held-out corners within millimetres of the TRUE board corners (catches a scale, a chaining or
    a triangulation fault that the adjusted boards alone would hide), and find colour gains that match the true ones up to
    one factor per channel within 2 %.
  - Bad input: malformed ChArUco specs (each names its wrong part), a glob that matches nothing, a board never found, too few views, a malformed CSV
    (its line number), a wrong image size, a degenerate point set, a folder that is no session,
    a rig whose two cameras never see the board at once (both named):
    each a one-line `fvv: error:` naming the problem, exit status non-zero.

Usage: calibrate_test.py --fvv BIN --data DATADIR   (exit 77 = the real-data cases were skipped
because DATADIR/calib is absent; the simulated and bad-input cases still ran and passed).
"""
import glob
import json
import math
import os
import shutil
import subprocess
import struct
import sys
import tempfile

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from testlib import arg_parser, check, finish  # noqa: E402

OPENCV_B = {"fx": 536.07343, "fy": 536.01635, "cx": 342.37038, "cy": 235.53685, "rms": 0.408695}
# The target on the default simulated take is 5 mm and 0.1 degree (docs/calibration.md:
# worst 1.4-1.8 mm and 0.037-0.099 degree over seeds 1-5). The rotation bound has a little margin
# over the target (seed 1's cam7 reaches 0.099); both catch a regression to the first take's
# 18 mm / 0.36 degrees, the tangential terms fixed at 0 (0.13-0.14 degrees), and a wrong corner
# order, floor convention or chaining (metres, tens of degrees).
SIM_MAX_CENTER_MM = 5.0
SIM_MAX_ROTATION_DEG = 0.12
SIM_MAX_HELD_OUT_MM = 6.0  # worst corner (measured 3.6 mm; RMS 0.62-0.80 mm over seeds 1-5)
SIM_MAX_HELD_OUT_RMS_MM = 1.5


def run(fvv, args, expect_ok=True):
    p = subprocess.run([fvv] + args, capture_output=True, text=True, timeout=600)
    if expect_ok and p.returncode != 0:
        print(p.stderr, file=sys.stderr)
    return p


def expect_error(fvv, args, needle, what):
    p = run(fvv, args, expect_ok=False)
    lines = [l for l in p.stderr.splitlines() if l.startswith("fvv: error:")]
    check(p.returncode != 0 and len(lines) == 1 and needle in lines[0],
          f"{what}: expected one 'fvv: error:' line containing '{needle}', got rc={p.returncode} "
          f"stderr={p.stderr.strip()[-300:]!r}")


def params(report):
    return {p["name"]: p["value"] for p in report["parameters"]}


def opencv_left(fvv, data, tmp):
    imgs = os.path.join(data, "calib", "opencv-left", "left*.jpg")
    out = os.path.join(tmp, "zhang.json")
    p = run(fvv, ["calibrate", "intrinsics", "--images", imgs, "--pattern", "chessboard:9x6:1",
                  "--method", "zhang", "--reject-factor", "0", "--out", out, "--json"])
    if not check(p.returncode == 0, "opencv-left zhang: exit 0"):
        return
    z = json.loads(p.stdout)
    zp = params(z)
    for k in ("fx", "fy", "cx", "cy"):
        check(abs(zp[k] - OPENCV_B[k]) < 0.5,
              f"opencv-left zhang {k} = {zp[k]:.4f}, published {OPENCV_B[k]} (within 0.5 px)")
    check(abs(z["rms_px"] - OPENCV_B["rms"]) < 0.01, f"opencv-left zhang RMS {z['rms_px']:.4f} vs 0.4087")
    check(all(p["stddev"] > 0 for p in z["parameters"]), "zhang: every parameter has an uncertainty")
    cam = json.load(open(out))["cameras"][0]
    check(cam["distortion"]["model"] == "opencv" and abs(cam["K"][0][0] - zp["fx"]) < 1e-9,
          "zhang: CAM.json is a calibration.json with the reported K")
    print(f"  opencv-left zhang: fx {zp['fx']:.3f} fy {zp['fy']:.3f} cx {zp['cx']:.3f} cy {zp['cy']:.3f} "
          f"RMS {z['rms_px']:.4f}", file=sys.stderr)

    # The files as the shell expands an unquoted glob (zhang above: the pattern itself). Catches:
    # the expanded list refused as "arguments not expected".
    p = run(fvv, ["calibrate", "intrinsics", "--images", *sorted(glob.glob(imgs)), "--pattern", "chessboard:9x6:1",
                  "--method", "tsai", "--reject-factor", "0", "--out", os.path.join(tmp, "tsai.json"), "--json"])
    if check(p.returncode == 0, "opencv-left tsai: exit 0"):
        t = json.loads(p.stdout)
        tp = params(t)
        for k in ("fx", "fy"):
            check(abs(tp[k] / OPENCV_B[k] - 1) < 0.01, f"opencv-left tsai {k} = {tp[k]:.3f} within 1 % of {OPENCV_B[k]}")
        check(t["rms_px"] < 1.25 * z["rms_px"], f"opencv-left tsai RMS {t['rms_px']:.4f} comparable to zhang's")
        check([s["name"] for s in t["stages"]][:3] == ["linear (radial alignment, f, Tz)",
                                                      "non-linear: f, Tz, kappa1", "non-linear: all parameters"],
              "tsai: the three stages are reported")
        check(json.load(open(os.path.join(tmp, "tsai.json")))["cameras"][0]["distortion"]["model"] == "tsai",
              "tsai: CAM.json stores the tsai model")
        print(f"  opencv-left tsai: fx {tp['fx']:.3f} fy {tp['fy']:.3f} RMS {t['rms_px']:.4f}", file=sys.stderr)

    # The default outlier rule: left02 (4.8 px worst corner) is rejected, with the reason.
    p = run(fvv, ["calibrate", "intrinsics", "--images", imgs, "--pattern", "chessboard:9x6:1",
                  "--out", os.path.join(tmp, "z2.json"), "--json"])
    if check(p.returncode == 0, "opencv-left default rejection: exit 0"):
        r = json.loads(p.stdout)
        rejected = [v for v in r["views"] if v["rejected"]]
        check(len(rejected) >= 1 and all("outlier" in v["reason"] for v in rejected),
              f"opencv-left: outlier views rejected with a reason ({[v['name'] for v in rejected]})")

    # Bad input on real images.
    expect_error(fvv, ["calibrate", "intrinsics", "--images", imgs, "--pattern", "chessboard:10x7:1",
                       "--out", os.path.join(tmp, "x.json")], "never found", "board never found")
    expect_error(fvv, ["calibrate", "intrinsics", "--images",
                       os.path.join(data, "calib", "opencv-left", "left0[12].jpg"),
                       "--pattern", "chessboard:9x6:1", "--out", os.path.join(tmp, "x.json")],
                 "too few views", "two images for zhang")
    # Catches: a corner window wider than the squares accepted and its calibration written
    # (fx 427 against 536, RMS 9.6 px, exit 0).
    expect_error(fvv, ["calibrate", "intrinsics", "--images", imgs, "--pattern", "chessboard:9x6:1",
                       "--subpix-window", "30", "--out", os.path.join(tmp, "x.json")], "--max-rms",
                 "a corner window of 30 px")


def heikkila(fvv, data, tmp):
    pts = os.path.join(data, "calib", "heikkila-3d", "points.csv")
    p = run(fvv, ["calibrate", "points", "--points", pts, "--image-size", "768x576", "--method", "tsai",
                  "--out", os.path.join(tmp, "h.json"), "--json"])
    if check(p.returncode == 0, "heikkila tsai: exit 0"):
        r = json.loads(p.stdout)
        check(not r["coplanar"], "heikkila: the target is recognised as non-coplanar")
        check(r["rms_px"] < 0.2, f"heikkila tsai RMS {r['rms_px']:.4f} < 0.2 px")
        print(f"  heikkila tsai: RMS {r['rms_px']:.4f} px, f {params(r)['f']:.2f}", file=sys.stderr)
    p = run(fvv, ["calibrate", "points", "--points", pts, "--image-size", "768x576", "--method", "zhang",
                  "--out", os.path.join(tmp, "hz.json"), "--json"])
    if check(p.returncode == 0, "heikkila zhang: exit 0"):
        check(json.loads(p.stdout)["rms_px"] < 0.2, "heikkila zhang (DLT start) RMS < 0.2 px")
    expect_error(fvv, ["calibrate", "points", "--points", pts, "--image-size", "320x240", "--method", "tsai",
                       "--out", os.path.join(tmp, "x.json")], "outside the 320x240 image", "wrong image size")
    # Catches: Zhang writing a calibration that fits nothing, with exit 0: the target frame
    # mirrored (X and Y swapped, a left-handed frame: "RMS 1000 px", no point in front of the
    # camera), or the points shuffled (RMS 316 px).
    rows = [l.strip().split(",") for l in open(pts) if l.strip() and not l.startswith("#")]
    mirror, shuffled = os.path.join(tmp, "mirror.csv"), os.path.join(tmp, "shuffled.csv")
    with open(mirror, "w") as f:
        f.writelines(f"{r[1]},{r[0]},{r[2]},{r[3]},{r[4]}\n" for r in rows)
    with open(shuffled, "w") as f:
        f.writelines(f"{a[0]},{a[1]},{a[2]},{b[3]},{b[4]}\n" for a, b in zip(rows, rows[7:] + rows[:7]))
    for csv, needle in ((mirror, "behind the camera"), (shuffled, "do not fit one camera")):
        expect_error(fvv, ["calibrate", "points", "--points", csv, "--image-size", "768x576", "--method", "zhang",
                           "--out", os.path.join(tmp, "x.json")], needle, f"zhang on {os.path.basename(csv)}")
    check(not os.path.exists(os.path.join(tmp, "x.json")), "no calibration is written for them")


def center(c):
    R, t = c["R"], c["t"]
    return [-(R[0][k] * t[0] + R[1][k] * t[1] + R[2][k] * t[2]) for k in range(3)]


def rotation_deg(A, B):
    tr = sum(A[i][k] * B[i][k] for i in range(3) for k in range(3))
    return math.degrees(math.acos(max(-1.0, min(1.0, (tr - 1) / 2))))


def sim_session(fvv, tmp, name, *extra):
    """A one-frame simulated session tmp/name (its calibration take), or None when rendering failed."""
    s = os.path.join(tmp, name)
    p = run(fvv, ["sim", "render", "--motion", "builtin", "--out", s, "--frames", "1", *extra])
    return s if check(p.returncode == 0, f"sim render {' '.join(extra)}: exit 0") else None


def gain_spread(ratios):
    """How far per-camera gain ratios (estimate / truth, per channel) stray from one factor per
    channel: the largest relative difference from the channel's mean ratio."""
    mean = [sum(r_[k] for r_ in ratios) / len(ratios) for k in range(3)]
    return max(abs(r_[k] / mean[k] - 1) for r_ in ratios for k in range(3))


def simulated_rig(fvv, tmp, s):
    truth_path = os.path.join(s, "truth", "calibration.json")
    check(os.path.exists(truth_path), "the simulator writes truth/calibration.json")
    p = run(fvv, ["calibrate", "rig", s, "--json"])
    if not check(p.returncode == 0, "calibrate rig: exit 0"):
        return
    r = json.loads(p.stdout)
    est = json.load(open(os.path.join(s, "calibration.json")))
    truth = json.load(open(truth_path))
    check(est != truth, "calibration.json was replaced by the estimate, the truth kept in truth/")
    # Catches: a calibration run that overwrites the one before it with nothing kept.
    prev = os.path.join(s, "calibration.json.prev")
    check(os.path.exists(prev) and json.load(open(prev)) == truth, "the calibration it replaced is kept as .prev")
    check(abs(r["board_scale_ratio"] - 1) < 0.005, f"the two boards agree on the scale: {r['board_scale_ratio']}")
    # Catches: no check picture, or one of another layout than a tile per camera (at twice the
    # 320x240 size) and the plan, four to a row: 8 cameras + the plan = 3 rows of 640x480.
    pic = os.path.join(s, "calibration_check.png")
    if check(r.get("picture") == pic and os.path.exists(pic), f"the check picture: {r.get('picture')}"):
        with open(pic, "rb") as f:
            head = f.read(24)
        check(head[:8] == b"\x89PNG\r\n\x1a\n" and struct.unpack(">II", head[16:24]) == (4 * 640, 3 * 480),
              f"calibration_check.png is 2560x1440: {struct.unpack('>II', head[16:24])}")
    tc = {c["id"]: c for c in truth["cameras"]}
    ratios = []
    for c in est["cameras"]:
        t = tc[c["id"]]
        dc = 1000 * math.dist(center(c), center(t))
        dr = rotation_deg(c["R"], t["R"])
        check(dc < SIM_MAX_CENTER_MM, f"{c['id']}: centre {dc:.1f} mm from the truth (< {SIM_MAX_CENTER_MM})")
        check(dr < SIM_MAX_ROTATION_DEG, f"{c['id']}: rotation {dr:.3f} deg from the truth (< {SIM_MAX_ROTATION_DEG})")
        check(c["rms_px"] < 0.3, f"{c['id']}: RMS {c['rms_px']:.3f} px < 0.3")
        ratios.append([a / b for a, b in zip(c["color_gains"], t["color_gains"])])
        print(f"  {c['id']}: centre {dc:5.1f} mm, rotation {dr:.3f} deg, RMS {c['rms_px']:.3f} px", file=sys.stderr)
    spread = gain_spread(ratios)
    check(spread < 0.02, f"colour gains match the truth up to one factor per channel: spread {100 * spread:.2f} %")
    # Held-out corners against the TRUE corners of their frame (truth/calibration_targets.json).
    # The simulator's held-board poses are reflections (det R = -1: its board y runs down while
    # z faces the camera), so no right-handed corner labelling matches its indices: each point is
    # compared with the nearest true corner, unambiguous at errors far below the 130 mm square.
    targets = json.load(open(os.path.join(s, "truth", "calibration_targets.json")))
    frames = {f["frame"]: f for f in targets["frames"]}
    cols, rows = targets["board"]["cols"], targets["board"]["rows"]
    pts = r["held_out"]["points"]
    check(len(pts) >= 50, f"held-out corners triangulated: {len(pts)} (>= 50)")
    worst, sq = 0.0, 0.0
    for h in pts:
        f = frames[h["frame"]]
        R, t, s_m = f["R"], f["t"], f["square_m"]
        best = 1e9
        for j in range(rows):
            for i in range(cols):
                b = [i * s_m, j * s_m, 0.0]
                true = [sum(R[a][k] * b[k] for k in range(3)) + t[a] for a in range(3)]
                best = min(best, 1000 * math.dist(true, h["xyz"]))
        worst = max(worst, best)
        sq += best * best
    rms = math.sqrt(sq / max(1, len(pts)))
    check(rms < SIM_MAX_HELD_OUT_RMS_MM, f"held-out corners vs truth: RMS {rms:.2f} mm (< {SIM_MAX_HELD_OUT_RMS_MM})")
    check(worst < SIM_MAX_HELD_OUT_MM, f"held-out corners vs truth: worst {worst:.2f} mm (< {SIM_MAX_HELD_OUT_MM})")
    print(f"  rig: RMS {r['rms_px']:.3f} px, held-out {len(pts)} corners vs truth RMS {rms:.2f} mm, worst "
          f"{worst:.2f} mm (vs the adjusted boards {r['held_out']['rms_mm']:.2f} mm), colour spread "
          f"{100 * spread:.2f} %, {r['seconds']:.1f} s", file=sys.stderr)


# Catches: one camera that misses the white column (its calibration log cut before the white
# frame) costing every camera its colour gains, silently: the others must still match the
# truth up to one factor per channel, the cut one keep gain 1 and be named. And frames matched
# by position instead of trigger index: one damaged record in cam1's log (its reader skips it)
# shifted every later frame of cam1 against the others, and the take could not be calibrated
# at all ("the logs are not of the same instants", and fvv recover did not help).
def cut_camera_gains(fvv, tmp, s):
    log = os.path.join(s, "calibration", "cam3.frames")
    os.truncate(log, os.path.getsize(log) // 10)
    log1 = os.path.join(s, "calibration", "cam1.frames")
    with open(log1, "r+b") as f:  # a held-board frame early in the take
        f.seek(os.path.getsize(log1) // 4)
        b = f.read(1)
        f.seek(-1, os.SEEK_CUR)
        f.write(bytes([b[0] ^ 0xFF]))
    p = run(fvv, ["calibrate", "rig", s, "--json", "--out", os.path.join(tmp, "cut.json")])
    if not check(p.returncode == 0, f"calibrate rig with cam3's log cut and a record of cam1 damaged: {p.stderr[-300:]}"):
        return
    check("cam1.frames lacks 1 of the" in p.stderr, f"cam1's missing frame is said: {p.stderr[-400:]}")
    est = {c["id"]: c for c in json.load(open(os.path.join(tmp, "cut.json")))["cameras"]}
    true = {c["id"]: c for c in json.load(open(os.path.join(s, "truth", "calibration.json")))["cameras"]}
    for cid in ("cam1", "cam2"):
        dc = 1000 * math.dist(center(est[cid]), center(true[cid]))
        check(dc < SIM_MAX_CENTER_MM, f"{cid}: centre {dc:.1f} mm from the truth with cam1's frame lost (< {SIM_MAX_CENTER_MM})")
    r = json.loads(p.stdout)
    truth = {c["id"]: c for c in json.load(open(os.path.join(s, "truth", "calibration.json")))["cameras"]}
    cams = {c["id"]: c for c in r["cameras"]}
    check(cams["cam3"]["color_gains"] == [1.0, 1.0, 1.0] and cams["cam3"]["white_samples"] == 0,
          f"cam3 keeps gain 1: {cams['cam3']['color_gains']}")
    check("cam3" in p.stderr and "white column" in p.stderr, f"and is named: {p.stderr[-300:]}")
    # Catches: --white-frame on a frame with the board in it fitted as the white column (gains
    # about 0.5 on every camera, exit 0), and one past the logs only a vague warning.
    board_frame = r["floor_frame"]
    expect_error(fvv, ["calibrate", "rig", s, "--white-frame", str(board_frame), "--out", os.path.join(tmp, "w.json")],
                 "sees the board there", "a white frame showing the board")
    expect_error(fvv, ["calibrate", "rig", s, "--white-frame", "99999", "--out", os.path.join(tmp, "w.json")],
                 "hold frames 0..", "a white frame past the logs")
    # Catches: a wrong square size (the held board is 130 mm) calibrating the rig metres off
    # with a healthy RMS, and writing over the calibration.
    before = open(os.path.join(tmp, "cut.json"), "rb").read()
    expect_error(fvv, ["calibrate", "rig", s, "--board", "chessboard:7x5:100", "--out", os.path.join(tmp, "cut.json")],
                 "disagree on the scale by 30 %", "a held board's square size given 100 mm for 130")
    check(open(os.path.join(tmp, "cut.json"), "rb").read() == before, "the refused run leaves the calibration as it was")
    ratios = [[a / b for a, b in zip(c["color_gains"], truth[i]["color_gains"])]
              for i, c in cams.items() if i != "cam3"]
    spread = gain_spread(ratios)
    check(spread < 0.02, f"the other 7 cameras' gains match the truth up to one factor: spread {100 * spread:.2f} %")


def disconnected_rig(fvv, tmp):
    # Two cameras facing each other: each sees the held board only from the front when it faces
    # that camera, never both at once.
    s = sim_session(fvv, tmp, "simcal2", "--cameras", "2")
    if s:
        expect_error(fvv, ["calibrate", "rig", s, "--out", os.path.join(tmp, "x.json")],
                     "no board view is shared between cam1 and cam0", "rig: cameras not connected")
        # A pattern the session does not show (on this two-camera session: the search of every
        # frame for a board that is not there is a quarter of the 8-camera one's).
        expect_error(fvv, ["calibrate", "rig", s, "--board", "chessboard:9x6:130", "--floor-board",
                           "chessboard:9x6:250", "--out", os.path.join(tmp, "x.json")], "never found",
                     "rig: board never found")


def bad_input(fvv, tmp):
    expect_error(fvv, ["calibrate", "intrinsics", "--images", os.path.join(tmp, "nothing*.png"),
                       "--pattern", "chessboard:9x6:25", "--out", os.path.join(tmp, "x.json")],
                 "no file matches", "glob matching nothing")
    expect_error(fvv, ["calibrate", "intrinsics", "--images", os.path.join(tmp, "*.png"),
                       "--pattern", "chessboard:9x6", "--out", os.path.join(tmp, "x.json")],
                 "--pattern", "pattern without a square size")
    # ChArUco specs: each malformed part is named before any image is read (a bad spec must not
    # reach the detector, where it would only show as "never found").
    for spec, needle in [("charuco:9x7:30", "missing fields"),
                         ("charuco:9x7:30:30", "must be smaller than its square"),
                         ("charuco:9x7:30:22:DICT_9X9_9", "unknown dictionary 'DICT_9X9_9'"),
                         ("charuco:15x15:30:22:DICT_4X4_50", "needs 112 markers but DICT_4X4_50 has only 50"),
                         ("charuco:3x3:30:22", "only 4 inner corners")]:
        expect_error(fvv, ["calibrate", "intrinsics", "--images", os.path.join(tmp, "*.png"),
                           "--pattern", spec, "--out", os.path.join(tmp, "x.json")], needle, f"pattern {spec}")
    expect_error(fvv, ["calibrate", "rig", tmp, "--board", "charuco:9x7:30:22"], "fvv calibrate intrinsics only",
                 "rig --board charuco says where ChArUco boards are taken")
    csv = os.path.join(tmp, "bad.csv")
    with open(csv, "w") as f:
        f.write("# X,Y,Z,u,v\n1,2,3,4,5\n1,2,3,4\n")
    expect_error(fvv, ["calibrate", "points", "--points", csv, "--image-size", "640x480", "--out",
                       os.path.join(tmp, "x.json")], "bad.csv:3:", "malformed CSV names its line")
    line = os.path.join(tmp, "line.csv")
    with open(line, "w") as f:
        for i in range(12):
            f.write(f"{10 * i},0,0,{100 + 5 * i},200\n")
    expect_error(fvv, ["calibrate", "points", "--points", line, "--image-size", "640x480", "--method", "tsai",
                       "--out", os.path.join(tmp, "x.json")], "degenerate", "collinear points")
    expect_error(fvv, ["calibrate", "points", "--points", line, "--image-size", "640", "--out",
                       os.path.join(tmp, "x.json")], "--image-size", "malformed image size")
    expect_error(fvv, ["calibrate", "rig", tmp], "session.json", "rig on a folder that is no session")


# Catches: a false board accepted (at the grazing view of a portrait rig's cam2 the sector
# detector returned a lattice along the floor board's diagonals, every other point a square's
# middle: four of cam2's views and most of its corners were then rejected, 20 corners left), and
# a check picture that cannot hold portrait tiles (calibrate rig failed after writing
# calibration.json).
def portrait_rig(fvv, tmp):
    s = sim_session(fvv, tmp, "portrait", "--cameras", "7", "--size", "240x320", "--close-views", "0")
    if not s:
        return
    p = run(fvv, ["calibrate", "rig", s, "--json"])
    if not check(p.returncode == 0, f"calibrate rig of a portrait rig: {p.stderr[-400:]}"):
        return
    r = json.loads(p.stdout)
    check(os.path.exists(r.get("picture", "")), "its check picture")
    truth = {c["id"]: c for c in json.load(open(os.path.join(s, "truth", "calibration.json")))["cameras"]}
    est = {c["id"]: c for c in json.load(open(os.path.join(s, "calibration.json")))["cameras"]}
    for c in r["cameras"]:
        dc = 1000 * math.dist(center(est[c["id"]]), center(truth[c["id"]]))
        check(c["views_used"] == c["views_found"] and c["corners"] >= 150 and dc < SIM_MAX_CENTER_MM,
              f"portrait {c['id']}: {c['views_used']} of {c['views_found']} views, {c['corners']} corners used, "
              f"centre {dc:.1f} mm from the truth")


def main():
    ap = arg_parser(data_required=True)
    a = ap.parse_args()
    have_data = os.path.isdir(os.path.join(a.data, "calib"))
    with tempfile.TemporaryDirectory(prefix="fvv_calibrate_test.") as tmp:
        bad_input(a.fvv, tmp)
        if have_data:
            opencv_left(a.fvv, a.data, tmp)
            heikkila(a.fvv, a.data, tmp)
        # One rendered 8-camera session for both: the cut case works on a copy, made before the
        # first calibration replaces calibration.json.
        s = sim_session(a.fvv, tmp, "simcal")
        if s:
            cut = os.path.join(tmp, "simcut")
            shutil.copytree(s, cut)
            simulated_rig(a.fvv, tmp, s)
            cut_camera_gains(a.fvv, tmp, cut)
        portrait_rig(a.fvv, tmp)
        disconnected_rig(a.fvv, tmp)
    rc = finish("calibrate")
    if rc == 0 and not have_data:
        print(f"skipped the real-data cases: {a.data}/calib is absent", file=sys.stderr)
        return 77
    return rc


if __name__ == "__main__":
    sys.exit(main())
