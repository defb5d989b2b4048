"""Where one telemetry datagram's time goes in the bridge, part by part (µs, median of single calls), and
what one SET_POSITION_TARGET_LOCAL_NED costs; beside them a plain-CPython floor of the same work shape.

    python tools/bench_datagram.py [--n 5000] [--instructions 300]

The core is armed in OFFBOARD with a live velocity setpoint (the law runs), BlueROV2 Heavy (6 DOF x 8
thrusters). Parts: decode (the codec's ``feed`` of the ODOMETRY datagram, and inside it pymavlink's parser
or the fast path, event building, the non-finite check), ``on_vehicle`` (telemetry read, the control step of
`ActuationChain.step`: law + allocation + advance + channels, the encoder), the reply encode, and the whole
datagram. The shell's own work (socket wake-up, ``sendto``) is measured by tools/bench_latency.py.
``--instructions N`` adds callgrind instruction counts per call over N calls (tools/callgrind_segments.py:
steady under load, where the medians are not), with the bridge's work outside the control step.
"""

from __future__ import annotations

import argparse
import math
import struct
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

import callgrind_segments  # noqa: E402

from gcs_bridge.core.actuation import HilEncoder  # noqa: E402
from gcs_bridge.core.assembly import build_vehicle  # noqa: E402
from gcs_bridge.core.bridge import BridgeCore  # noqa: E402
from gcs_bridge.core.telemetry import Rejected, TelemetryReader  # noqa: E402
from gcs_bridge.testing import vehicle_params  # noqa: E402
from protocols.mavlink import events as ev  # noqa: E402
from protocols.mavlink import fast_path  # noqa: E402
from protocols.mavlink.codec import MavlinkCodec, _d_odometry, mavlink2, non_finite_fields  # noqa: E402
from protocols.mavlink.enums import MavCmd, MavFrame  # noqa: E402


def median_us(fn: Callable[[], object], n: int, rounds: int = 3) -> float:
    """Best-round median of ``n`` single calls, µs (the machine is shared: the best round is the least disturbed)."""
    best = math.inf
    clock = time.perf_counter_ns
    for _ in range(rounds):
        samples = np.empty(n)
        for i in range(n):
            t0 = clock()
            fn()
            samples[i] = clock() - t0
        best = min(best, float(np.median(samples)) / 1e3)
    return best


def odometry(k: int) -> ev.Odometry:
    """A vehicle tracking the benched setpoint (errors of either sign: the integral does not wind up and
    the allocation stays in bounds, the case the control loop spends its life in)."""
    wobble = 0.01 * (k % 7 - 3)
    return ev.Odometry(time_usec=(k + 1) * 10_000, frame_id=MavFrame.LOCAL_NED, child_frame_id=MavFrame.BODY_FRD,
                       position_m=(1.0, 2.0, 3.0), q=(0.99, 0.05, 0.02, 0.1), velocity_m_s=(0.3 + wobble, 0.1, 0.0),
                       angular_velocity_rad_s=(0.0, 0.0, 0.1 - wobble))


def armed_core() -> tuple[BridgeCore, MavlinkCodec, ev.SetPositionTargetLocalNed]:
    """A core armed in OFFBOARD by a GCS (system 255) whose velocity setpoint is live: the law runs."""
    core = BridgeCore(vehicle_params("bluerov2_heavy"))
    gcs, wire = MavlinkCodec(255, 190), MavlinkCodec(1, 1)
    setpoint = ev.SetPositionTargetLocalNed(time_boot_ms=0, coordinate_frame=MavFrame.BODY_NED, type_mask=1479,
                                            velocity_m_s=(0.3, 0.1, 0.0), yaw_rate_rad_s=0.1,
                                            target_system=1, target_component=1)
    core.on_vehicle(odometry(-1), 0.0)
    for event in (setpoint,
                  ev.CommandLong(command=MavCmd.DO_SET_MODE, params=(1.0, 6.0, 0, 0, 0, 0, 0), target_system=1,
                                 target_component=1),
                  ev.CommandLong(command=MavCmd.COMPONENT_ARM_DISARM, params=(1.0, 0, 0, 0, 0, 0, 0),
                                 target_system=1, target_component=1),
                  setpoint):
        for received in wire.feed(gcs.encode(event), 0.0):
            core.on_gcs(received, 0.0)
    assert core.armed and core.view().state.setpoint.value == "live", core.view().state
    return core, gcs, setpoint


