"""CanLink over python-can's in-process `virtual` bus, against the simulator's emulated ESCs on the same
bus: rate cap, zeros while disarmed, NodeStatus, ESC silence -> health callback -> recovery, and bus
faults (send errors, bus-off, a hung send, a bus that will not open or dies) that never stall the loop;
the shared python-can adapter and its socketcand client against the simulator's socketcand server.

No assertion here is a window on the wall clock: timing claims run on a simulated clock (ESC health) or
are stated against the link's own clock, and real-time scenarios wait for conditions with generous
deadlines (a loaded machine makes them slower, not wrong)."""

from __future__ import annotations

import asyncio
import errno
import itertools
import threading
import time

import can
import pytest

from gcs_bridge.can_link import CanBusSpec, CanLink, CanLinkConfig, parse_can_bus
from gcs_bridge.core.esc_health import EscHealthConfig
from gcs_bridge.transports.can_bus import (
    SocketcandBus,
    frame_from_message,
    frame_text,
    message_from_frame,
    open_bus,
    parse_frame,
    parse_send,
    send_text,
)
from protocols.dronecan import CanFrame, DronecanDecoder, DronecanPublisher, EscStatus, NodeStatus
from sim_vehicle.can_host import CanHostSpec, EscCanNode, SocketcandServer
from sim_vehicle.esc_emulation import EscBank, EscFailure

_channels = itertools.count()
COMMANDS = [0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7, -0.8] + [0.0] * 8
EXPECTED = tuple(round(8191 * c) for c in COMMANDS[:8])


def _channel() -> str:
    return f"can-link-test-{next(_channels)}-{time.monotonic_ns()}"


def _config(channel: str, **kw) -> CanLinkConfig:  # type: ignore[no-untyped-def]
    return CanLinkConfig(bus=CanBusSpec("virtual", channel), n_esc=8, esc_of_thruster=tuple(range(8)), **kw)


class FaultyBus(can.BusABC):
    """A virtual bus whose sends can be made to fail (buffer full, bus-off), to hang until released
    ("hung": ``in_send`` is set while a send waits for ``release``), or whose receive can be made to fail
    (a dead adapter)."""

    def __init__(self, channel: str) -> None:
        self.inner = can.Bus(interface="virtual", channel=channel)
        self.mode: str | None = None
        self.in_send = threading.Event()
        self.release = threading.Event()
        self.channel_info = f"faulty virtual {channel}"
        super().__init__(channel=channel)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.mode == "buffer full":
            raise can.CanOperationError("Transmit buffer full")
        if self.mode == "bus-off":
            raise can.CanOperationError("Failed to transmit: Network is down", error_code=errno.ENETDOWN)
        if self.mode == "hung":
            self.in_send.set()
            self.release.wait(10.0)
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None):  # type: ignore[no-untyped-def]
        if self.mode == "rx dead":
            raise can.CanOperationError("adapter unplugged")
        return self.inner.recv(timeout), True

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


async def _escs(channel: str, failures=()) -> EscCanNode:  # type: ignore[no-untyped-def]
    node = EscCanNode(EscBank(range(8), failures=failures), CanHostSpec("virtual", channel))
    await node.start()
    return node


async def _until(condition, what: str, link: CanLink | None = None, limit_s: float = 20.0,
                 commands=COMMANDS) -> None:  # type: ignore[no-untyped-def]
    """Keep commanding (every 10 ms, when ``link`` is given) until ``condition()``; fail after ``limit_s``,
    a deadline only a stuck link misses."""
    loop = asyncio.get_running_loop()
    end = loop.time() + limit_s
    while not condition():
        assert loop.time() < end, f"not within {limit_s} s: {what}"
        if link is not None:
            link.send_commands(commands, True, loop.time())
        await asyncio.sleep(0.01)


