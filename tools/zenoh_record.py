"""Record any zenoh key expression to a file (JSON lines), for `tools/zenoh_replay.py`.

    python tools/zenoh_record.py --zenoh-connect tcp/127.0.0.1:7447 --key 'gcs_bridge/**' --out run.zrec
    python tools/zenoh_record.py --key 'gcs_bridge/rov1/*' --key 'sim_vehicle/rov1/truth' --duration 60 ...

File format (one JSON object per line, UTF-8; readable from any language, greppable, appendable, and a
truncated file loses only its last line):

    {"format": "gcs_bridge.zenoh_recording", "version": 1, "keys": [...], "started_unix_s": 1.7e9}
    {"t": 0.0123, "key": "gcs_bridge/rov1/state", "payload": "<base64>"}
    ...

``t`` is seconds since the recording started (monotonic clock, at reception). Payloads are kept
verbatim (any encoding, not only this project's), base64 because JSON has no bytes.
Stops at SIGINT/SIGTERM or after ``--duration``.
"""

from __future__ import annotations

import argparse
import base64
import json
import signal
import sys
import threading
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

FORMAT = "gcs_bridge.zenoh_recording"
VERSION = 1


class RecordingError(Exception):
    """A recording file that cannot be read; one sentence."""


@dataclass(frozen=True, slots=True)
class Record:
    t_s: float
    key: str
    payload: bytes


class RecordingWriter:
    """Appends records to an open text file; thread-safe (zenoh callbacks run on zenoh's threads)."""

    def __init__(self, file: TextIO, keys: Sequence[str], clock=time.monotonic) -> None:  # type: ignore[no-untyped-def]
        self._file = file
        self._lock = threading.Lock()
        self._clock = clock
        self._t0 = clock()
        self.count = 0
        file.write(json.dumps({"format": FORMAT, "version": VERSION, "keys": list(keys),
                               "started_unix_s": time.time()}) + "\n")

    def write(self, key: str, payload: bytes, t_s: float | None = None) -> None:
        t = self._clock() - self._t0 if t_s is None else t_s
        line = json.dumps({"t": round(t, 6), "key": key, "payload": base64.b64encode(payload).decode("ascii")})
        with self._lock:
            self._file.write(line + "\n")
            self.count += 1

    def flush(self) -> None:
        with self._lock:
            self._file.flush()


def read_recording(path: str | Path) -> tuple[dict, Iterator[Record]]:  # type: ignore[type-arg]
    """(header, records) of a recording; raises RecordingError for a file that is not one. A malformed
    line after the header (e.g. a truncated last line) ends the iteration."""
    try:
        # not a `with`: the open file outlives this call, owned (and closed) by the records() generator below
        f = open(path, encoding="utf-8")  # noqa: SIM115
    except OSError as exc:
        raise RecordingError(f"{path}: cannot open ({exc.strerror or exc})") from None
    try:
        header = json.loads(f.readline())
    except ValueError:
        header = None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        f.close()
        raise RecordingError(f"{path}: is not a zenoh recording (no {FORMAT} header line)")
    if header.get("version") != VERSION:
        f.close()
        raise RecordingError(f"{path}: recording format version {header.get('version')!r} is not supported "
                             f"(this reader knows version {VERSION})")

    def records() -> Iterator[Record]:
        with f:
            for line in f:
                try:
                    obj = json.loads(line)
                    yield Record(float(obj["t"]), str(obj["key"]), base64.b64decode(obj["payload"], validate=True))
                except (ValueError, KeyError, TypeError):
                    return

    return header, records()


def record(session, keys: Sequence[str], writer: RecordingWriter, stop: threading.Event,  # type: ignore[no-untyped-def]
           duration_s: float | None = None) -> int:
    """Subscribe to ``keys`` on an open zenoh session and write every sample until ``stop`` or the
    duration; returns the number of records."""
    subs = [session.declare_subscriber(k, lambda s: writer.write(str(s.key_expr), s.payload.to_bytes()))
            for k in keys]
    try:
        end = None if duration_s is None else time.monotonic() + duration_s
        while not stop.is_set():
            left = 0.5 if end is None else min(0.5, end - time.monotonic())
            if left <= 0:
                break
            stop.wait(left)
            writer.flush()
    finally:
        for sub in subs:
            sub.undeclare()
        writer.flush()
    return writer.count


def main(argv: Sequence[str] | None = None) -> int:
    from gcs_bridge.transports.zenoh_session import (
        ZenohSessionError,
        add_zenoh_arguments,
        open_session,
        settings_from_args,
    )

    parser = argparse.ArgumentParser(prog="zenoh_record", description=__doc__.splitlines()[0])
    add_zenoh_arguments(parser)
    parser.add_argument("--key", action="append", default=[], metavar="KEYEXPR",
                        help="key expression to record (repeatable; default gcs_bridge/** and sim_vehicle/**)")
    parser.add_argument("--out", required=True, help="recording file to write")
    parser.add_argument("--duration", type=float, help="stop after this many seconds")
    args = parser.parse_args(argv)
    keys = args.key or ["gcs_bridge/**", "sim_vehicle/**"]
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    try:
        session = open_session(settings_from_args(args))
    except ZenohSessionError as exc:
        print(f"zenoh_record: {exc}", file=sys.stderr)
        return 2
    try:
        with open(args.out, "w", encoding="utf-8") as f:
            try:
                n = record(session, keys, RecordingWriter(f, keys), stop, args.duration)
            except Exception as exc:  # noqa: BLE001 - e.g. an invalid key expression
                print(f"zenoh_record: {exc}", file=sys.stderr)
                return 2
    except OSError as exc:
        print(f"zenoh_record: cannot write {args.out} ({exc.strerror or exc})", file=sys.stderr)
        return 2
    finally:
        session.close()
    print(f"zenoh_record: {n} samples written to {args.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
