"""One simulator step of sim-vehicle (BlueROV2 Heavy, armed, 100 Hz), part by part, against the bare numpy
floor of tools/bench_control.py measured in the same run.

    python tools/bench_simulator.py [--calls 5000] [--rounds 5] [--instructions 1000]

Rows: the step the node and the in-memory pair run (`SimulatedVehicle.step`: thrusters, then RK4 of the
truth plant), its two parts, the telemetry of a step as the node and the pair send it (one datagram packed
straight from the state), the same as events and as events encoded by the codec, and the decoding of the
bridge's HIL_ACTUATOR_CONTROLS answer. Medians and instruction counts as in tools/bench_control.py.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tools"))

import bench_control  # noqa: E402

from gcs_bridge.model import load_vehicle  # noqa: E402
from gcs_bridge.model.plant import step_plant  # noqa: E402
from protocols.mavlink import events as ev  # noqa: E402
from protocols.mavlink.codec import MavlinkCodec  # noqa: E402
from protocols.mavlink.enums import HIL_CHANNELS, MavComponent, MavModeFlag  # noqa: E402
from sim_vehicle.config import SimConfig  # noqa: E402
from sim_vehicle.simulator import SimulatedVehicle  # noqa: E402
from sim_vehicle.telemetry_frames import TelemetryEncoder  # noqa: E402
from sim_vehicle.thrusters import actuator_command  # noqa: E402

VEHICLES = ROOT / "configs" / "vehicles"
ALL_TELEMETRY_STEP = 48   # a step that carries ODOMETRY, ATTITUDE and LOCAL_POSITION_NED at the default rates


def cases() -> tuple[dict[str, Callable[[], object]], list[str]]:
    timed, _ = bench_control.cases()
    floor_name = next(iter(timed))
    params = load_vehicle(VEHICLES / "bluerov2_heavy.toml")
    config = SimConfig()
    vehicle = SimulatedVehicle(params, config)
    controls = (0.3, -0.2, 0.25, -0.1, 0.4, -0.4, 0.35, -0.3) + (0.0,) * (HIL_CHANNELS - 8)
    answer = ev.HilActuatorControls(time_usec=0, controls=controls, mode=MavModeFlag.SAFETY_ARMED, flags=0)
    vehicle.receive(answer, 0.0)
    for _ in range(50):                              # thrust spun up, the vehicle moving
        vehicle.step(0.0)
    x0, k0 = vehicle.plant.x.copy(), vehicle.plant.step_index
    command = vehicle.active_command(0.0)
    tau = vehicle.actuation.step(command, 0.0).tau
    codec = MavlinkCodec(config.system_id, MavComponent.AUTOPILOT1)
    encoder = TelemetryEncoder(config.system_id, MavComponent.AUTOPILOT1, config.noise)
    bridge = MavlinkCodec(1, 1)
    reply = bridge.encode(answer)

    def step() -> None:
        vehicle.plant.x, vehicle.plant.step_index = x0, k0   # the same state every call
        vehicle.step(0.0)

    def telemetry() -> list[ev.MavlinkEvent]:
        vehicle.plant.step_index = ALL_TELEMETRY_STEP
        vehicle._telemetry_cache = vehicle._measured_cache = None   # noqa: SLF001 - rebuild, as a new step does
        return vehicle.telemetry()

    def telemetry_encoded() -> bytes:
        return b"".join(codec.encode(e) for e in telemetry())

    def telemetry_datagram() -> bytes:
        vehicle.plant.step_index = ALL_TELEMETRY_STEP
        vehicle._measured_cache = None                       # noqa: SLF001 - rebuild, as a new step does
        return vehicle.telemetry_datagram(encoder)

    rows: dict[str, Callable[[], object]] = {
        "simulator step (thrusters + RK4), SimulatedVehicle.step": step,
        "  thrusters: ThrusterBank.step": lambda: vehicle.actuation.step(command, 0.0),
        "  RK4 of the truth plant: step_plant": lambda: step_plant(vehicle.plant.model, x0, tau, config.dt_s),
        "telemetry datagram of a step, as sent (SimulatedVehicle.telemetry_datagram)": telemetry_datagram,
        "  the same as events (ODOMETRY + ATTITUDE + LOCAL_POSITION_NED): telemetry()": telemetry,
        "  the events encoded by MavlinkCodec (the path before telemetry_datagram)": telemetry_encoded,
        "HIL_ACTUATOR_CONTROLS decoded + accepted": lambda: vehicle.receive(codec.feed(reply, 0.0)[0], 0.0),
        "actuator command sanitised (actuator_command)": lambda: actuator_command(controls, MavModeFlag.SAFETY_ARMED),
    }
    assert len(telemetry()) == 3, [type(e).__name__ for e in telemetry()]
    twin = MavlinkCodec(config.system_id, MavComponent.AUTOPILOT1)     # the encoder's twin, both at seq 0
    assert telemetry_datagram() == b"".join(twin.encode(e) for e in telemetry())
    return {floor_name: timed[floor_name], **rows}, list(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=5000, help="calls per row per round")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--instructions", type=int, default=0, metavar="CALLS",
                        help="also count instructions per call under callgrind over CALLS calls")
    args = parser.parse_args()
    timed, order = cases()
    bench_control.report(timed, order, args.calls, args.rounds, args.instructions)


if __name__ == "__main__":
    main()