async def _control_loop(link: CanLink, seconds: float, period_s: float, armed: bool = True,
                        commands=COMMANDS) -> list[float]:  # type: ignore[no-untyped-def]
    """Call send_commands every period; the duration of each call, s."""
    loop = asyncio.get_running_loop()
    durations = []
    end = loop.time() + seconds
    next_t = loop.time()
    while loop.time() < end:
        t0 = time.perf_counter()
        link.send_commands(commands, armed, loop.time())
        durations.append(time.perf_counter() - t0)
        next_t += period_s
        await asyncio.sleep(max(0.0, next_t - loop.time()))
    return durations


def test_rate_cap_zero_while_disarmed_node_status_and_zero_on_close():
    rate_hz = 200.0

    async def scenario():  # type: ignore[no-untyped-def]
        channel = _channel()
        escs = await _escs(channel)
        sniffer = can.Bus(interface="virtual", channel=channel)
        link = CanLink(_config(channel, max_rate_hz=rate_hz), on_report=lambda s, t: None)
        t_start = time.monotonic()
        await link.start()
        link.send_commands(COMMANDS, False, 0.0)
        await _until(lambda: escs.bank.last_command is not None, "a disarmed command arrives")
        disarmed = escs.bank.last_command
        await _control_loop(link, 0.2, 0.005, armed=False)
        sent_before, t_before = link.stats.transfers_sent, time.monotonic()   # the link's clock
        calls = 0
        for _ in range(200):                                   # asking 5 times between sender turns
            for _ in range(5):
                link.send_commands(COMMANDS, True, 0.0)
                calls += 1
            await asyncio.sleep(0.0005)
        sent, elapsed = link.stats.transfers_sent - sent_before, time.monotonic() - t_before
        await _until(lambda: escs.bank.last_command is not None and escs.bank.last_command.cmd == EXPECTED,
                     "an armed command arrives", link)
        armed = escs.bank.last_command
        link.send_commands([0.0] * 16, False, 0.0)                   # what the core's shutdown sends
        t_open = time.monotonic() - t_start
        await link.close()
        await _until(lambda: escs.bank.last_command is not None and escs.bank.last_command.cmd == (0,) * 8,
                     "the zero command arrives")
        frames = []
        while (m := sniffer.recv(0.0)) is not None:
            frames.append(CanFrame(m.arbitration_id, bytes(m.data), m.is_extended_id))
        sniffer.shutdown()
        await escs.close()
        return disarmed, calls, sent, elapsed, armed, escs.bank.last_command, frames, link.stats, t_open

    disarmed, calls, sent, elapsed, armed, last, frames, stats, t_open = asyncio.run(scenario())
    assert disarmed is not None and disarmed.cmd == (0,) * 8 and disarmed.source_node_id == 10
    assert armed is not None and armed.cmd == EXPECTED
    # asked 1000 times; never more than the cap on the link's clock (+1 for the first, +1 for rounding)
    assert calls == 1000 and sent <= rate_hz * elapsed + 2, (sent, elapsed)
    # every call was sent, replaced by a newer one, dropped as stale (a starved sender) or is the last one
    assert stats.commands_coalesced >= calls - sent - stats.commands_stale - 1 and stats.send_failures == 0
    assert last is not None and last.cmd == (0,) * 8                 # the zero went out before close
    beats = [m for m in DronecanDecoder().feed_all(frames, 0.0) if isinstance(m, NodeStatus)]
    uptimes = [b.uptime_s for b in beats if b.source_node_id == 10]  # the bridge's own, 1 Hz on its clock
    assert uptimes[0] == 0 and len(uptimes) <= t_open + 1.5 and all(b - a >= 1 for a, b in itertools.pairwise(uptimes))
    assert {b.source_node_id for b in beats} == {10, *range(20, 28)}           # and the ESCs'


class SimClock:
    t = 0.0


ESC_FAILURES = [EscFailure(2, 0.3, "silent", 1.0), EscFailure(5, 0.3, "errors", 0.6)]


