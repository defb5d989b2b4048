"""MAVLink 2 signing on the bridge's GCS link: signed commands work, unsigned and forged ones are ignored,
a captured frame replayed is refused — also by a restarted bridge that restored its replay state.

The behaviour runs in memory (`gcs_bridge.testing.SystemPair`, signed codecs at both ends of the GCS
link); one process test checks what only the command line does: ``--signing-key-file`` and the
``--signing-state`` file that survives a restart."""

from __future__ import annotations

import contextlib
import signal
import socket
import time
from pathlib import Path

import pytest

from gcs_bridge.testing import ARMED_FLAG, SystemPair
from protocols.mavlink import events as ev
from protocols.mavlink.codec import MavlinkCodec, SigningConfig
from protocols.mavlink.signing import SignatureChecker, is_signed, key_from_text
from tests.sitl import TestGcs, bridge_args, free_udp_port, processes

PASSPHRASE = "a-long-and-secret-test-passphrase"
KEY = key_from_text(PASSPHRASE)
ARM = ev.CommandLong(command=400, params=(1.0,) + (0.0,) * 6, target_system=1, target_component=1)


def _signed_pair() -> SystemPair:
    pair = SystemPair("bluerov2_heavy", signing_key=KEY)
    pair.run(1.05)                         # telemetry flows; the first heartbeat is out
    return pair


def test_the_bridge_signs_what_it_sends_and_the_gcs_verifies_it():
    pair = _signed_pair()
    frames: list[bytes] = []
    pair.bridge_to_gcs.capture = frames
    pair.run(1.0)
    assert frames and all(is_signed(f) for f in frames)
    assert pair.gcs.of_type(ev.Heartbeat), "the bridge's signed heartbeat verifies at the GCS"
    assert pair.gcs.codec.stats.signature_rejected == 0
    # a GCS with another key rejects all of it
    stranger = MavlinkCodec(255, 190, signing=SigningConfig(SignatureChecker(key_from_text("another-key"))))
    assert [e for f in frames for e in stranger.feed(f, 0.0) if not isinstance(e, ev.Heartbeat)] == []


def test_unsigned_and_forged_commands_are_ignored_and_signed_ones_accepted():
    pair = _signed_pair()
    t0 = pair.now
    pair.gcs.send_raw(MavlinkCodec(255, 190).encode(ARM))                 # unsigned: no COMMAND_ACK at all
    forger = MavlinkCodec(255, 190, signing=SigningConfig(SignatureChecker(key_from_text("not-the-key")), link_id=2))
    pair.gcs.send_raw(forger.encode(ARM, 1.9e9))                           # forged (and from the future)
    pair.run(0.5)
    assert pair.gcs.acks(t0) == [] and not pair.bridge_view().armed
    assert pair.bridge_gcs_codec.stats.signature_rejected == 2
    t1 = pair.now
    pair.gcs.send(ARM)                                                    # signed: accepted
    pair.run(1.2)                                                         # heartbeats come at 1 Hz
    assert (400, 0) in pair.gcs.acks(t1), (pair.gcs.acks(), pair.gcs.texts())
    beats = pair.gcs.of_type(ev.Heartbeat, t1)
    assert beats and beats[-1].base_mode & ARMED_FLAG
    # an unsigned HEARTBEAT is let through (as PX4 does); nothing else unsigned is
    assert pair.bridge_gcs_codec.stats.signature_rejected == 2


def test_a_captured_frame_replayed_is_refused_also_after_a_restart_with_the_state():
    pair = _signed_pair()
    captured = pair.gcs.encode(ARM)
    pair.gcs.send_raw(captured)
    pair.run(0.2)
    assert (400, 0) in pair.gcs.acks()
    pair.gcs.disarm()
    pair.run(0.3)
    assert not pair.bridge_view().armed
    t2 = pair.now
    pair.gcs.send_raw(captured)                                           # replayed: refused
    pair.run(0.5)
    assert pair.gcs.acks(t2) == [] and not pair.bridge_view().armed
    # a restarted bridge that restored the replay state refuses the capture too ...
    state = pair.signing_state()
    assert state["streams"]
    pair.kill_bridge()
    pair.start_bridge(signing_state=state)
    pair.run(0.5)
    t3 = pair.now
    pair.gcs.send_raw(captured)
    pair.run(0.3)
    assert pair.gcs.acks(t3) == []
    pair.gcs.send(ARM)                                                    # ... and a fresh signed command works
    pair.run(0.3)
    assert (400, 0) in pair.gcs.acks(t3)
    # without the state, a capture younger than a minute is accepted again: within the margin, the
    # state file is what protects a restart
    pair.kill_bridge()
    pair.start_bridge(signing_state=None)
    pair.run(0.5)
    t4 = pair.now
    pair.gcs.send_raw(captured)
    pair.run(0.3)
    assert (400, 0) in pair.gcs.acks(t4)