def floor_datagram(datagram: bytes) -> Callable[[], object]:
    """Plain CPython doing the same shape of work: unpack the frame, check it, a 6x6 law and a 8x6
    allocation on lists, pack a reply — the least any Python implementation of this path could cost."""
    unpack = struct.Struct("<Qfff4fffffff21f21fBBBBb").unpack_from
    pack = struct.Struct("<Q16fBQ").pack
    gains = [[0.1 * (i == j) for j in range(6)] for i in range(6)]
    alloc = [[0.1 * ((i + j) % 3) for j in range(6)] for i in range(8)]

    def step() -> object:
        t = unpack(datagram.ljust(10 + 233 + 2, b"\0"), 10)
        nu = t[8:14]
        if not math.isfinite(sum(nu)):
            return None
        tau = [sum(g * v for g, v in zip(row, nu, strict=True)) for row in gains]
        u = [max(-1.0, min(1.0, sum(a * x for a, x in zip(row, tau, strict=True)))) for row in alloc]
        return pack(t[0], *u, *[0.0] * 8, 0, 0)

    return step


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=5000)
    parser.add_argument("--instructions", type=int, default=0, metavar="CALLS",
                        help="only count instructions per call under callgrind over CALLS calls")
    args = parser.parse_args()
    if args.instructions:
        instruction_counts(args.instructions)
        return
    n = args.n
    sim = MavlinkCodec(1, 1)
    datagrams = [sim.encode(odometry(k)) for k in range(n * 4)]
    core, gcs, setpoint = armed_core()
    bridge_codec = MavlinkCodec(1, 1)
    state = {"k": 0, "now": 0.0}

    sp_frame = gcs.encode(setpoint)

    def keep_streaming() -> None:
        """The GCS's 20 Hz stream, on the benched clock (a lost stream would ramp the law to zero)."""
        if state["k"] % 5 == 0:
            for received in MavlinkCodec(1, 1).feed(sp_frame, state["now"]):
                core.on_gcs(received, state["now"])

    def next_datagram() -> bytes:
        state["k"] += 1
        state["now"] += 0.01
        keep_streaming()
        return datagrams[state["k"] % len(datagrams)]

    parse_only = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    parse_only.robust_parsing = True
    one = datagrams[0]
    message = parse_only.parse_char(one)
    event = _d_odometry(message, 1, 1)
    rows: list[tuple[str, float]] = []

    slow_codec = MavlinkCodec(1, 1, fast_path=False)
    rows.append(("decode: codec.feed, all through pymavlink (fast_path=False)",
                 median_us(lambda: slow_codec.feed(one, 0.0), n)))
    rows.append(("  pymavlink parse_char", median_us(lambda: parse_only.parse_char(one), n)))
    rows.append(("  event building from a pymavlink message", median_us(lambda: _d_odometry(message, 1, 1), n)))
    rows.append(("  non-finite check (generic)", median_us(lambda: non_finite_fields(event), n)))
    rows.append(("decode: codec.feed, fast path", median_us(lambda: bridge_codec.feed(one, 0.0), n)))
    rows.append(("  fast_path.decode_frame (frame check + CRC + unpack + event)",
                 median_us(lambda: fast_path.decode_frame(one, 0), n)))
    rows.append(("  fast_path.surely_finite", median_us(lambda: fast_path.surely_finite(event), n)))
    setup = build_vehicle(core.params)
    reader = TelemetryReader(setup.model.reduce)

    def on_vehicle() -> object:
        state["now"] += 0.01
        state["k"] += 1
        keep_streaming()
        return core.on_vehicle(odometry(state["k"]), state["now"])

    rows.append(("on_vehicle (whole, armed, law in the loop)", median_us(on_vehicle, n)))
    rows.append(("  telemetry read (quaternion -> R, nu)", median_us(lambda: reader.read(event, 0.0), n)))
    sample = reader.read(event, 0.0)
    chain = core.actuation
    controller = core.parameters.controller
    nu_d = setup.model.reduce(np.array([0.3, 0.1, 0.0, 0.0, 0.0, 0.1]))   # the setpoint sent above
    nu_d_dot = np.zeros_like(nu_d)
    saved = chain.controller_state
    rows.append(("  ActuationChain.step (law + allocation + advance + channels)",
                 median_us(lambda: chain.step(controller, sample, nu_d, nu_d_dot, 0.01), n)))
    result = chain.step(controller, sample, nu_d, nu_d_dot, 0.01)
    chain.controller_state = saved
    curves = chain.actuation.curves
    assert curves is not None
    rows.append(("    of which thrust curves (8 forces -> commands)",
                 median_us(lambda: curves.command_from_force(result.allocation.forces_N), n)))
    encoder = HilEncoder()
    rows.append(("  HilEncoder.encode (command -> event)", median_us(lambda: encoder.encode(result.command), n)))
    [reply] = encoder.encode(result.command)
    for label, fast in (("pymavlink", False), ("fast path", True)):
        reply_codec = MavlinkCodec(1, 1, fast_path=fast)
        rows.append((f"reply encode (HIL_ACTUATOR_CONTROLS -> bytes), {label}",
                     median_us(lambda c=reply_codec: c.encode(reply), n)))
    for label, fast in (("pymavlink", False), ("fast path", True)):
        in_codec, out_codec = MavlinkCodec(1, 1, fast_path=fast), MavlinkCodec(1, 1, fast_path=fast)

        def whole(in_codec: MavlinkCodec = in_codec, out_codec: MavlinkCodec = out_codec) -> None:
            data = next_datagram()
            now = state["now"]
            for e in in_codec.feed(data, now):
                out = core.on_vehicle(e, now)
                for x in out.to_vehicle:
                    out_codec.encode(x)
                for x in out.to_gcs:
                    out_codec.encode(x)

        rows.append((f"datagram in -> reply bytes (whole, no sockets), {label}", median_us(whole, n)))
    sp_datagram = gcs.encode(setpoint)
    for label, fast in (("pymavlink", False), ("fast path", True)):
        sp_codec = MavlinkCodec(1, 1, fast_path=fast)

        def on_setpoint(sp_codec: MavlinkCodec = sp_codec) -> None:
            state["now"] += 0.05
            for e in sp_codec.feed(sp_datagram, state["now"]):
                core.on_gcs(e, state["now"])

        rows.append((f"SET_POSITION_TARGET_LOCAL_NED: feed + on_gcs, {label}", median_us(on_setpoint, n)))
    rows.append(("floor: plain CPython, same work shape (unpack, check, 6x6 + 8x6 on lists, pack)",
                 median_us(floor_datagram(one), n)))
    print("| part | median µs |\n|---|---|")
    for name, us in rows:
        print(f"| {name} | {us:.1f} |")


