#!/usr/bin/env python3
"""`fvv motion inspect` against an independent forward-kinematics implementation.

This file parses BVH itself and evaluates every joint's world position with its own code
(standard library only), then compares `fvv motion inspect --json` on EVERY .bvh file under
DATA/mocap and on the synthetic fixtures in tests/data/bvh, at the first, middle and last frame,
for every joint (end sites included, named "<parent>_End"). Tolerance: |fvv - here| <= 1e-6 m +
1e-6 * |p| (both sides compute in double precision; the JSON carries 17 significant digits, so
real differences are ~1e-12 m; 1e-6 m is far below any conversion fault).

What it catches (each check says which):
  - wrong rotation order / axis / sign, wrong offset chaining, wrong end-site placement (FK);
  - a wrong unit, up axis or root-position reading on the real files, whose truth is stated in
    their SOURCE.txt (CMU 131: 0.056444 m, Y up; cmu-cc: cm, Y up, position channels added to
    the root OFFSET); for any other .bvh dropped into DATA/mocap the reading fvv reports is used
    and only the kinematics are checked;
  - a reading that leaves the feet off the floor: over every frame of every real file the
    lowest body joint must be within 0.10 m of height 0 (measured: CMU toe end sites -2.3 and
    +1.4 cm; the cmu-cc rig's toe joints are bone heads inside the foot, 4-7 cm above the sole;
    the wrong root reading of 005_02 would put them ~1 m underground);
  - the CLI contract: one JSON document on stdout with --json, a summary on stderr without it,
    `--help`, and one-line "fvv: error: FILE:LINE: ..." failures with a non-zero exit.

Usage: motion_inspect_test.py --fvv BIN --data DATADIR   (exit 77 = skipped: no DATA/mocap).
"""
import json
import math
import os
import re
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from testlib import arg_parser  # noqa: E402
FIXTURES = os.path.join(HERE, "data", "bvh")
CMU_UNIT = 0.056444

# Stated truth: (metres per unit, up axis, root-position mode or None where both readings agree
# because every joint with position channels has a zero OFFSET).
REAL_TRUTH = {
    "cmu-131": (CMU_UNIT, "y", None),
    "cmu-cc/005_02.bvh": (0.01, "y", "add"),
    "cmu-cc": (0.01, "y", None),
}
FIXTURE_TRUTH = {  # make_fixtures.py says how each was written
    "stick_cm_add.bvh": (0.01, "y", "add"),
    "stick_cm_replace.bvh": (0.01, "y", "replace"),
    "stick_six_channels.bvh": (0.01, "y", "replace"),
    "stick_in_zup.bvh": (0.0254, "z", "add"),
    "stick_mm_crlf_noindent.bvh": (0.001, "y", "add"),
}

failures = []


def fail(msg):
    failures.append(msg)
    print("FAIL: " + msg, file=sys.stderr)


# ----------------------------------------------------------------------------------------------
# An independent BVH reader and forward kinematics.

def parse_bvh(path):
    """Returns (joints, frame_time, frames). joints: dicts with name, parent, offset, channels
    (lower-case names, e.g. 'zrotation'), end. Keywords in any case, any line ends, braces
    anywhere, names to the end of the line."""
    with open(path, "rb") as f:
        text = f.read().decode("utf-8-sig")
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    tokens = []  # (token, line index, is-first-token-of-rest)
    for n, line in enumerate(lines):
        for t in line.split():
            tokens.append((t, n))
    joints, stack, pending = [], [], None
    i = 0
    while i < len(tokens):
        t, n = tokens[i]
        k = t.upper()
        i += 1
        if k in ("ROOT", "JOINT", "END"):
            words = []
            while i < len(tokens) and tokens[i][1] == n and tokens[i][0] != "{":
                words.append(tokens[i][0])
                i += 1
            if k == "END":
                if words and words[0].upper() == "SITE":
                    words = words[1:]
                name = " ".join(words) if words else None
                pending = dict(name=name, parent=stack[-1], offset=[0.0] * 3, channels=[],
                               end=True)
            else:
                pending = dict(name=" ".join(words), parent=stack[-1] if stack else -1,
                               offset=[0.0] * 3, channels=[], end=False)
        elif t == "{":
            joints.append(pending)
            stack.append(len(joints) - 1)
        elif t == "}":
            stack.pop()
        elif k == "OFFSET":
            joints[stack[-1]]["offset"] = [float(tokens[i + a][0]) for a in range(3)]
            i += 3
        elif k == "CHANNELS":
            count = int(tokens[i][0])
            joints[stack[-1]]["channels"] = [tokens[i + 1 + c][0].lower() for c in range(count)]
            i += 1 + count
        elif k == "MOTION":
            break
    # End-site names: as given, else "<parent>_End", numbered if that repeats a joint's name.
    used = {j["name"] for j in joints if not j["end"]}
    for j in joints:
        if j["end"]:
            base = j["name"] or joints[j["parent"]]["name"] + "_End"
            name, k = base, 2
            while name in used:
                name, k = base + str(k), k + 1
            used.add(name)
            j["name"] = name
    # MOTION: "Frames: N", "Frame Time: T", then one frame per non-blank line.
    rest = [l.strip() for l in lines[tokens[i - 1][1] + 1:] if l.strip()]
    frame_count = int(rest[0].split(":", 1)[1])
    frame_time = float(rest[1].split(":", 1)[1])
    frames = [[float(v) for v in l.split()] for l in rest[2:2 + frame_count]]
    assert len(frames) == frame_count, path
    return joints, frame_time, frames