def test_without_a_state_file_a_capture_older_than_a_minute_is_refused():
    """The new-stream rule against the local clock: past the one-minute margin nothing replays."""
    pair = _signed_pair()
    captured = pair.gcs.encode(ARM)
    pair.gcs.send_raw(captured)
    pair.run(0.2)
    assert (400, 0) in pair.gcs.acks()
    pair.gcs.disarm()
    pair.run(61.0)                                    # the capture is now older than a minute
    pair.kill_bridge()
    pair.start_bridge(signing_state=None)             # a crash with no state at all
    pair.run(0.5)
    t1 = pair.now
    pair.gcs.send_raw(captured)
    pair.run(0.3)
    assert pair.gcs.acks(t1) == [] and not pair.bridge_view().armed
    assert pair.bridge_gcs_codec.stats.replayed == 1
    pair.gcs.send(ARM)                                # the operator's fresh command still works
    pair.run(0.3)
    assert (400, 0) in pair.gcs.acks(t1)


# --- the command line: key file and state file ---------------------------------------------------

class FakeVehicle:
    def __init__(self, port: int) -> None:
        import socket

        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.codec, self.port, self.k = MavlinkCodec(1, 1), port, 0

    def tick(self) -> None:
        self.k += 1
        self.sock.sendto(self.codec.encode(ev.Odometry(
            time_usec=self.k * 10_000, frame_id=1, child_frame_id=12, position_m=(0, 0, 0), q=(1.0, 0, 0, 0),
            velocity_m_s=(0, 0, 0), angular_velocity_rad_s=(0, 0, 0))), ("127.0.0.1", self.port))

    def close(self) -> None:
        self.sock.close()

    def __enter__(self) -> FakeVehicle:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _pump(gcs: TestGcs, vehicle: FakeVehicle, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        vehicle.tick()
        gcs.pump(0.02)


def _wait_for_bridge(gcs: TestGcs, vehicle: FakeVehicle, timeout_s: float = 20.0) -> None:
    """Pump until a just started bridge's signed HEARTBEAT verified at the GCS (a loaded machine may take
    seconds to start Python), then a little more so that it has live vehicle telemetry."""
    end = time.monotonic() + timeout_s
    while gcs.peer is None and time.monotonic() < end:
        _pump(gcs, vehicle, 0.1)
    _pump(gcs, vehicle, 0.3)


def _acks(gcs: TestGcs, since: float) -> list[tuple[int, int]]:
    return [(e.command, e.result) for t, e in gcs.events if isinstance(e, ev.CommandAck) and t >= since]


@pytest.mark.slow
@pytest.mark.xdist_group("processes")
def test_signing_key_file_and_state_file_of_the_running_bridge(tmp_path):
    """What only the process does: read the key file, save the replay state on exit, restore it on start."""
    key_file, state = tmp_path / "key", tmp_path / "signing-state.json"
    key_file.write_text(PASSPHRASE + "\n")
    gcs_port, vehicle_port = free_udp_port(), free_udp_port()
    flags = ("--signing-key-file", str(key_file), "--signing-state", str(state))
    with TestGcs(gcs_port) as gcs, FakeVehicle(vehicle_port) as vehicle:
        gcs.codec = MavlinkCodec(255, 190, signing=SigningConfig(SignatureChecker(KEY), link_id=2))
        with processes(("bridge", bridge_args("bluerov2_heavy", gcs_port, vehicle_port, *flags)), tmp=tmp_path):
            _wait_for_bridge(gcs, vehicle)
            assert gcs.peer is not None, "the bridge's signed heartbeat verifies at the GCS (key file read)"
            t1 = time.monotonic()
            captured = gcs.codec.encode(ARM, time.time())
            gcs.sock.sendto(captured, gcs.peer)
            _pump(gcs, vehicle, 0.5)
            assert (400, 0) in _acks(gcs, t1), [e.text for e in gcs.of_type(ev.StatusText)]
        assert state.exists() and "streams" in state.read_text()      # saved on SIGTERM
        # a restarted bridge remembers the timestamps: the old capture is refused, a fresh command works
        with processes(("bridge2", bridge_args("bluerov2_heavy", gcs_port, vehicle_port, *flags)), tmp=tmp_path):
            gcs.peer = None
            _wait_for_bridge(gcs, vehicle)
            t3 = time.monotonic()
            gcs.sock.sendto(captured, gcs.peer)
            _pump(gcs, vehicle, 0.5)
            assert _acks(gcs, t3) == []
            gcs.send(ARM)
            _pump(gcs, vehicle, 0.5)
            assert (400, 0) in _acks(gcs, t3)


@pytest.mark.slow
@pytest.mark.xdist_group("processes")
def test_a_capture_is_refused_after_kill_9_and_a_restart_with_or_without_the_state_file(tmp_path):
    """The crash the clean-exit save missed: the state is on disk before the process dies."""
    key_file, state = tmp_path / "key", tmp_path / "signing-state.json"
    key_file.write_text(PASSPHRASE + "\n")
    gcs_port, vehicle_port = free_udp_port(), free_udp_port()
    flags = ("--signing-key-file", str(key_file), "--signing-state", str(state))
    with TestGcs(gcs_port) as gcs, FakeVehicle(vehicle_port) as vehicle:
        gcs.codec = MavlinkCodec(255, 190, signing=SigningConfig(SignatureChecker(KEY), link_id=2))
        with processes(("bridge", bridge_args("bluerov2_heavy", gcs_port, vehicle_port, *flags)),
                       tmp=tmp_path) as (bridge,):
            _wait_for_bridge(gcs, vehicle)
            assert gcs.peer is not None
            t1 = time.monotonic()
            captured = gcs.codec.encode(ARM, time.time())
            gcs.sock.sendto(captured, gcs.peer)
            _pump(gcs, vehicle, 0.3)
            assert (400, 0) in _acks(gcs, t1)
            bridge.stop(signal.SIGKILL)
        assert "[255, 190, 2," in state.read_text(), "the new stream was saved before the crash"
        killed_at = time.monotonic()
        with processes(("bridge2", bridge_args("bluerov2_heavy", gcs_port, vehicle_port, *flags)), tmp=tmp_path):
            gcs.peer = None
            _wait_for_bridge(gcs, vehicle)
            assert gcs.peer is not None
            t2 = time.monotonic()
            gcs.sock.sendto(captured, gcs.peer)
            _pump(gcs, vehicle, 0.3)
            assert _acks(gcs, t2) == [], "replayed into a bridge restarted after kill -9"
            gcs.send(ARM)
            _pump(gcs, vehicle, 0.3)
            assert (400, 0) in _acks(gcs, t2)
        restart_s = time.monotonic() - killed_at
        # no state file at all: a capture older than the one-minute margin is refused (one stamped 61 s
        # back stands for waiting a minute, which a test should not)
        old_capture = MavlinkCodec(255, 190, signing=SigningConfig(SignatureChecker(KEY), link_id=3)).encode(
            ARM, time.time() - 61)
        no_state = ("--signing-key-file", str(key_file))
        with processes(("bridge3", bridge_args("bluerov2_heavy", gcs_port, vehicle_port, *no_state)),
                       tmp=tmp_path) as (bridge3,):
            gcs.peer = None
            _wait_for_bridge(gcs, vehicle)
            t3 = time.monotonic()
            gcs.sock.sendto(old_capture, gcs.peer)
            _pump(gcs, vehicle, 0.3)
            assert _acks(gcs, t3) == []
            bridge3.stop()
        assert "1 replayed refused" in bridge3.stderr, bridge3.stderr[-400:]
    print(f"kill -9 to refused replay: {restart_s:.2f} s")


@pytest.mark.slow
@pytest.mark.xdist_group("processes")
def test_mavproxy_with_a_tool_made_key_file_works_signed(tmp_path):
    """The real MAVProxy, headless, started with the very line tools/signing_key.py prints: its signed
    arm is accepted by the bridge, and the bridge's signed frames pass its check (allow_unsigned 0) and
    come out of its --out port."""
    import os
    import re
    import shutil
    import subprocess
    import sys

    pytest.importorskip("MAVProxy")
    bin_dir = os.path.dirname(sys.executable)
    if shutil.which("mavproxy.py", path=bin_dir) is None:
        pytest.skip("mavproxy.py is not installed next to this Python")
    key_file = tmp_path / "gcs.key"
    made = subprocess.run([sys.executable, "tools/signing_key.py", str(key_file)], capture_output=True, text=True,
                          cwd=Path(__file__).resolve().parent.parent, check=True)
    line = next(x.strip() for x in made.stdout.splitlines() if x.strip().startswith("mavproxy.py --master"))
    gcs_port, vehicle_port, out_port = free_udp_port(), free_udp_port(), free_udp_port()
    line = line.replace("udpin:127.0.0.1:14550", f"udpin:127.0.0.1:{gcs_port}")
    arm_every_half_second = "repeat add 0.5 long MAV_CMD_COMPONENT_ARM_DISARM 1"
    line = re.sub(r'set allow_unsigned 0"$', f'set allow_unsigned 0; {arm_every_half_second}"', line)
    line += f" --out=udpout:127.0.0.1:{out_port} --daemon --no-state"
    env = {**os.environ, "PATH": bin_dir + os.pathsep + os.environ.get("PATH", "")}
    flags = ("--signing-key-file", str(key_file))
    bridge_cmd = bridge_args("bluerov2_heavy", gcs_port, vehicle_port, *flags)
    with TestGcs(out_port) as forwarded, FakeVehicle(vehicle_port) as vehicle, \
            processes(("bridge", bridge_cmd), tmp=tmp_path) as (bridge,), open(tmp_path / "mavproxy.out", "wb") as log:
        mavproxy = subprocess.Popen(["bash", "-c", "exec " + line], cwd=tmp_path, env=env, stdin=subprocess.DEVNULL,
                                    stdout=log, stderr=subprocess.STDOUT)
        try:
            end = time.monotonic() + 10.0
            while time.monotonic() < end:
                _pump(forwarded, vehicle, 0.1)
                beats = forwarded.of_type(ev.Heartbeat)
                if beats and beats[-1].base_mode & ARMED_FLAG:
                    break
        finally:
            mavproxy.terminate()
            mavproxy.wait(5)
        out = (tmp_path / "mavproxy.out").read_text(errors="replace")
        assert "Setup signing key" in out, out[-600:]
        assert beats and beats[-1].base_mode & ARMED_FLAG, ("MAVProxy's signed arm had no effect", out[-600:])
        assert forwarded.codec.stats.signed_unverified > 0, "what MAVProxy forwarded is the bridge's signed frames"
        bridge.stop()
    assert "0 unsigned, 0 bad signature, 0 replayed refused" in bridge.stderr, bridge.stderr[-400:]


def _recv_frames(sock: socket.socket, codec: MavlinkCodec, seconds: float) -> list[ev.MavlinkEvent]:
    sock.settimeout(0.01)
    events: list[ev.MavlinkEvent] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        try:
            data = sock.recv(65536)
        except TimeoutError:
            continue
        events.extend(codec.feed(data, 0.0))
    return events


@pytest.mark.slow
@pytest.mark.xdist_group("processes")
def test_on_udpin_junk_cannot_steer_telemetry_and_unsigned_commands_are_told_why(tmp_path):
    """Signing on a udpin GCS link: only a sender whose signature verifies becomes a peer. A junk byte
    every 10 ms from another port neither redirects nor starves the keyed client; an unsigned command
    gets one STATUSTEXT back (rate-limited) and is counted in the SYS_STATUS the keyed client sees."""
    key_file = tmp_path / "key"
    key_file.write_text(PASSPHRASE + "\n")
    gcs_port, vehicle_port = free_udp_port(), free_udp_port()
    args = ["-m", "gcs_bridge.cli", "run", "--vehicle", "configs/vehicles/bluerov2_heavy.toml",
            "--gcs", f"udpin:127.0.0.1:{gcs_port}", "--vehicle-link", f"udpin:127.0.0.1:{vehicle_port}",
            "--signing-key-file", str(key_file)]
    keyed_codec = MavlinkCodec(255, 190, signing=SigningConfig(SignatureChecker(KEY), link_id=2))
    heartbeat = ev.Heartbeat(type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4)
    bridge_addr = ("127.0.0.1", gcs_port)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as keyed, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as junk, FakeVehicle(vehicle_port) as vehicle, \
            processes(("bridge", args), tmp=tmp_path) as (bridge,):
        keyed.bind(("127.0.0.1", 0))
        junk.bind(("127.0.0.1", 0))
        junk.setblocking(False)
        end = time.monotonic() + 5.0
        got: list[ev.MavlinkEvent] = []
        while not got and time.monotonic() < end:           # wait for the bridge to listen and learn us
            vehicle.tick()
            keyed.sendto(keyed_codec.encode(heartbeat, time.time()), bridge_addr)
            got = _recv_frames(keyed, keyed_codec, 0.1)
        assert got, "the keyed client gets telemetry"

        def window(seconds: float, *, with_junk: bool) -> int:
            frames, end = 0, time.monotonic() + seconds
            next_beat = 0.0
            while time.monotonic() < end:
                vehicle.tick()
                if with_junk:
                    junk.sendto(b"\x00", bridge_addr)
                if time.monotonic() >= next_beat:
                    keyed.sendto(keyed_codec.encode(heartbeat, time.time()), bridge_addr)
                    next_beat = time.monotonic() + 0.5
                frames += len(_recv_frames(keyed, keyed_codec, 0.01))
            return frames

        clean = window(1.0, with_junk=False)
        jammed = window(1.0, with_junk=True)
        assert jammed >= 0.5 * clean > 0, (clean, jammed)
        with contextlib.suppress(BlockingIOError):
            assert junk.recv(65536) == b"", "the junk sender got telemetry"
        # twenty unsigned arms from the junk port: refused, counted, one STATUSTEXT back to that port
        unsigned = MavlinkCodec(255, 191)
        for _ in range(20):
            junk.sendto(unsigned.encode(ARM), bridge_addr)
        junk.settimeout(1.0)
        texts = [e.text for e in _recv_frames(junk, MavlinkCodec(255, 191), 1.0) if isinstance(e, ev.StatusText)]
        assert texts == ["unsigned command ignored: signing required"]
        status = [e for e in _recv_frames(keyed, keyed_codec, 1.5) if isinstance(e, ev.SysStatus)]
        assert status and status[-1].errors_count[0] == 20, status[-1:]
        bridge.stop()
    assert "20 unsigned, 0 bad signature, 0 replayed refused" in bridge.stderr, bridge.stderr[-400:]
    print(f"keyed client: {clean} frames/s clean, {jammed} frames/s with junk every 10 ms")


@pytest.mark.parametrize(("key_text", "says"), [
    ("two words\n", "contains a space"),
    ("hex:" + "0" * 63 + "\n", "hex: followed by 64 hex digits"),
    ("caf\u00e9\n", "printable ASCII"),
])
def test_a_key_file_mavproxy_would_read_differently_is_one_sentence_and_exit_2(tmp_path, key_text, says):
    import subprocess
    import sys

    key_file = tmp_path / "key"
    key_file.write_text(key_text, encoding="utf-8")
    run = subprocess.run([sys.executable, "-m", "gcs_bridge.cli", "run", "--vehicle",
                          "configs/vehicles/bluerov2_heavy.toml", "--signing-key-file", str(key_file),
                          "--duration", "0.1"], capture_output=True, text=True,
                         cwd=Path(__file__).resolve().parent.parent, timeout=60)
    assert run.returncode == 2 and says in run.stderr and "Traceback" not in run.stderr, run.stderr
    assert len(run.stderr.strip().splitlines()) == 1
