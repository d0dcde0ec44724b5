#!/usr/bin/env python3
"""The status page of fvv-captured in a real browser: headless Chromium loads GET /, runs its
script against the live API of a recording daemon, and must show what a technician needs.

Chromium may contact Google's services on its own, so the browser and the daemon run inside a
network namespace of their own (the script re-runs itself under `unshare -n`): nothing leaves.
"""
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from testlib import arg_parser, check, finish, sim_daemon_config, wait_for_port  # noqa: E402

SKIP = 77


def chromium():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return shutil.which(name)
    return None


# Catches: a status page whose script fails against the real API (a renamed JSON field, an
# exception in the page, thumbnails that never load) so that a technician sees a frozen or
# empty page while cameras record: after a few seconds in Chromium the page must say
# "recording", name the session, list both cameras with their serials and frame counts above
# zero, show no error, and have a JPEG thumbnail in each camera's card.
def test_page(captured, browser, tmp, keep_png):
    port = random.randint(20000, 60000)
    root = os.path.join(tmp, "rec")
    cfg = sim_daemon_config(os.path.join(tmp, "d.toml"), "page-host", root, port,
                            cameras=[("cam0", "rgb8", 320, 240), ("cam1", "bayer_rggb8", 320, 240)])
    d = subprocess.Popen([captured, "--config", cfg], stderr=subprocess.PIPE, text=True)
    try:
        wait_for_port(port)
        req = urllib.request.Request(f"http://127.0.0.1:{port}/v1/takes", data=b'{"session": "pagetake"}',
                                     method="POST")
        urllib.request.urlopen(req, timeout=5).close()
        time.sleep(1.5)
        profile = os.path.join(tmp, "profile")
        common = [browser, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  f"--user-data-dir={profile}", "--window-size=1280,800", "--virtual-time-budget=6000"]
        r = subprocess.run(common + ["--dump-dom", f"http://127.0.0.1:{port}/"], capture_output=True,
                           text=True, timeout=120)
        dom = r.stdout
        check(r.returncode == 0 and "<main" in dom, f"Chromium rendered the page: {r.stderr[-500:]}")
        check(re.search(r'id="state" class="state recording">recording<', dom) is not None,
              "the page says recording")
        check('id="session">pagetake<' in dom, "the page names the session")
        for cam, serial in (("cam0", "SIM-cam0"), ("cam1", "SIM-cam1")):
            check(f"<h2>{cam} <small>sim {serial}" in dom, f"{cam}'s card with its serial")
        frames = [int(x) for x in re.findall(r'<td class="frames">(\d+)</td>', dom)]
        check(len(frames) == 2 and all(n > 0 for n in frames), f"frame counts above zero: {frames}")
        # The frames on the disk as of the last sync: at most the frames, and above 0 once the
        # take is 2 s old (a log is synced 1 s after its oldest unsynced frame).
        synced = [int(x) for x in re.findall(r'<td class="synced">(\d+)</td>', dom)]
        check(len(synced) == 2 and all(s <= f and (f < 60 or s > 0) for s, f in zip(synced, frames)),
              f"synced frames shown, at most the frames, not 0 after 2 s: {synced} of {frames}")
        check(len(re.findall(r'<img alt="cam\d preview" src="blob:', dom)) == 2, "a thumbnail in each card")
        check(re.search(r'<div id="error"></div>', dom) is not None, "no error on the page")
        shot = os.path.join(tmp, "status.png")
        subprocess.run(common + [f"--screenshot={shot}", f"http://127.0.0.1:{port}/"], capture_output=True,
                       timeout=120)
        check(os.path.exists(shot) and os.path.getsize(shot) > 20000, "a screenshot of the page")
        if keep_png and os.path.exists(shot):
            shutil.copy(shot, keep_png)
    finally:
        d.send_signal(signal.SIGTERM)
        d.communicate(timeout=20)


def main():
    ap = arg_parser(__doc__, captured_required=True)
    ap.add_argument("--screenshot", help="also keep the page's screenshot here")
    args = ap.parse_args()
    browser = chromium()
    if browser is None:
        print("SKIP: no Chromium (apt-get install chromium)", file=sys.stderr)
        return SKIP
    if os.environ.get("FVV_IN_NETNS") != "1":
        cmd = ["unshare", "-n", "sh", "-c", 'ip link set lo up && exec "$@"', "sh", sys.executable] + sys.argv
        r = subprocess.run(cmd, env=dict(os.environ, FVV_IN_NETNS="1"))
        if r.returncode in (126, 127):
            print("SKIP: cannot make a network namespace here (unshare -n needs root)", file=sys.stderr)
            return SKIP
        return r.returncode
    with tempfile.TemporaryDirectory(prefix="fvv_page_") as tmp:
        test_page(os.path.abspath(args.captured), browser, tmp, args.screenshot)
    return finish("status page")


if __name__ == "__main__":
    sys.exit(main())
