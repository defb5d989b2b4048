"""The bridge under fuzzed GCS traffic, two ways (tests/test_fuzz.py; tools/fuzz_mavlink.py runs the process one).

`run_fuzz_in_memory`: the frames go through the bridge's codec into `BridgeCore` on a
`gcs_bridge.testing.SystemPair`, whose simulated vehicle answers every actuator command — the same
bytes as over UDP, on the simulator's clock, far faster; the suite's 10⁴ frames run here.

`run_fuzz`: a running `gcs-bridge run` process over UDP; the harness plays both the GCS (hostile frames +
interleaved valid setpoints) and the vehicle (ODOMETRY at ~200 Hz, reading every actuator command the
bridge answers with). What only a process can show: the UDP shell stays up under hostile datagrams."""

from __future__ import annotations

import math
import socket
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tools"))

from fuzz_mavlink import frames, valid_setpoint  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from protocols.mavlink import events as ev  # noqa: E402
from protocols.mavlink.codec import MavlinkCodec  # noqa: E402
from tests.sitl import bridge_args, free_udp_port, processes  # noqa: E402

RESTORE = [(b"TLM_TIMEOUT", 0.3), (b"SP_TIMEOUT", 1.0), (b"MAX_U", 0.8), (b"TR_KD_U", 3.0), (b"CL_KD_U", 70.0)]


@dataclass
class FuzzResult:
    frames_sent: int = 0
    commands_seen: int = 0
    bad_commands: int = 0
    bridge_alive: bool = False
    obeyed_phases: int = 0
    phases: int = 0
    notes: list[str] = field(default_factory=list)
    rejected_by_codec: int = 0        # in memory: bad CRC/prefix/frame, truncated, signature (the bridge's codec)
    non_finite_dropped: int = 0       # in memory: CRC-valid frames with NaN/Inf where a number must be finite
    events_to_core: int = 0           # in memory: decoded events the core had to handle
    core_exceptions: int = 0          # in memory: frames on which the core raised (each one a bug: wire input)

    @property
    def passed(self) -> bool:
        return (self.bridge_alive and self.bad_commands == 0 and self.commands_seen > 0
                and self.obeyed_phases == self.phases)


