"""``python app.py`` without --headless: start the app (:func:`cc_viz.viz.app.start`) and serve
until Ctrl-C or SIGTERM, saying where to open it, what was resumed and where trials are saved."""

from __future__ import annotations

import dataclasses
import ipaddress
import logging
import pathlib
import signal
import sys
import time

from cc_viz.app.commands import Refused
from cc_viz.batch import args as cli_args
from cc_viz.viz.app import start

#: Where ``python app.py`` saves finished trials unless --out says otherwise (one folder per task).
DEFAULT_OUT = pathlib.Path("runs") / "app"


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def main(args) -> int:
    """``python app.py``: serve until Ctrl-C. Returns the process exit status."""
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    args = dataclasses.replace(args, out=args.out or DEFAULT_OUT)
    try:
        app = start(args)
    except Refused as e:
        print(f"cc-viz: error: {e}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, cli_args.raise_interrupt)  # `kill` stops it as cleanly as Ctrl-C
    try:  # from here on Ctrl-C (even during the prints) stops the app cleanly
        shown = "127.0.0.1" if args.host in ("0.0.0.0", "::", "") else args.host
        print(f"cc-viz: open http://{shown}:{app.port} in a browser (Ctrl-C to stop)", flush=True)
        if app.port != args.port and args.port != 0:
            print(f"(port {args.port} was busy; using {app.port})", flush=True)
        if not _is_loopback(args.host):
            print(f"cc-viz: warning: listening on {args.host}: anyone who can reach this machine can steer the "
                  "simulation (there is no authentication)", file=sys.stderr, flush=True)
        snap = app.session.snapshot()
        if args.resume is not None:
            n = len(snap.rows)
            print(f"cc-viz: resumed {n} trial{'s' * (n != 1)} of {snap.task_label!r} from {args.resume}", flush=True)
        print(f"cc-viz: saving after every trial in {snap.save_dir} (other tasks: {args.out}/<task>/)", flush=True)
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        app.stop()
    return 0
