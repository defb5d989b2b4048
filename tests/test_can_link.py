"""CanLink over python-can's in-process `virtual` bus, against the simulator's emulated ESCs on the same
bus: rate cap, zeros while disarmed, NodeStatus, ESC silence -> health callback -> recovery, and bus
faults (send errors, bus-off, slow sends, a bus that will not open or dies) that never stall the loop."""

from __future__ import annotations

import asyncio
import errno
import itertools
import time

import can
import numpy as np
import pytest

from gcs_bridge.can_link import CanBusSpec, CanLink, CanLinkConfig, parse_can_bus
from gcs_bridge.core.esc_health import EscHealthConfig
from protocols.dronecan import CanFrame, DronecanDecoder, NodeStatus
from sim_vehicle.can_host import CanHostSpec, EscCanNode
from sim_vehicle.esc_emulation import EscBank, EscFailure

_channels = itertools.count()
COMMANDS = [0.1, -0.2, 0.3, -0.4, 0.5, -0.6, 0.7, -0.8] + [0.0] * 8
EXPECTED = tuple(round(8191 * c) for c in COMMANDS[:8])


def _channel() -> str:
    return f"can-link-test-{next(_channels)}-{time.monotonic_ns()}"


def _config(channel: str, **kw) -> CanLinkConfig:  # type: ignore[no-untyped-def]
    return CanLinkConfig(bus=CanBusSpec("virtual", channel), n_esc=8, esc_of_thruster=tuple(range(8)), **kw)


class FaultyBus(can.BusABC):
    """A virtual bus whose sends can be made to fail (buffer full, bus-off), to be slow, or whose
    receive can be made to fail (a dead adapter)."""

    def __init__(self, channel: str) -> None:
        self.inner = can.Bus(interface="virtual", channel=channel)
        self.mode: str | None = None
        self.channel_info = f"faulty virtual {channel}"
        super().__init__(channel=channel)

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        if self.mode == "buffer full":
            raise can.CanOperationError("Transmit buffer full")
        if self.mode == "bus-off":
            raise can.CanOperationError("Failed to transmit: Network is down", error_code=errno.ENETDOWN)
        if self.mode == "slow":
            time.sleep(0.05)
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
    async def scenario():  # type: ignore[no-untyped-def]
        channel = _channel()
        escs = await _escs(channel)
        sniffer = can.Bus(interface="virtual", channel=channel)
        link = CanLink(_config(channel, max_rate_hz=200.0), on_report=lambda s, t: None)
        await link.start()
        await _control_loop(link, 0.2, 0.005, armed=False)
        disarmed = escs.bank.last_command
        calls = len(await _control_loop(link, 1.0, 0.0005))           # asking at up to 2 kHz
        sent = link.stats.transfers_sent
        armed = escs.bank.last_command
        link.send_commands([0.0] * 16, False, 0.0)                   # what the core's shutdown sends
        await link.close()
        await asyncio.sleep(0.05)
        frames = []
        while (m := sniffer.recv(0.0)) is not None:
            frames.append(CanFrame(m.arbitration_id, bytes(m.data), m.is_extended_id))
        sniffer.shutdown()
        await escs.close()
        return disarmed, calls, sent, armed, escs.bank.last_command, frames, link.stats

    disarmed, calls, sent, armed, last, frames, stats = asyncio.run(scenario())
    assert disarmed is not None and disarmed.cmd == (0,) * 8 and disarmed.source_node_id == 10
    assert armed is not None and armed.cmd == EXPECTED
    assert calls > 400
    # 0.2 s at 200 Hz of disarmed commands, then at most 200 transfers in the second asked at > 400 Hz
    assert 150 <= sent <= 40 + 200 + 3, (calls, sent)
    assert stats.commands_coalesced > 0 and stats.send_failures == 0
    assert last is not None and last.cmd == (0,) * 8                 # the zero went out before close
    beats = [m for m in DronecanDecoder().feed_all(frames, 0.0) if isinstance(m, NodeStatus)]
    assert [b.uptime_s for b in beats if b.source_node_id == 10] == [0, 1]      # the bridge's own, 1 Hz
    assert {b.source_node_id for b in beats} == {10, *range(20, 28)}           # and the ESCs'