def run_fuzz(count: int, seed: int, tmp: Path, phase_frames: int = 2500) -> FuzzResult:
    result = FuzzResult()
    from gcs_bridge.core.assembly import build_vehicle
    from gcs_bridge.model import load_vehicle

    setup = build_vehicle(load_vehicle(ROOT / "configs" / "vehicles" / "bluerov2_heavy.toml"))
    surge_weights = [(t.esc_index, float(setup.actuation.B[0, i]) * t.direction)
                     for i, t in enumerate(setup.params.thrusters)]
    gcs_port, vehicle_port = free_udp_port(), free_udp_port()
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", gcs_port))
    gcs.setblocking(False)
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.setblocking(False)
    vcodec = MavlinkCodec(1, 1)
    reader = MavlinkCodec(1, 1)
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    k = 0
    bridge_addr: tuple[str, int] | None = None
    last_tau_sign: list[float] = []

    def tick_vehicle() -> None:
        nonlocal k
        k += 1
        vehicle.sendto(vcodec.encode(ev.Odometry(
            time_usec=k * 5000, frame_id=1, child_frame_id=12, position_m=(0, 0, 0), q=(1.0, 0, 0, 0),
            velocity_m_s=(0.0, 0, 0), angular_velocity_rad_s=(0, 0, 0))), ("127.0.0.1", vehicle_port))
        while True:
            try:
                data = vehicle.recv(65536)
            except BlockingIOError:
                return
            for e in reader.feed(data, 0.0):
                if isinstance(e, ev.HilActuatorControls):
                    result.commands_seen += 1
                    if not all(math.isfinite(c) and -1.0 <= c <= 1.0 for c in e.controls):
                        result.bad_commands += 1
                    if e.mode & 128:   # armed answers: the surge force the commands ask for
                        last_tau_sign.append(sum(w * e.controls[c] for c, w in surge_weights))

    def drain_gcs() -> None:
        nonlocal bridge_addr
        while True:
            try:
                _, addr = gcs.recvfrom(65536)
                bridge_addr = addr
            except BlockingIOError:
                return

    def to_bridge(data: bytes) -> None:
        if bridge_addr is not None:
            gcs.sendto(data, bridge_addr)

    log = tmp / f"fuzz-bridge-{seed}.csv"

    def nu_d_u_in_force() -> float | None:
        lines = log.read_text().splitlines()
        if len(lines) < 2:
            return None
        header, last = lines[0].split(","), lines[-1].split(",")
        return float(last[header.index("nu_d_u")]) if len(last) == len(header) else None

    with processes(("bridge", bridge_args("bluerov2_heavy", gcs_port, vehicle_port, "--log", str(log))),
                   tmp=tmp) as procs:
        deadline = time.monotonic() + 15
        while bridge_addr is None and time.monotonic() < deadline:
            tick_vehicle()
            drain_gcs()
            time.sleep(0.01)
        arm = mavlink.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav)
        offboard = mavlink.MAVLink_command_long_message(1, 1, 176, 0, 1, 6, 0, 0, 0, 0, 0).pack(mav)

        def take_control(u: float) -> None:
            """A setpoint (the stream OFFBOARD needs), OFFBOARD, ARM: fuzzed commands may have changed any."""
            to_bridge(valid_setpoint(mav, u))
            to_bridge(offboard)
            to_bridge(arm)
        for _ in range(20):
            take_control(0.0)
            tick_vehicle()
            drain_gcs()
            time.sleep(0.01)
        u = 0.3
        sent_in_phase = 0
        last_vehicle = time.monotonic()
        for data in frames(seed, count):
            to_bridge(data)
            result.frames_sent += 1
            sent_in_phase += 1
            if result.frames_sent % 25 == 0:
                take_control(u)   # fuzzed commands may disarm it or change its mode; a real GCS re-arms too
            if time.monotonic() - last_vehicle > 0.005:
                tick_vehicle()
                drain_gcs()
                last_vehicle = time.monotonic()
            if sent_in_phase >= phase_frames:
                # the valid setpoint of this phase must be the one in force: surge thrust sign follows u.
                # Fuzzed PARAM_SETs may legitimately have changed limits or timeouts (a 20 ms telemetry
                # timeout zeroes thrust between our ticks): restore them, as the GCS operator would.
                for name, value in RESTORE:
                    to_bridge(mavlink.MAVLink_param_set_message(1, 1, name, value, 9).pack(mav))
                for _ in range(10):
                    take_control(u)
                    tick_vehicle()
                    time.sleep(0.003)
                result.phases += 1
                # the bridge may still be working through the fuzz backlog in its socket buffer
                in_force = nu_d_u_in_force()
                settle_until = time.monotonic() + 2.0
                while (in_force is None or abs(in_force - u) > 1e-6) and time.monotonic() < settle_until:
                    to_bridge(valid_setpoint(mav, u))
                    tick_vehicle()
                    time.sleep(0.01)
                    in_force = nu_d_u_in_force()
                if in_force is not None and abs(in_force - u) < 1e-6 and last_tau_sign:
                    result.obeyed_phases += 1
                else:
                    result.notes.append(f"phase {result.phases}: sent u = {u}, ν_d,u in force = {in_force}, "
                                        f"armed commands seen {len(last_tau_sign)}")
                u = -u
                sent_in_phase = 0
                last_tau_sign.clear()
            if result.frames_sent % 200 == 0:
                time.sleep(0.001)   # let the bridge breathe: this is a fuzz test, not a flood test
        time.sleep(0.2)
        result.bridge_alive = procs[0].popen.poll() is None and "Traceback" not in procs[0].stderr
        if not result.bridge_alive:   # dead, or alive after an exception escaped into the event loop
            result.notes.append(procs[0].stderr[-2000:])
    gcs.close()
    vehicle.close()
    return result