def test_a_silent_esc_fails_its_thruster_and_comes_back_on_a_simulated_clock():
    """The health path of CanLink (receive -> EscHealth -> on_health / reports) against the emulated ESCs,
    both on one simulated clock: 5 ms steps, RawCommands at 100 Hz, health checks every 20 ms."""
    timeout_s, hold_s, check_s = 0.4, 0.3, 0.02
    clock = SimClock()
    masks, reports = [], []
    link = CanLink(_config("not opened", health=EscHealthConfig(silence_timeout_s=timeout_s, silence_periods=0,
                                                                    restore_hold_s=hold_s)),
                   on_health=lambda m: masks.append((clock.t, m.tolist())),
                   on_report=lambda s, t: reports.append((clock.t, s, t)))
    bank = EscBank(range(8), failures=ESC_FAILURES)
    bridge = DronecanPublisher(10)
    for k in range(461):                                       # 0 .. 2.3 s
        clock.t = t = k * 0.005
        if k % 2 == 0:
            for frame in bridge.raw_command(EXPECTED):
                bank.receive(frame, t)
        link.receive_messages([message_from_frame(f) for f in bank.frames_due(t)], t)
        if k % 4 == 0:
            link.check_health(t)
    texts = [t for _, _, t in reports]
    assert any(t.startswith("ESC 2 failed: silent") for t in texts), texts
    assert any(t.startswith("ESC 5 failed: error_count rising") for t in texts), texts
    assert "ESC 2 back: reporting again" in texts and "ESC 5 back: reporting again" in texts
    down = next(t for t, m in masks if not m[2])
    up = next(t for t, m in masks if t > down and m[2])
    # its last Status came in the 0.1 s before the failure at 0.3 s; noticed at the next check after timeout
    assert 0.3 - 0.1 + timeout_s < down <= 0.3 + timeout_s + check_s
    # reporting again from 1.0 s (the first Status within one period), healthy after the hold
    assert 1.0 + hold_s <= up <= 1.0 + 0.1 + hold_s + check_s
    assert masks[-1][1] == [True] * 8 and link.stats.esc_failures == 2 and link.stats.esc_recoveries == 2


def test_a_silent_esc_fails_its_thruster_and_comes_back_over_the_bus():
    """The same through the threads and the virtual bus, in real time: the order of events, no windows."""

    async def scenario():  # type: ignore[no-untyped-def]
        channel = _channel()
        escs = await _escs(channel, failures=ESC_FAILURES)
        masks, reports = [], []
        link = CanLink(_config(channel, health=EscHealthConfig(silence_timeout_s=0.4, silence_periods=0,
                                                                         restore_hold_s=0.3)),
                       on_health=lambda m: masks.append(m.tolist()), on_report=lambda s, t: reports.append(t))
        await link.start()
        await _until(lambda: any(not m[2] for m in masks), "ESC 2 fails", link)
        await _until(lambda: link.stats.esc_recoveries == 2 and masks[-1] == [True] * 8, "both ESCs back", link)
        await link.close()
        await escs.close()
        return masks, reports, link

    masks, reports, link = asyncio.run(scenario())
    assert any(t.startswith("ESC 2 failed: silent") for t in reports), reports
    assert any(t.startswith("ESC 5 failed: error_count rising") for t in reports), reports
    assert "ESC 2 back: reporting again" in reports and "ESC 5 back: reporting again" in reports
    assert link.stats.esc_failures == 2 and masks[-1] == [True] * 8


