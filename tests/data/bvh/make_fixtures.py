#!/usr/bin/env python3
"""Writes the synthetic BVH fixtures in this folder (run it again after changing it; the output is
committed). One stick figure, 175 cm tall, standing with its toes on the floor in frame 0, written
in several encodings that must all read to the SAME world positions (core/bvh_test.cpp and
tests/motion_inspect_test.py check that):

  stick_cm_add.bvh              cm, Y up, root OFFSET = hip height, root channels ADD to it
  stick_cm_replace.bvh          cm, Y up, root OFFSET = hip height, channels hold the full position
  stick_six_channels.bvh        cm, Y up, every joint has 6 channels repeating its OFFSET (replace)
  stick_in_zup.bvh              inches, Z up (offsets and rotations re-expressed about Z)
  stick_mm_crlf_noindent.bvh    mm, CRLF line ends, no indentation at all

Frames: 0 rest pose; 1 root moved (10, 2, -5) cm and turned 90 degrees about the vertical;
2 left hip flexed 90 degrees, left elbow bent 90 degrees; 3 every rotation channel at a
pseudo-random angle in [-30, 30] degrees, root at (3, 1, 4) cm.
"""
import os

HERE = os.path.dirname(os.path.abspath(__file__))

# name, parent, offset (cm, Y up), rotation channel order
SKELETON = [
    ("Hips", None, (0, 95, 0), "ZYX"),
    ("LeftUpLeg", "Hips", (10, -5, 0), "ZXY"),
    ("LeftLeg", "LeftUpLeg", (0, -42, 0), "ZXY"),
    ("LeftFoot", "LeftLeg", (0, -42, 0), "ZXY"),
    ("LeftToe", "LeftFoot", (0, -6, 12), "ZXY"),
    ("LeftToe_End", "LeftToe", (0, 0, 5), None),
    ("RightUpLeg", "Hips", (-10, -5, 0), "ZXY"),
    ("RightLeg", "RightUpLeg", (0, -42, 0), "ZXY"),
    ("RightFoot", "RightLeg", (0, -42, 0), "ZXY"),
    ("RightToe", "RightFoot", (0, -6, 12), "ZXY"),
    ("RightToe_End", "RightToe", (0, 0, 5), None),
    ("Spine", "Hips", (0, 10, 0), "ZYX"),
    ("Chest", "Spine", (0, 20, 0), "ZYX"),
    ("Neck", "Chest", (0, 25, 0), "ZYX"),
    ("Head", "Neck", (0, 10, 0), "ZYX"),
    ("Head_End", "Head", (0, 15, 0), None),
    ("LeftArm", "Chest", (18, 22, 0), "YXZ"),
    ("LeftForeArm", "LeftArm", (28, 0, 0), "XZY"),
    ("LeftHand", "LeftForeArm", (25, 0, 0), "XYZ"),
    ("LeftHand_End", "LeftHand", (8, 0, 0), None),
    ("RightArm", "Chest", (-18, 22, 0), "YZX"),
    ("RightForeArm", "RightArm", (-28, 0, 0), "ZXY"),
    ("RightHand", "RightForeArm", (-25, 0, 0), "ZYX"),
    ("RightHand_End", "RightHand", (-8, 0, 0), None),
]


def frames():
    """Per frame: root position added to OFFSET (cm), and {joint: {axis: degrees}}."""
    out = [((0, 0, 0), {}), ((10, 2, -5), {"Hips": {"Y": 90}}),
           ((0, 0, 0), {"LeftUpLeg": {"X": -90}, "LeftForeArm": {"Y": 90}})]
    seed = 12345
    rand = {}
    for name, _, _, order in SKELETON:
        if order:
            rand[name] = {}
            for axis in order:
                seed = (seed * 1103515245 + 12345) % (1 << 31)
                rand[name][axis] = round(-30 + 60 * seed / (1 << 31), 2)
    out.append(((3, 1, 4), rand))
    return out


def num(v):
    s = f"{v:.6f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


