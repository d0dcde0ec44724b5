"""What the bench/ table scripts share: running fvv and rendering a clip's simulated session."""
import os
import subprocess
import sys


def run(*args):
    """Runs a command; exits naming it and the end of its stderr when it fails. Returns its stdout."""
    args = [str(a) for a in args]
    r = subprocess.run(args, capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"{' '.join(args)}: {r.stderr.strip()[-1500:]}")
    return r.stdout


def motion_name(motion):
    """'builtin', or the clip's file name without .bvh."""
    return motion if motion == "builtin" else os.path.splitext(os.path.basename(motion))[0]


def render_session(fvv, motion, session, frames, *extra):
    """`fvv sim render` of `frames` frames of the motion after the initialization pose, or the whole
    motion when it is shorter (the simulator refuses with "has only ..."). Returns the --frames
    arguments used ([] for the whole motion), for rendering the same take again."""
    args = [fvv, "sim", "render", "--motion", motion, "--out", session, *extra]
    r = subprocess.run([*args, "--frames", str(frames)], capture_output=True, text=True)
    if r.returncode == 0:
        return ["--frames", str(frames)]
    if "has only" not in r.stderr:
        sys.exit(f"sim render {motion}: {r.stderr.strip()}")
    run(*args)
    return []