@pytest.mark.parametrize("fault", ["buffer full", "bus-off"])
def test_bus_faults_are_counted_reported_and_cleared(fault):
    async def scenario():  # type: ignore[no-untyped-def]
        channel = _channel()
        escs = await _escs(channel)
        bus = FaultyBus(channel)
        reports = []
        link = CanLink(_config(channel), bus_factory=lambda: bus, on_report=lambda s, t: reports.append(t))
        await link.start()
        await _until(lambda: escs.bank.stats.raw_commands >= 10, "commands flow", link)
        bus.mode = fault
        await _until(lambda: link.stats.failures_by_kind.get(fault, 0) >= 20, f"20 {fault} failures", link)
        during = escs.bank.stats.raw_commands
        bus.mode = None
        await _until(lambda: escs.bank.stats.raw_commands >= during + 25, "commands flow again", link)
        await link.close()
        await escs.close()
        return reports, link.stats

    reports, stats = asyncio.run(scenario())
    assert f"CAN send failing ({fault})" in reports
    assert any(r.startswith("CAN sends OK again") for r in reports), reports
    assert stats.bus_losses == 0                                  # a full buffer or bus-off is not a lost bus


def test_a_hung_bus_send_never_stalls_the_control_loop():
    """While the sender thread is stuck inside bus.send, send_commands still returns at once: it only
    fills the mailbox (a newer command replaces the waiting one), and the commands flow again after."""

    async def scenario():  # type: ignore[no-untyped-def]
        channel = _channel()
        escs = await _escs(channel)
        bus = FaultyBus(channel)
        link = CanLink(_config(channel), bus_factory=lambda: bus, on_report=lambda s, t: None)
        await link.start()
        await _until(lambda: escs.bank.stats.raw_commands >= 10, "commands flow", link)
        bus.mode = "hung"
        await _until(bus.in_send.is_set, "the sender is inside a hung send", link)
        coalesced = link.stats.commands_coalesced
        for _ in range(50):                                      # the loop goes on while the send hangs
            link.send_commands(COMMANDS, True, 0.0)
        returned_while_hung = not bus.release.is_set()
        coalesced = link.stats.commands_coalesced - coalesced
        during = escs.bank.stats.raw_commands
        bus.mode = None
        bus.release.set()
        await _until(lambda: escs.bank.stats.raw_commands >= during + 25, "commands flow again", link)
        await link.close()
        await escs.close()
        return returned_while_hung, coalesced, link.stats

    returned_while_hung, coalesced, stats = asyncio.run(scenario())
    assert returned_while_hung
    assert coalesced >= 49 and stats.send_failures == 0


def test_a_bus_that_will_not_open_is_retried_and_a_dead_one_reopened():
    async def scenario():  # type: ignore[no-untyped-def]
        channel = _channel()
        escs = await _escs(channel)
        attempts = []
        buses = []

        def factory() -> can.BusABC:
            attempts.append(time.monotonic())
            if len(attempts) <= 2:
                raise can.CanInitializationError("no such adapter")
            buses.append(FaultyBus(channel))
            return buses[-1]

        reports = []
        link = CanLink(_config(channel, reopen_period_s=0.1), bus_factory=factory,
                       on_report=lambda s, t: reports.append(t))
        await link.start()
        await _control_loop(link, 0.5, 0.01)
        opened = (link.stats.bus_opens, link.stats.bus_open_failures)
        buses[-1].mode = "rx dead"
        await _control_loop(link, 0.5, 0.01)
        await link.close()
        await escs.close()
        return opened, link.stats, reports, escs.bank.last_command

    (opens, failures), stats, reports, last = asyncio.run(scenario())
    assert (opens, failures) == (1, 2)
    assert stats.bus_losses == 1 and stats.bus_opens == 2
    assert "CAN bus virtual:" in reports[0] and "not open" in reports[0]
    assert "CAN bus lost: re-opening" in reports and reports.count("CAN bus open again") == 2
    assert last is not None and last.cmd == EXPECTED


