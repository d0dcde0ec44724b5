#!/usr/bin/env python3
"""glTF output checked by real peers: the Khronos glTF validator and three.js' GLTFLoader.

Catches: glTF files that TinyGLTF reads back but other tools reject (bad accessor bounds, buffer
alignment, animation samplers, node hierarchy), i.e. files Blender or a three.js viewer would
not open. Skips (77) when node or the tests/js packages are not installed (scripts/test.sh
installs them with npm ci).
"""
import json
import os
import shutil
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from testlib import arg_parser  # noqa: E402
JS = os.path.join(HERE, "js")


def check(glb, expect_animation):
    out = subprocess.run(["node", os.path.join(JS, "check_gltf.mjs"), glb],
                         capture_output=True, text=True, timeout=120)
    line = out.stdout.strip().splitlines()[-1] if out.stdout.strip() else "{}"
    result = json.loads(line)
    ok = out.returncode == 0 and result.get("validator_errors") == 0
    ok = ok and result.get("meshes") == 16 and result.get("triangles", 0) > 18000
    if expect_animation:
        ok = ok and result.get("animations") == 1 and result.get("tracks") == 17
        ok = ok and result.get("duration_s", 0) > 1.0
    print(os.path.basename(glb), json.dumps(result))
    if not ok:
        print("FAIL:", out.stderr[-2000:], file=sys.stderr)
    return ok


def main():
    ap = arg_parser()
    args = ap.parse_args()
    if shutil.which("node") is None:
        print("SKIP: node is not installed")
        return 77
    if not os.path.isdir(os.path.join(JS, "node_modules", "gltf-validator")):
        print("SKIP: tests/js packages are not installed (run: npm ci --prefix tests/js)")
        return 77
    tmp = tempfile.mkdtemp(prefix="fvv_gltf_")
    try:
        static = os.path.join(tmp, "model.glb")
        subprocess.run([args.fvv, "model", "export", "--pose", "init", "--gltf", static],
                       check=True, timeout=120)
        animated = os.path.join(tmp, "walk.glb")
        subprocess.run([args.fvv, "model", "export", "--animate", "builtin", "--fps", "30",
                        "--gltf", animated], check=True, timeout=120)
        ok = check(static, False)
        ok = check(animated, True) and ok
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    print("1 passed, 0 failed" if ok else "0 passed, 1 failed")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