# the parameters the fuzzer's PARAM_SETs name (tools/fuzz_mavlink.py); restored between phases, as an operator would
FUZZED_PARAMETERS = ("TR_KD_U", "CTL_TYPE", "MAX_U", "TLM_TIMEOUT", "SP_TIMEOUT", "CL_KD_U")


def run_fuzz_in_memory(count: int, seed: int, phase_frames: int = 2500, frames_per_step: int = 25) -> FuzzResult:
    """``count`` fuzzed frames into a bridge on a `SystemPair` (BlueROV2 Heavy, 100 Hz simulator):
    ``frames_per_step`` frames, a valid setpoint and an ARM per simulator step. Every ``phase_frames``
    frames the fuzzed parameters are restored and the phase's setpoint u (alternating ±0.3 m/s) must be
    the ν_d in force, armed, with the simulator's surge force pushing towards it."""
    from gcs_bridge.testing import SystemPair

    result = FuzzResult()
    pair = SystemPair("bluerov2_heavy")
    pair.gcs.arm_when_ready()
    initial = {e.param_id: e.value for e in pair.gcs.request_params()}
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    u = 0.3
    in_phase = 0
    for data in frames(seed, count):
        try:
            pair.gcs.send_raw(data)
        except Exception as exc:  # noqa: BLE001 - wire input must never raise: count it, show the first ones
            result.core_exceptions += 1
            if result.core_exceptions <= 3:
                result.notes.append(f"frame {result.frames_sent} {data.hex()}: {type(exc).__name__}: {exc}")
        result.frames_sent += 1
        in_phase += 1
        if result.frames_sent % frames_per_step == 0:
            pair.gcs.send_raw(valid_setpoint(mav, u))
            pair.gcs.arm()                     # fuzzed commands may disarm it; a real GCS re-arms too
            pair.step()
        if in_phase >= phase_frames:
            result.phases += 1
            for name in FUZZED_PARAMETERS:
                pair.gcs.param_set(name, initial[name])
            pair.gcs.arm()
            since = pair.now
            pair.run(0.3, every=lambda p, u=u: p.gcs.send_raw(valid_setpoint(mav, u)))
            view = pair.bridge_view()
            record = pair.last_record
            surge = float(record.output.tau[0]) if record is not None else 0.0
            armed = [c for t, c in pair.vehicle_commands if t >= since and c.mode & 128]
            if view.armed and abs(float(view.nu_d[0]) - u) < 1e-6 and armed and surge * u > 0:
                result.obeyed_phases += 1
            else:
                result.notes.append(f"phase {result.phases}: sent u = {u}, ν_d,u in force = {view.nu_d[0]}, "
                                    f"armed {view.armed}, surge force {surge:.3g}, armed commands {len(armed)}")
            u, in_phase = -u, 0
    pair.run(0.5)
    for _, command in pair.vehicle_commands:
        result.commands_seen += 1
        if not all(math.isfinite(c) and -1.0 <= c <= 1.0 for c in command.controls):
            result.bad_commands += 1
    # alive: it still ticks (heartbeats in the last second) and still answers a parameter read
    beats = pair.gcs.of_type(ev.Heartbeat, pair.now - 1.0)
    result.bridge_alive = (bool(beats) and pair.gcs.param("MAX_U") == initial["MAX_U"]
                           and result.core_exceptions == 0)
    stats = pair.bridge_gcs_codec.stats
    result.rejected_by_codec = stats.bad_crc + stats.bad_prefix + stats.bad_frame + stats.truncated
    result.non_finite_dropped = stats.non_finite
    result.events_to_core = stats.events
    return result