def test_can_settings_from_a_person_are_checked():
    assert parse_can_bus("socketcand", "127.0.0.1:29536") == CanBusSpec("socketcand", "can0", None, "127.0.0.1", 29536)
    assert parse_can_bus("socketcand", "10.0.0.2:1:vcan1").channel == "vcan1"
    assert parse_can_bus("slcan", "/dev/ttyACM0", 1_000_000).bitrate == 1_000_000
    for args in (("nope", "can0"), ("socketcand", "host"), ("socketcand", "h:x"), ("socketcan", None),
                 ("slcan", "/dev/x", 5)):
        with pytest.raises(ValueError):
            parse_can_bus(*args)  # type: ignore[arg-type]
    with pytest.raises(ValueError):
        CanLinkConfig(bus=CanBusSpec("virtual", "x"), n_esc=21, esc_of_thruster=())
    with pytest.raises(ValueError):
        CanLinkConfig(bus=CanBusSpec("virtual", "x"), n_esc=4, esc_of_thruster=(0, 4))


@pytest.mark.parametrize("argv,words", [
    (["--output", "dronecan", "--can-interface", "nope"], "not a python-can interface"),
    (["--output", "dronecan", "--can-interface", "socketcand", "--can-channel", "127.0.0.1"], "HOST:PORT"),
    (["--output", "dronecan", "--can-interface", "virtual", "--can-channel", "x", "--can-node-id", "0"],
     "--can-node-id"),
    (["--output", "dronecan", "--can-interface", "virtual", "--can-channel", "x", "--can-rate", "0"], "--can-rate"),
    (["--output", "can"], "--output must be"),
])
def test_bridge_can_flags_errors_are_one_sentence(argv, words, capsys):
    from gcs_bridge.cli import main

    assert main(["run", "--vehicle", "configs/vehicles/bluerov2_heavy.toml", *argv]) == 2
    err = capsys.readouterr().err
    assert words in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("argv,words", [
    (["--fail-esc", "0@1:silent"], "--fail-esc needs --can"),
    (["--can", "socketcand:127.0.0.1:5000", "--lockstep"], "real time only"),
    (["--can", "socketcand:localhost:5000"], "socketcand:HOST:PORT"),
    (["--can", "socketcand:127.0.0.1:1", "--fail-esc", "9@1:silent"], "the vehicle has ESCs"),
    (["--can", "socketcand:127.0.0.1:1", "--fail-esc", "0@1:melt"], "must be one of"),
])
def test_sim_can_flags_errors_are_one_sentence(argv, words, capsys):
    from sim_vehicle.cli import main

    assert main(["--vehicle", "configs/vehicles/bluerov2_heavy.toml", *argv]) == 2
    err = capsys.readouterr().err
    assert words in err and len(err.strip().splitlines()) == 1


# --- the shared python-can adapter and the socketcand client -------------------------------------------

FRAMES = [CanFrame(0x1F04060A, bytes([0x65, 0xC5, 0, 3, 0xA0, 0x3D, 1, 0x85])), CanFrame(0x123, b"", False),
          CanFrame(0x7FF, b"\x01\x0a", False), CanFrame(0, b"\xff")]


def test_the_adapter_converts_frames_and_speaks_python_cans_socketcand_text():
    from can.interfaces.socketcand.socketcand import (
        convert_ascii_message_to_can_message,
        convert_can_message_to_ascii_message,
    )

    for frame in FRAMES:
        msg = message_from_frame(frame)
        assert frame_from_message(msg) == frame
        assert send_text(frame).decode() == convert_can_message_to_ascii_message(msg)   # the same bytes out
        assert parse_send(send_text(frame).decode()) == frame
        text = frame_text(frame, 12.5).decode()
        theirs = convert_ascii_message_to_can_message(text)
        assert parse_frame(text) == (frame, 12.5)
        assert (theirs.arbitration_id, bytes(theirs.data), theirs.is_extended_id) == (frame.id, frame.data,
                                                                                      frame.extended)
    assert frame_from_message(can.Message(is_error_frame=True)) is None
    assert frame_from_message(can.Message(arbitration_id=1, is_remote_frame=True)) is None
    assert parse_frame("< frame 12 x 00 >") is None and parse_send("< send 123 2 1 >") is None