def instruction_counts(calls: int) -> None:
    """Instructions per call of the parts of one ODOMETRY datagram through the bridge (armed, the law in
    the loop, and disarmed) and what the bridge does outside the control step."""
    sim = MavlinkCodec(1, 1)
    datagrams = [sim.encode(odometry(k)) for k in range(calls + 100)]
    events = [odometry(k) for k in range(calls + 100)]
    core, gcs, setpoint = armed_core()
    disarmed = BridgeCore(vehicle_params("bluerov2_heavy"))
    sp_frame = gcs.encode(setpoint)
    state = {"k": 0, "now": 0.0, "disarmed_k": 0}

    def on_vehicle_armed() -> object:
        state["k"] += 1
        state["now"] += 0.001           # 1 kHz telemetry: the setpoint (1 s timeout) stays live for 500 calls
        if state["k"] % 500 == 0:
            for received in MavlinkCodec(1, 1).feed(sp_frame, state["now"]):
                core.on_gcs(received, state["now"])
        return core.on_vehicle(events[state["k"] % len(events)], state["now"])

    def on_vehicle_disarmed() -> object:
        state["disarmed_k"] += 1
        return disarmed.on_vehicle(events[state["disarmed_k"] % len(events)], state["disarmed_k"] * 0.001)

    decode_codec, reply_codec = MavlinkCodec(1, 1), MavlinkCodec(1, 1)
    sample = TelemetryReader(build_vehicle(core.params).model.reduce).read(events[0], 0.0)
    assert not isinstance(sample, Rejected) and sample is not None
    chain, controller = core.actuation, core.parameters.controller
    nu_d = np.array([0.3, 0.1, 0.0, 0.0, 0.0, 0.1])
    nu_d_dot = np.zeros(6)
    saved = chain.controller_state

    def control_step() -> object:
        result = chain.step(controller, sample, nu_d, nu_d_dot, 0.01)
        chain.controller_state = saved
        return result

    [reply] = HilEncoder().encode(control_step().command)
    cases: dict[str, Callable[[], object]] = {
        "decode: codec.feed of the ODOMETRY datagram": lambda: decode_codec.feed(datagrams[3], 0.0),
        "on_vehicle, armed (law in the loop)": on_vehicle_armed,
        "  ActuationChain.step (the control step)": control_step,
        "on_vehicle, disarmed": on_vehicle_disarmed,
        "reply encode (HIL_ACTUATOR_CONTROLS -> bytes)": lambda: reply_codec.encode(reply),
        "next_tick_s (asked after every datagram)": core.next_tick_s,
    }
    counts = callgrind_segments.instructions_per_call(cases, calls)
    if counts is None:
        print("valgrind is not installed: no instruction counts")
        return
    print("| part | instructions per call |\n|---|---|")
    for name, count in counts.items():
        print(f"| {name} | {count / 1e3:.1f} k |")
    outside = counts["on_vehicle, armed (law in the loop)"] - counts["  ActuationChain.step (the control step)"]
    print(f"| on_vehicle, armed, outside the control step | {outside / 1e3:.1f} k |")


if __name__ == "__main__":
    main()