# Y-up -> Z-up: (x, y, z) -> (x, -z, y); a rotation about X stays about X, about Y becomes about
# Z, about Z becomes about -Y (conjugation by that rotation). Position channels map like offsets.
def to_zup_vec(v):
    return (v[0], -v[2], v[1])


ZUP_ROT = {"X": ("X", 1), "Y": ("Z", 1), "Z": ("Y", -1)}


def write(path, unit_cm, zup=False, mode="add", six=False, crlf=False, indent=True):
    scale = 1.0 / unit_cm  # file units per cm
    children = {}
    for j in SKELETON:
        children.setdefault(j[1], []).append(j)
    lines = ["HIERARCHY"]
    channel_plan = []  # (joint name, kind, file axis, sign) per channel, in file order

    def vec(v):
        v = to_zup_vec(v) if zup else v
        return tuple(c * scale for c in v)

    def emit(joint, depth):
        name, parent, offset, order = joint
        pad = "\t" * depth if indent else ""
        if order is None:
            lines.append(pad + "End Site")
        else:
            lines.append(pad + ("ROOT " if parent is None else "JOINT ") + name)
        lines.append(pad + "{")
        inner = "\t" * (depth + 1) if indent else ""
        off = offset
        if parent is None and six:
            off = (0, 0, 0)
        lines.append(inner + "OFFSET " + " ".join(num(c) for c in vec(off)))
        if order is not None:
            chans = []
            if parent is None or six:
                for a in "XYZ":
                    chans.append(("pos", a))
            for a in order:
                chans.append(("rot", a))
            names = []
            for kind, a in chans:
                fa, sign = (ZUP_ROT[a] if zup else (a, 1))
                if kind == "pos" and zup:
                    fa, sign = {"X": ("X", 1), "Y": ("Z", 1), "Z": ("Y", -1)}[a]
                names.append(fa + ("position" if kind == "pos" else "rotation"))
                channel_plan.append((name, kind, a, sign))
            # Position channels are listed X Y Z in the file whatever the mapping.
            if zup and (parent is None or six):
                pos_sorted = sorted(range(3), key=lambda i: names[i])
                names[0:3] = [names[i] for i in pos_sorted]
                plan = channel_plan[-len(names):]
                plan[0:3] = [plan[i] for i in pos_sorted]
                channel_plan[-len(names):] = plan
            lines.append(inner + f"CHANNELS {len(names)} " + " ".join(names))
            for child in children.get(name, []):
                emit(child, depth + 1)
        lines.append(pad + "}")

    emit(SKELETON[0], 0)
    lines.append("MOTION")
    fr = frames()
    lines.append(f"Frames: {len(fr)}")
    lines.append("Frame Time: 0.0333333")
    offsets = {j[0]: j[2] for j in SKELETON}
    for root_pos, rots in fr:
        vals = []
        for name, kind, axis, sign in channel_plan:
            i = "XYZ".index(axis)
            if kind == "rot":
                vals.append(sign * rots.get(name, {}).get(axis, 0.0))
                continue
            if name == "Hips":
                base = (0, 0, 0) if mode == "add" and not six else offsets["Hips"]
                p = tuple(b + r for b, r in zip(base, root_pos))
            else:
                p = offsets[name]  # six-channel joints repeat their OFFSET
            vals.append(sign * p[i] * scale)
        lines.append(" ".join(num(v) for v in vals))
    nl = "\r\n" if crlf else "\n"
    with open(os.path.join(HERE, path), "w", newline="") as f:
        f.write(nl.join(lines) + nl)


if __name__ == "__main__":
    write("stick_cm_add.bvh", 1.0)
    write("stick_cm_replace.bvh", 1.0, mode="replace")
    write("stick_six_channels.bvh", 1.0, mode="replace", six=True)
    write("stick_in_zup.bvh", 2.54, zup=True)
    write("stick_mm_crlf_noindent.bvh", 0.1, crlf=True, indent=False)