def test_socketcand_client_against_the_simulators_server_and_python_cans_client():
    async def scenario():  # type: ignore[no-untyped-def]
        loop = asyncio.get_running_loop()
        at_escs: list[CanFrame] = []
        server = SocketcandServer("127.0.0.1", 0, at_escs.append)
        await server.start()
        spec = CanBusSpec("socketcand", "can0", None, "127.0.0.1", server.port)
        ours = await loop.run_in_executor(None, open_bus, spec)
        assert isinstance(ours, SocketcandBus) and ours.fileno() >= 0
        theirs = await loop.run_in_executor(None, lambda: can.Bus(interface="socketcand", channel="can0",
                                                                  host="127.0.0.1", port=server.port))
        await _until(lambda: server.clients and all(c.live for c in server.clients), "both clients live")
        for frame in FRAMES:
            ours.send(message_from_frame(frame))
        from_ours = [await loop.run_in_executor(None, theirs.recv, 5.0) for _ in FRAMES]
        theirs.send(message_from_frame(FRAMES[0]))
        server.send(FRAMES[1:3])                                  # the ESCs' frames go to every client
        from_theirs = [await loop.run_in_executor(None, ours.recv, 5.0) for _ in range(3)]
        await _until(lambda: len(at_escs) == len(FRAMES) + 1, "the ESCs heard every client frame")
        theirs.shutdown()
        await server.close()
        t0 = time.monotonic()
        with pytest.raises(can.CanOperationError, match="closed the connection"):
            await loop.run_in_executor(None, ours.recv, 5.0)    # the stock client would return None for ever
        closed_after_s = time.monotonic() - t0
        ours.shutdown()
        with pytest.raises(OSError):
            open_bus(spec)                                        # refused: fails at once, no 10 s retry loop
        return at_escs, from_ours, from_theirs, closed_after_s

    at_escs, from_ours, from_theirs, closed_after_s = asyncio.run(scenario())
    assert at_escs == [*FRAMES, FRAMES[0]]
    assert [frame_from_message(m) for m in from_ours] == FRAMES
    assert sorted(map(repr, map(frame_from_message, from_theirs))) == sorted(map(repr, FRAMES[:3]))
    assert closed_after_s < 4.0                                   # raised on the close, not the 5 s timeout


def test_can_link_over_socketcand_to_the_simulators_escs_survives_a_server_restart():
    async def scenario():  # type: ignore[no-untyped-def]
        escs = EscCanNode(EscBank(range(8)), CanHostSpec("socketcand", "can0", "127.0.0.1", 0))
        await escs.start()
        assert isinstance(escs.host, SocketcandServer)
        port = escs.host.port
        reports: list[str] = []
        link = CanLink(CanLinkConfig(bus=parse_can_bus("socketcand", f"127.0.0.1:{port}"), n_esc=8,
                                     esc_of_thruster=tuple(range(8)), reopen_period_s=0.1),
                       on_report=lambda s, t: reports.append(t))
        await link.start()
        await _until(lambda: escs.bank.last_command is not None and escs.bank.last_command.cmd == EXPECTED,
                     "commands reach the ESCs", link)
        await _until(lambda: link.health.escs[0].statuses > 0, "ESC Status reaches the bridge", link)
        await escs.close()                                           # the simulator goes away ...
        await _until(lambda: link.stats.bus_losses == 1, "the loss is noticed", link)
        escs = EscCanNode(EscBank(range(8)), CanHostSpec("socketcand", "can0", "127.0.0.1", port))
        await escs.start()                                           # ... and comes back on the same port
        await _until(lambda: escs.bank.last_command is not None and escs.bank.last_command.cmd == EXPECTED,
                     "commands reach the new ESCs", link)
        await link.close()
        await escs.close()
        return reports, link.stats

    reports, stats = asyncio.run(scenario())
    assert stats.bus_losses == 1 and stats.bus_opens == 2
    assert "CAN bus lost: re-opening" in reports and "CAN bus open again" in reports