def rotation(axis, degrees):
    a = math.radians(degrees)
    c, s = math.cos(a), math.sin(a)
    if axis == "x":
        return [[1, 0, 0], [0, c, -s], [0, s, c]]
    if axis == "y":
        return [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    return [[c, -s, 0], [s, c, 0], [0, 0, 1]]


def matmul(a, b):
    return [[a[r][0] * b[0][c] + a[r][1] * b[1][c] + a[r][2] * b[2][c] for c in range(3)]
            for r in range(3)]


def matvec(a, v):
    return [a[r][0] * v[0] + a[r][1] * v[1] + a[r][2] * v[2] for r in range(3)]


def world_positions(joints, values, metres_per_unit, up, mode):
    """Every joint's position in metres, fvv world (+Z up; Y-up files: (x, y, z) -> (x, -z, y))."""
    rots, poss = [], []
    ci = 0
    for j in joints:
        t = list(j["offset"])
        r = [[1, 0, 0], [0, 1, 0], [0, 0, 1]]
        for ch in j["channels"]:
            v = values[ci]
            ci += 1
            axis = ch[0]
            if ch.endswith("position"):
                idx = "xyz".index(axis)
                t[idx] = v if mode == "replace" else t[idx] + v
            else:
                r = matmul(r, rotation(axis, v))
        if j["parent"] < 0:
            rots.append(r)
            poss.append(t)
        else:
            pr, pp = rots[j["parent"]], poss[j["parent"]]
            rots.append(matmul(pr, r))
            d = matvec(pr, t)
            poss.append([pp[0] + d[0], pp[1] + d[1], pp[2] + d[2]])
    out = []
    for p in poss:
        w = (p[0], -p[2], p[1]) if up == "y" else (p[0], p[1], p[2])
        out.append([metres_per_unit * c for c in w])
    return out


# ----------------------------------------------------------------------------------------------

def run(fvv, *args):
    return subprocess.run([fvv, *args], capture_output=True, text=True, timeout=120)


def inspect_json(fvv, path, frame, extra=()):
    r = run(fvv, "motion", "inspect", path, "--frame", str(frame), "--json", *extra)
    if r.returncode != 0:
        fail(f"{path} frame {frame}: exit {r.returncode}: {r.stderr.strip()}")
        return None
    try:
        return json.loads(r.stdout)  # exactly one document, or this raises
    except json.JSONDecodeError as e:
        fail(f"{path} frame {frame}: stdout is not one JSON document: {e}")
        return None


def check_file(fvv, path, truth, check_floor):
    """Compares fvv with the FK here at the first, middle and last frame. truth: (unit, up,
    mode-or-None) or None to use fvv's reported reading."""
    joints, frame_time, frames = parse_bvh(path)
    n = len(frames)
    first = inspect_json(fvv, path, 0)
    if first is None:
        return
    unit, up, mode = first["metres_per_unit"], first["up"], first["root_position"]
    if truth is not None:
        t_unit, t_up, t_mode = truth
        # Catches: a wrong unit / up / root-position detection on this file.
        if abs(unit - t_unit) > 1e-12 or up != t_up or (t_mode and mode != t_mode):
            fail(f"{path}: read as unit {unit} up {up} root {mode}, truth is {truth}; "
                 f"notes: {first.get('notes')}")
        unit, up = t_unit, t_up
        mode = t_mode or mode
    else:
        print(f"  {path}: no stated truth, checking kinematics with fvv's reading "
              f"({unit} m/unit, {up} up, {mode})", file=sys.stderr)
    if abs(first["fps"] - 1.0 / frame_time) > 1e-9 * first["fps"] or first["frames"] != n:
        fail(f"{path}: fps {first['fps']} frames {first['frames']}, expected "
             f"{1.0 / frame_time} and {n}")
    names = [j["name"] for j in joints]
    worst = 0.0
    for frame in sorted({0, n // 2, n - 1}):
        doc = first if frame == 0 else inspect_json(fvv, path, frame)
        if doc is None:
            continue
        # Catches: joints missing, renamed, or extra (end sites under their documented names).
        if set(doc["joints"]) != set(names):
            fail(f"{path}: joint names differ: only fvv {sorted(set(doc['joints']) - set(names))}"
                 f", only here {sorted(set(names) - set(doc['joints']))}")
            continue
        expected = world_positions(joints, frames[frame], unit, up, mode)
        for name, p in zip(names, expected):
            q = doc["joints"][name]
            d = math.dist(p, q)
            worst = max(worst, d)
            # Catches: any kinematic or conversion fault on this joint.
            if d > 1e-6 + 1e-6 * math.hypot(*p):
                fail(f"{path} frame {frame} {name}: fvv {q}, expected {p} ({d:.3g} m apart)")
    print(f"  {os.path.basename(path)}: {len(names)} joints x {len(set([0, n // 2, n - 1]))} "
          f"frames, worst difference {worst:.2g} m", file=sys.stderr)
    if check_floor:
        has_child = {j["parent"] for j in joints}
        body = [i for i, j in enumerate(joints) if not (j["parent"] < 0 and i in has_child)]
        lowest = math.inf
        for values in frames:
            pos = world_positions(joints, values, unit, up, mode)
            lowest = min(lowest, min(pos[i][2] for i in body))
        # Catches: a root reading (add/replace), unit or up axis that lifts or sinks the body.
        if abs(lowest) > 0.10:
            fail(f"{path}: the lowest joint over the clip is at {lowest:.3f} m, not on the floor")
        print(f"    lowest body joint over all {n} frames: {lowest * 100:.1f} cm",
              file=sys.stderr)


def check_cli(fvv, tmp):
    add = os.path.join(FIXTURES, "stick_cm_add.bvh")
    # Human summary: stderr only (ARCHITECTURE.md), naming what was detected.
    r = run(fvv, "motion", "inspect", add)
    if r.returncode != 0 or r.stdout or not all(
            k in r.stderr for k in ("unit:", "up:", "root pos", "height:", "LeftToe_End")):
        fail(f"summary: exit {r.returncode}, stdout {r.stdout[:80]!r}, stderr {r.stderr[:300]!r}")
    r = run(fvv, "motion", "inspect", "--help")
    if r.returncode != 0 or "--frame" not in r.stdout or "--unit" not in r.stdout:
        fail(f"--help: exit {r.returncode}: {r.stdout[:200]!r}")

    # Overrides: read the cm file as inches, Z up, replace; positions from the FK here.
    doc = inspect_json(fvv, add, 1, ("--unit", "in", "--up", "z", "--root-position", "replace"))
    if doc:
        joints, _, frames = parse_bvh(add)
        expected = world_positions(joints, frames[1], 0.0254, "z", "replace")
        for j, p in zip(joints, expected):
            if math.dist(p, doc["joints"][j["name"]]) > 1e-9:
                fail(f"--unit in --up z --root-position replace: {j['name']} "
                     f"{doc['joints'][j['name']]} != {p}")
        if (doc["unit"], doc["up"], doc["root_position"]) != ("in", "z", "replace"):
            fail(f"overrides not reported: {doc['unit']} {doc['up']} {doc['root_position']}")
    doc = inspect_json(fvv, add, 0, ("--unit", "0.02"))
    if doc and abs(doc["joints"]["Head_End"][2] - 3.5) > 1e-9:
        fail(f"--unit 0.02: Head_End at {doc['joints']['Head_End']}, expected z 3.5")

    # Failures: non-zero exit, nothing on stdout, exactly one line "fvv: error: ...".
    bad = os.path.join(tmp, "cut.bvh")
    with open(add) as f:
        text = f.read()
    with open(bad, "w") as f:
        f.write(text[: text.rindex("\n", 0, len(text) - 1)] + "\n")  # last frame cut off
    bad_line = text.count("\n") - 1
    cases = [
        (["motion", "inspect", add, "--frame", "4"], r"^fvv: error: .*--frame 4 is out of range"),
        (["motion", "inspect", add, "--frame", "-1"], r"^fvv: error: .*out of range"),
        (["motion", "inspect", bad], r"^fvv: error: " + re.escape(bad) + ":" + str(bad_line) +
         r": the file ends after 3 of the 4 frames"),
        (["motion", "inspect", os.path.join(tmp, "absent.bvh")], r"^fvv: error: .*no such file"),
        (["motion", "inspect", add, "--unit", "furlong"], r"^fvv: error: --unit: "),
        (["motion", "inspect", add, "--up", "x"], r"^fvv: error: --up: "),
        (["motion", "inspect", add, "--root-position", "both"], r"^fvv: error: --root-position"),
        (["motion", "inspect", add, "--frame", "one"], r"^fvv: error: "),
        (["motion", "inspect"], r"^fvv: error: "),
        (["motion"], r"^fvv: error: "),
    ]
    # Catches: retargeting that gives NaN without a word for a skeleton without OFFSETs (its
    # hips at one point), that allocates without bound for a short file that claims hours
    # (std::bad_alloc), and a rest pose taken with every position channel 0 for a file whose
    # 6 channels per joint replace the OFFSETs (every joint at the origin).
    for name in sorted(FIXTURE_TRUTH):
        r = run(fvv, "motion", "retarget", os.path.join(FIXTURES, name), "--json")
        err = json.loads(r.stdout)["mean_error_m"] if r.returncode == 0 else None
        if err is None or not err < 0.01:
            fail(f"retarget {name}: exit {r.returncode}, mean error {err} m: {r.stderr.strip()[-200:]}")
    flat = os.path.join(tmp, "no_offsets.bvh")
    with open(flat, "w") as f:
        f.write(re.sub(r"OFFSET [^\n]*", "OFFSET 0 0 0", text))
    hours = os.path.join(tmp, "hours.bvh")
    with open(hours, "w") as f:
        f.write(re.sub(r"Frame Time: [^\n]*", "Frame Time: 3600", text))
    cases += [
        (["motion", "retarget", flat, "--json"], r"^fvv: error: .*OFFSETs of zero"),
        (["motion", "retarget", hours, "--fps", "1000"], r"^fvv: error: .*more than 1000000.*--fps"),
    ]
    for args, pattern in cases:
        r = run(fvv, *args)
        lines = r.stderr.strip().split("\n")
        # Catches: a crash, exit 0 on bad input, output on stdout, or an unhelpful message.
        if r.returncode == 0 or r.returncode < 0 or r.stdout or len(lines) != 1 or not re.search(
                pattern, lines[0]):
            fail(f"{' '.join(args[2:]) or args}: exit {r.returncode}, stdout {r.stdout[:80]!r}, "
                 f"stderr {r.stderr.strip()!r}; wanted /{pattern}/")


def main():
    ap = arg_parser(__doc__, data_required=True)
    args = ap.parse_args()

    print("fixtures (tests/data/bvh):", file=sys.stderr)
    for name, truth in sorted(FIXTURE_TRUTH.items()):
        check_file(args.fvv, os.path.join(FIXTURES, name), truth, check_floor=True)
    with tempfile.TemporaryDirectory() as tmp:
        check_cli(args.fvv, tmp)

    mocap = os.path.join(args.data, "mocap")
    real = []
    if os.path.isdir(mocap):
        for dirpath, _, files in os.walk(mocap):
            real += [os.path.join(dirpath, f) for f in files if f.lower().endswith(".bvh")]
    if real:
        print(f"real files ({mocap}):", file=sys.stderr)
    for path in sorted(real):
        rel = os.path.relpath(path, mocap).replace(os.sep, "/")
        truth = REAL_TRUTH.get(rel, REAL_TRUTH.get(rel.split("/")[0]))
        check_file(args.fvv, path, truth, check_floor=True)

    if failures:
        print(f"{len(failures)} failure(s)", file=sys.stderr)
        return 1
    if not real:
        print(f"SKIP: no .bvh files under {mocap} (public mocap data); fixtures passed",
              file=sys.stderr)
        return 77
    print("all passed", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
