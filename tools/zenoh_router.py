"""A zenoh router from Python (zenoh-python's session in ``mode = "router"``): joins the bridges, simulators
and tools of several machines. Runs until SIGINT/SIGTERM.

    python tools/zenoh_router.py --listen tcp/0.0.0.0:7447                 # one laptop serves the fleet
    python tools/zenoh_router.py --listen tcp/0.0.0.0:7447 --connect tcp/10.0.0.2:7447   # router mesh
    python tools/zenoh_router.py --listen tls/127.0.0.1:7447 --config sec/router.json5   # secured (docs/zenoh.md)

Prints one line ``zenoh router <zid> listening on <endpoints>`` on stdout when it is up (tests wait for
it). Multicast scouting stays off unless ``--multicast``; a bad endpoint or a port in use gets one
sentence on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from gcs_bridge.transports.zenoh_session import ZenohSessionError, ZenohSettings, open_session  # noqa: E402


def run_router(listen: Sequence[str], connect: Sequence[str] = (), multicast: bool = False,
               stop: threading.Event | None = None, config_file: str = "") -> int:
    """Open the router, print the ready line, block until ``stop`` is set (or a signal), close.
    ``config_file``: a zenoh JSON5 configuration (TLS, users, access control) under the endpoints."""
    settings = ZenohSettings("router", tuple(connect), tuple(listen), multicast, config_file=config_file)
    session = open_session(settings)
    stop = stop or threading.Event()
    try:
        print(f"zenoh router {session.zid()} listening on {', '.join(listen)}", flush=True)
        while not stop.wait(0.5):      # wake up now and then so signals are handled promptly
            pass
    finally:
        session.close()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="zenoh_router", description=__doc__.splitlines()[0])
    parser.add_argument("--listen", action="append", default=[], metavar="ENDPOINT",
                        help="endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable; default tcp/127.0.0.1:7447)")
    parser.add_argument("--connect", action="append", default=[], metavar="ENDPOINT",
                        help="another router to connect to (repeatable)")
    parser.add_argument("--multicast", action="store_true", help="enable multicast scouting (off)")
    parser.add_argument("--config", default="", metavar="FILE",
                        help="zenoh JSON5 configuration, e.g. the secured one of tools/zenoh_dev_security.py")
    args = parser.parse_args(argv)
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        return run_router(args.listen or ["tcp/127.0.0.1:7447"], args.connect, args.multicast, stop, args.config)
    except ZenohSessionError as exc:
        print(f"zenoh_router: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
