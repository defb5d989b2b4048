"""The autouse leak check of tests/conftest.py sees each kind of leak, and forgives what is cleaned up."""

from __future__ import annotations

import socket
import subprocess
import sys
import threading

import pytest

from tests.conftest import LeakError, leak_guard


def test_a_leaked_socket_is_caught():
    with pytest.raises(LeakError, match=r"socket socket:\["), leak_guard(grace_s=0.05):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.close()


def test_a_leaked_thread_is_caught():
    stop = threading.Event()
    with pytest.raises(LeakError, match="thread 'leaky'"), leak_guard(grace_s=0.05):
        thread = threading.Thread(target=stop.wait, name="leaky", daemon=True)
        thread.start()
    stop.set()
    thread.join()


def test_a_leaked_child_process_is_caught():
    with pytest.raises(LeakError, match="child process pid"), leak_guard(grace_s=0.05):
        child = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    child.kill()
    child.wait()


def test_an_unreaped_child_is_a_leak_too():
    with pytest.raises(LeakError, match="child process"), leak_guard(grace_s=0.2):
        child = subprocess.Popen([sys.executable, "-c", "pass"])
        while True:                     # exited, but nobody waited for it: a zombie
            try:
                with open(f"/proc/{child.pid}/stat") as f:
                    if f.read().rsplit(")", 1)[1].split()[0] == "Z":
                        break
            except OSError:
                break
    child.wait()


def test_what_is_closed_within_the_grace_period_is_no_leak():
    with leak_guard(grace_s=2.0):
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        timer = threading.Timer(0.1, sock.close)
        timer.start()
    timer.join()


HELD: list[socket.socket] = []        # what the inner test below leaks, closed by the outer test


def test_the_fixture_fails_a_leaking_test(pytester):
    pytester.makeconftest("from tests.conftest import no_leaks\n__all__ = ['no_leaks']\n")
    pytester.makepyfile("""
        import socket
        from tests.test_leak_check import HELD

        def test_leaks():
            HELD.append(socket.socket(socket.AF_INET, socket.SOCK_DGRAM))

        def test_clean():
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM):
                pass
    """)
    try:
        result = pytester.runpytest_inprocess("-p", "no:cacheprovider", "-p", "no:xdist")
    finally:
        for sock in HELD:
            sock.close()
    result.assert_outcomes(passed=2, errors=1)
    result.stdout.fnmatch_lines(["*ERROR at teardown of test_leaks*", "*LeakError: left behind: socket socket:*"])