def test_a_silent_esc_fails_its_thruster_and_comes_back():
    timeout_s = 0.4

    async def scenario():  # type: ignore[no-untyped-def]
        channel = _channel()
        escs = await _escs(channel, failures=[EscFailure(2, 0.3, "silent", 1.0), EscFailure(5, 0.3, "errors", 0.6)])
        loop = asyncio.get_running_loop()
        masks, reports = [], []
        t0 = loop.time()
        link = CanLink(_config(channel, health=EscHealthConfig(silence_timeout_s=timeout_s, restore_hold_s=0.3)),
                       on_health=lambda m: masks.append((loop.time() - t0, m.tolist())),
                       on_report=lambda s, t: reports.append((loop.time() - t0, s, t)))
        await link.start()
        await _control_loop(link, 2.3, 0.01)
        await link.close()
        await escs.close()
        return masks, reports, link

    masks, reports, link = asyncio.run(scenario())
    texts = [t for _, _, t in reports]
    assert any(t.startswith("ESC 2 failed: silent") for t in texts), texts
    assert any(t.startswith("ESC 5 failed: errors") for t in texts), texts
    assert "ESC 2 back: reporting again" in texts and "ESC 5 back: reporting again" in texts
    down = next(t for t, m in masks if not m[2])
    up = next(t for t, m in masks if t > down and m[2])
    assert 0.3 + timeout_s - 0.1 < down < 0.3 + timeout_s + 0.25        # last Status just before 0.3 s
    assert 1.0 + 0.3 - 0.05 < up < 1.0 + 0.3 + 0.3                      # back at 1.0 s, + the hold
    assert masks[-1][1] == [True] * 8 and link.stats.esc_failures == 2 and link.stats.esc_recoveries == 2


@pytest.mark.parametrize("fault", ["buffer full", "bus-off", "slow"])
def test_bus_faults_never_stall_the_control_loop(fault):
    period_s = 0.01

    async def scenario():  # type: ignore[no-untyped-def]
        channel = _channel()
        escs = await _escs(channel)
        bus = FaultyBus(channel)
        reports = []
        link = CanLink(_config(channel), bus_factory=lambda: bus, on_report=lambda s, t: reports.append(t))
        await link.start()
        durations = await _control_loop(link, 0.3, period_s)
        bus.mode = fault
        durations += await _control_loop(link, 0.5, period_s)
        during = escs.bank.stats.raw_commands
        bus.mode = None
        durations += await _control_loop(link, 0.4, period_s)
        after = escs.bank.stats.raw_commands
        await link.close()
        await escs.close()
        return durations, reports, link.stats, during, after

    durations, reports, stats, during, after = asyncio.run(scenario())
    d = np.array(durations)
    assert len(d) >= 0.9 * 1.2 / period_s                          # the loop kept its rate
    # no call waits on the bus: a blocking design takes > 50 ms on every call of the "slow" phase. One
    # or two calls may still lose the CPU to the OS on a loaded machine (seen: 46 ms once in 8 runs
    # with the whole suite running beside it), which is not the bus's doing.
    slow = int((d > period_s).sum())
    assert slow <= 2, f"{slow} send_commands calls took longer than one period (max {d.max() * 1e3:.1f} ms)"
    assert np.percentile(d, 95) < 2e-3 and np.median(d) < 2e-4
    assert after - during >= 25                                    # commands flow again once the fault clears
    if fault == "slow":
        assert stats.max_send_s >= 0.05 and stats.commands_coalesced >= 20
    else:
        assert stats.failures_by_kind.get(fault, 0) >= 20, stats.failures_by_kind     # ~50 asked
        assert f"CAN send failing ({fault})" in reports
        assert any(r.startswith("CAN sends OK again") for r in reports), reports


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
