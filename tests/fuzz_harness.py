"""A running bridge under fuzzed GCS traffic (used by tests/test_fuzz.py and tools/fuzz_mavlink.py).

The harness plays both the GCS (hostile frames + interleaved valid setpoints) and the vehicle (ODOMETRY
at ~200 Hz, reading every actuator command the bridge answers with)."""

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

    @property
    def passed(self) -> bool:
        return (self.bridge_alive and self.bad_commands == 0 and self.commands_seen > 0
                and self.obeyed_phases == self.phases)


def run_fuzz(count: int, seed: int, tmp: Path, phase_frames: int = 2500) -> FuzzResult:
    result = FuzzResult()
    from gcs_bridge.model import load_vehicle
    from gcs_bridge.core.assembly import build_vehicle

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
        for _ in range(20):
            to_bridge(arm)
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
                to_bridge(valid_setpoint(mav, u))
                to_bridge(arm)    # fuzzed commands may disarm it; a real GCS re-arms too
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
                    to_bridge(arm)
                    to_bridge(valid_setpoint(mav, u))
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
        result.bridge_alive = procs[0].popen.poll() is None
        if not result.bridge_alive:
            result.notes.append(procs[0].stderr[-2000:])
    gcs.close()
    vehicle.close()
    return result
