"""Shared by the script tests (tests/*_test.py): collected failures and a common ending."""
import argparse
import json
import os
import socket
import sys
import time

FAILURES = []


def check(cond, what):
    """Records `what` as a failure unless `cond`; returns cond."""
    if not cond:
        FAILURES.append(what)
        print("FAIL:", what, file=sys.stderr)
    return cond


def finish(name):
    """The exit status after all cases: 1 if any failed."""
    if FAILURES:
        print(f"{len(FAILURES)} failures", file=sys.stderr)
        return 1
    print(f"all {name} cases passed", file=sys.stderr)
    return 0


def write_true_shape(session):
    """Writes SESSION/shape.json from the simulator's truth/actor.json (the actor's true shape),
    for tests of the texture and rendering stages that bypass tracking."""
    with open(os.path.join(session, "truth", "actor.json")) as f:
        actor = json.load(f)
    with open(os.path.join(session, "shape.json"), "w") as f:
        json.dump({"bone_scale": actor["bone_scale"], "bezier": actor["bezier"]}, f)


def double_calibrated_size(session, camera):
    """Doubles `camera`'s width and height in SESSION/calibration.json (a calibration of another
    resolution than the session's logs), for the tests that the stages name the mismatch."""
    path = os.path.join(session, "calibration.json")
    with open(path) as f:
        calib = json.load(f)
    cam = next(c for c in calib["cameras"] if c["id"] == camera)
    cam["width"], cam["height"] = 2 * cam["width"], 2 * cam["height"]
    with open(path, "w") as f:
        json.dump(calib, f)


def sim_daemon_config(path, name, root, port=None, cameras=(("cam0", "mono8", 320, 240),), rate=30,
                      trigger='role = "generator"', recording="", api="", camera=""):
    """Writes an fvv-captured config of sim cameras (id, pixel format, width, height) on a sim
    trigger at `rate` Hz to `path`; `port` puts the API on loopback; the other arguments are
    TOML lines added to their tables ([trigger], a whole [recording] table, [api], every
    camera). Returns `path`."""
    text = f'[daemon]\nname = "{name}"\nrecording_root = "{root}"\n'
    if port is not None:
        text += f'[api]\nbind = "127.0.0.1"\nport = {port}\n{api}\n'
    text += f'[trigger]\nbackend = "sim"\nrate_hz = {rate}\n{trigger}\n{recording}\n'
    for cid, fmt, w, h in cameras:
        text += (f'[[cameras]]\nid = "{cid}"\nbackend = "sim"\npixel_format = "{fmt}"\nwidth = {w}\n'
                 f'height = {h}\nfps = {rate}\nexposure_us = 5000\n{camera}\n')
    with open(path, "w") as f:
        f.write(text)
    return path


def wait_for_port(port, seconds=10):
    """True once something listens on 127.0.0.1:`port` (a daemon just started), within `seconds`."""
    end = time.time() + seconds
    while time.time() < end:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            return True
        except OSError:
            time.sleep(0.05)
    return False


def arg_parser(doc=None, captured_required=False, data_required=False):
    """The command line every script test takes (tests/CMakeLists.txt passes all three):
    --fvv BINARY, --captured BINARY (the capture daemon), --data DIR (../shared/data). A test
    adds its own options to the parser and calls parse_args()."""
    ap = argparse.ArgumentParser(description=doc.split("\n")[0] if doc else None)
    ap.add_argument("--fvv", required=True, help="the fvv binary")
    ap.add_argument("--captured", required=captured_required, help="the fvv-captured binary")
    ap.add_argument("--data", required=data_required, help="the shared data folder")
    return ap