# --- ESC identity, the CAN counters' summary, late sends, python-can's logging ---------------------------

def test_status_from_a_foreign_node_is_ignored_counted_and_reported_once_per_interval():
    link = CanLink(_config("not opened", esc_node_ids=(20,)), on_report=lambda s, t: reports.append(t))
    reports: list[str] = []
    ours, impostor = DronecanPublisher(20), DronecanPublisher(70)
    for k in range(30):
        t = k * 0.1
        if k < 10:
            link.receive_messages([message_from_frame(f) for f in ours.esc_status(EscStatus(esc_index=0))], t)
        elif k >= 15:   # ESC 0 silent (and noticed), then another node speaks for slot 0
            link.receive_messages([message_from_frame(f) for f in impostor.esc_status(EscStatus(esc_index=0))], t)
        link.check_health(t)
    assert link.stats.foreign_status == 15 and link.zenoh_counters()[1] == 15
    assert reports.count("ESC 0: node 70 Status ignored (ESC is 20)") == 1      # 2 s < report interval 5 s
    assert any(r.startswith("ESC 0 failed: silent") for r in reports), reports
    assert not any(r.startswith("ESC 0 back") for r in reports), reports
    assert link.esc_status(0) is not None and link.esc_status(0).source_node_id == 20  # type: ignore[union-attr]


def test_a_duplicate_esc_is_a_conflict_reported_and_the_slot_stays_failed():
    masks, reports = [], []
    link = CanLink(_config("not opened"), on_health=lambda m: masks.append(m.tolist()),
                   on_report=lambda s, t: reports.append(t))
    bank = EscBank(range(8), failures=[EscFailure(3, 0.5, "duplicate")])
    for k in range(600):
        t = k * 0.005
        link.receive_messages([message_from_frame(f) for f in bank.frames_due(t)], t)
        if k % 4 == 0:
            link.check_health(t)
    assert "ESC 3: nodes 23 and 73 both claim it" in reports
    assert "ESC 3 failed: nodes 23 and 73 claim it" in reports
    assert masks[-1] == [True, True, True, False, True, True, True, True] and link.stats.esc_conflicts == 1


def test_the_can_summary_names_what_grew_and_is_silent_otherwise():
    link = CanLink(_config("not opened", summary_period_s=30.0))
    assert link.summary_text() is None
    link.stats.late_sends, link.stats.rx_error_frames, link.stats.foreign_status = 2, 3, 1
    assert link.summary_text() == "CAN 30s: 3 bad, 1 foreign, 2 late"
    assert link.summary_text() is None                           # nothing new since
    link.stats.foreign_raw_commands = 4
    text = link.summary_text()
    assert text == "CAN 30s: 4 rival" and len(text) <= 50


class SlowBus(can.BusABC):
    """A virtual bus whose sends take ``delay_s``."""

    def __init__(self, channel: str, delay_s: float) -> None:
        self.inner = can.Bus(interface="virtual", channel=channel)
        self.delay_s = delay_s
        self.channel_info = f"slow virtual {channel}"
        super().__init__(channel=channel)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        time.sleep(self.delay_s)
        self.inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.inner.recv(timeout), False

    def shutdown(self) -> None:
        super().shutdown()
        self.inner.shutdown()


def test_a_send_slower_than_the_send_timeout_is_counted_late():
    async def scenario():  # type: ignore[no-untyped-def]
        channel = _channel()
        bus = SlowBus(channel, 0.01)                            # 10 ms, against the 2 ms timeout
        link = CanLink(_config(channel), bus_factory=lambda: bus)
        await link.start()
        await _until(lambda: link.stats.frames_sent >= 5, "five frames", link)
        await link.close()
        return link.stats

    stats = asyncio.run(scenario())
    assert stats.late_sends >= 5 and stats.max_send_s >= 0.01 and "late" in stats.summary()


