#!/usr/bin/env python3
"""One command for a run with the Python attitude target (issue 14, item 7).

    python3 services/link/python/fly.py scenarios/remote-attitude.toml --out runs/py [-- RIG ARGS]

starts, on one host, the rig side (`rig run FILE --remote attitude --listen
tcp/127.0.0.1:PORT --json --out DIR`, PORT a free one) and `attitude_target.py --connect`
to it, as two processes joined only by Zenoh over 127.0.0.1, then waits for both. The
rig's stdout (its `--json` line) is printed; the exit code is the rig's, or the target's
when the rig succeeded and the target did not. Everything after `--` goes to `rig run`.
"""

import argparse
import os
import socket
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
WORKSPACE = os.path.dirname(os.path.dirname(os.path.dirname(HERE)))


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main():
    argv = sys.argv[1:]
    extra = []
    if "--" in argv:
        i = argv.index("--")
        argv, extra = argv[:i], argv[i + 1:]
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("scenario")
    p.add_argument("--out", required=True, help="the run folder (rig run --out)")
    p.add_argument("--rig", default=os.path.join(WORKSPACE, "target", "release", "rig"), help="the rig binary")
    p.add_argument("--cache-dir", default=os.path.join(WORKSPACE, "cache"), help="guidance tables (rig --cache-dir)")
    p.add_argument("--port", type=int, default=0, help="the rig side's TCP port on 127.0.0.1 (default: a free one)")
    p.add_argument("--torque-log", help="attitude_target.py --torque-log")
    p.add_argument("--target-stderr", help="where the target's stderr goes (default: this stderr)")
    a = p.parse_args(argv)
    endpoint = f"tcp/127.0.0.1:{a.port or free_port()}"
    rig = subprocess.Popen(
        [a.rig, "--cache-dir", a.cache_dir, "run", a.scenario, "--remote", "attitude", "--listen", endpoint,
         "--json", "--out", a.out, *extra],
        stdin=subprocess.DEVNULL,
    )
    target_cmd = [sys.executable, os.path.join(HERE, "attitude_target.py"), "--connect", endpoint]
    if a.torque_log:
        target_cmd += ["--torque-log", a.torque_log]
    err = open(a.target_stderr, "w") if a.target_stderr else None
    target = subprocess.Popen(target_cmd, stdin=subprocess.DEVNULL, stderr=err)
    try:
        rc_rig = rig.wait()
        try:
            rc_target = target.wait(timeout=10)
        except subprocess.TimeoutExpired:
            target.terminate()
            rc_target = target.wait()
    except KeyboardInterrupt:
        rig.terminate()
        target.terminate()
        rig.wait()
        target.wait()
        return 130
    if rc_rig == 0 and rc_target != 0:
        print(f"fly.py: the rig succeeded, the target exited {rc_target}", file=sys.stderr)
        return rc_target
    return rc_rig


if __name__ == "__main__":
    sys.exit(main())
