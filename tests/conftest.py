from __future__ import annotations

import contextlib
import os
import re
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from gcs_bridge.model import VehicleParams, load_vehicle
from gcs_bridge.testing import system_pair, system_pair_factory

pytest_plugins = ["pytester"]          # tests/test_leak_check.py runs a leaking test inside a test
ROOT = Path(__file__).resolve().parent.parent
VEHICLES = ROOT / "configs" / "vehicles"

__all__ = ["ROOT", "VEHICLES", "LeakError", "Resources", "leak_guard", "leaks", "random_spd", "snapshot",
           "system_pair", "system_pair_factory"]


@pytest.fixture(scope="session")
def as500() -> VehicleParams:
    """The paper's vehicle as the paper runs it: as500.toml with the printed gains (28)–(33), whatever
    gains the file holds."""
    from gcs_bridge.paper.runs import PRINTED_GAIN_OVERRIDES

    return load_vehicle(VEHICLES / "as500.toml", PRINTED_GAIN_OVERRIDES)


def random_spd(rng: np.random.Generator, n: int, scale: float = 1.0) -> np.ndarray:
    a = rng.normal(size=(n, n))
    return scale * (a @ a.T + n * np.eye(n))


# --- leak check: threads, sockets, child processes ---------------------------------------------------
#
# Every test must leave behind no Python thread, no native thread, no socket and no child process it
# created. Higher-scoped fixtures are set up before this function-scoped one and torn down after it, so
# what a module or session fixture holds is never counted. A resource that outlives every test on
# purpose must be listed here, with the reason:
#
# PROCESS_LIFETIME_THREADS: native threads (by /proc comm name) of runtimes that a library starts once
# per process, grows on demand and never stops — not owned by any test, and allowed only once that
# library is loaded.
PROCESS_LIFETIME_THREADS: dict[str, tuple[str, re.Pattern[str]]] = {
    # zenoh-runtime: its global tokio pools (ZRuntime App, Acceptor, TX, RX, Net) named "<pool>-<n>";
    # they outlive every session (a closed session leaves them idle) and cannot be shut down from Python
    "zenoh": ("zenoh's process-wide runtime pools", re.compile(r"(app|acc|tx|rx|net)-\d+")),
}
LEAK_GRACE_S = 1.0        # closing a socket, joining a thread or reaping a child may take a moment


class LeakError(AssertionError):
    """A test left threads, sockets or child processes behind."""


@dataclass(frozen=True)
class Resources:
    threads: frozenset[threading.Thread]       # Python threads
    tasks: frozenset[int]                      # native threads of this process (/proc/self/task), by tid
    sockets: frozenset[str]                    # "socket:[inode]" of every socket descriptor
    children: frozenset[int]                   # pids whose parent is this process (zombies included)


def _tasks() -> frozenset[int]:
    return frozenset(int(t) for t in os.listdir("/proc/self/task"))


def _comm(tid: int) -> str:
    try:
        return Path(f"/proc/self/task/{tid}/comm").read_text().strip()
    except OSError:
        return "?"


def _sockets() -> frozenset[str]:
    found = set()
    for fd in os.listdir("/proc/self/fd"):
        with contextlib.suppress(OSError):       # the descriptor of the listing itself, or one just closed
            target = os.readlink(f"/proc/self/fd/{fd}")
            if target.startswith("socket:"):
                found.add(target)
    return frozenset(found)


def _children() -> frozenset[int]:
    me = os.getpid()
    found = set()
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            stat = Path(f"/proc/{name}/stat").read_text()
        except OSError:
            continue
        # "pid (comm) state ppid ...": comm may hold spaces and parentheses, so split after the last ")"
        fields = stat[stat.rfind(")") + 2:].split()
        if len(fields) > 1 and int(fields[1]) == me:
            found.add(int(name))
    return frozenset(found)


def _describe_child(pid: int) -> str:
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace").strip()
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return f"pid {pid} (gone)"
    return f"pid {pid} [{state}] {cmd or '(zombie)'}"


def _process_lifetime(comm: str) -> bool:
    return any(module in sys.modules and pattern.fullmatch(comm)
               for module, (_, pattern) in PROCESS_LIFETIME_THREADS.items())


def snapshot() -> Resources:
    return Resources(frozenset(threading.enumerate()), _tasks(), _sockets(), _children())


def leaks(before: Resources, after: Resources) -> list[str]:
    """What ``after`` holds that ``before`` did not, one line each."""
    out = [f"thread {t.name!r} (daemon={t.daemon})" for t in after.threads - before.threads if t.is_alive()]
    python_tids = {t.native_id for t in after.threads}
    out += [f"native thread {tid} {_comm(tid)!r}" for tid in sorted(after.tasks - before.tasks)
            if tid not in python_tids and not _process_lifetime(_comm(tid))]
    out += [f"socket {s}" for s in sorted(after.sockets - before.sockets)]
    out += [f"child process {_describe_child(pid)}" for pid in sorted(after.children - before.children)]
    return out


def check(before: Resources, grace_s: float = LEAK_GRACE_S) -> list[str]:
    """The leaks since ``before``, after waiting up to ``grace_s`` for them to go away on their own."""
    end = time.monotonic() + grace_s
    while True:
        found = leaks(before, snapshot())
        if not found or time.monotonic() >= end:
            return found
        time.sleep(0.01)


@contextlib.contextmanager
def leak_guard(grace_s: float = LEAK_GRACE_S) -> Iterator[None]:
    """Raise LeakError if the body leaves a thread, a socket or a child process behind."""
    before = snapshot()
    yield
    found = check(before, grace_s)
    if found:
        raise LeakError("left behind: " + "; ".join(found))


@pytest.fixture(autouse=True)
def no_leaks() -> Iterator[None]:
    """Fails the test (an error in its teardown) if it leaked a thread, a socket or a child process."""
    with leak_guard():
        yield