def test_python_cans_warnings_are_routed_prefixed_rate_limited_and_routine_ones_counted():
    import io
    import logging

    from gcs_bridge.transports.can_bus import PythonCanLog

    stream = io.StringIO()
    handler = PythonCanLog("gcs-bridge", period_s=60.0, stream=stream)
    logger = logging.getLogger("can.test-routing")
    logger.addHandler(handler)
    logger.propagate = False
    try:
        for _ in range(3):
            logger.warning("Got incomplete message => waiting for more data")
            logger.warning("bus error %d", 7)
    finally:
        logger.removeHandler(handler)
    assert stream.getvalue() == "gcs-bridge: python-can can.test-routing warning: bus error 7\n"
    assert handler.records == 6 and handler.routine == 3


def test_route_python_can_logging_takes_the_can_logger_off_the_last_resort_handler():
    import logging

    from gcs_bridge.transports.can_bus import PythonCanLog, route_python_can_logging

    handler = route_python_can_logging("gcs-bridge")
    assert route_python_can_logging("gcs-bridge") is handler        # once per process
    logger = logging.getLogger("can")
    assert isinstance(handler, PythonCanLog) and handler in logger.handlers and not logger.propagate
    logging.getLogger("can.interfaces.socketcand").warning("Got incomplete message => waiting for more data")
    assert handler.routine >= 1


@pytest.mark.parametrize("argv,words", [
    (["--can-esc-nodes", "0:20,1"], "--can-esc-nodes"),
    (["--can-esc-nodes", "0:200"], "node ids 1..127"),
    (["--can-esc-nodes", "9:20"], "slots 0..7"),
    (["--can-esc-nodes", "0:20,1:20"], "name one node for two slots"),
    (["--can-esc-nodes", "0:10"], "not the bridge's 10"),
    (["--can-esc-periods", "1"], "--can-esc-periods must be"),
])
def test_bridge_esc_node_flag_errors_are_one_sentence(argv, words, capsys):
    from gcs_bridge.cli import main

    base = ["run", "--vehicle", "configs/vehicles/bluerov2_heavy.toml", "--output", "dronecan",
            "--can-interface", "virtual", "--can-channel", "x"]
    assert main([*base, *argv]) == 2
    err = capsys.readouterr().err
    assert words in err and len(err.strip().splitlines()) == 1, err


def test_esc_node_ids_come_from_the_vehicle_file_and_the_flag_overrides_them(tmp_path):
    import tomllib

    from gcs_bridge.cli import _can_config
    from gcs_bridge.model import VehicleFileError, parse_vehicle

    with open("configs/vehicles/bluerov2_heavy.toml", "rb") as f:
        data = tomllib.load(f)
    data["thrusters"][0]["esc_node_id"] = 40
    params = parse_vehicle(data, "v.toml")
    flags = {"can_interface": "virtual", "can_channel": "x", "can_esc_nodes": "1:41"}
    config = _can_config(params, lambda name, default: flags.get(name, default))
    assert config.esc_node_ids[:3] == (40, 41, None)
    for bad, words in ((0, "an integer 1..127, got 0"), (True, "got True")):
        data["thrusters"][0]["esc_node_id"] = bad
        with pytest.raises(VehicleFileError, match=f"v.toml: thrusters\\[0\\].esc_node_id: .*{words}"):
            parse_vehicle(data, "v.toml")
    data["thrusters"][0]["esc_node_id"] = data["thrusters"][1]["esc_node_id"] = 40
    with pytest.raises(VehicleFileError, match=r"thrusters\[1\].esc_node_id: 40 is the ESC of two thrusters"):
        parse_vehicle(data, "v.toml")
