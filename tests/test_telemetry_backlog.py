"""A bridge that falls behind its telemetry answers the newest sample, not the oldest queued one.

The event loop reads one datagram per turn; a bridge slower than the vehicle's telemetry (a busy
machine: `make demo` at 500 Hz) used to answer every queued ODOMETRY in order, each a full receive
buffer late (~170 datagrams, 0.3 s at 500 Hz), which turned `make demo`'s airship unstable
(docs/tuning.md). Real sockets on 127.0.0.1, the service in-process."""

from __future__ import annotations

import asyncio
import socket

from gcs_bridge.model import load_vehicle
from gcs_bridge.service import ServiceConfig, run_service
from gcs_bridge.transports.udp import LinkSpec
from protocols.mavlink import MavlinkCodec
from protocols.mavlink import events as ev
from tests.conftest import ROOT
from tests.sitl import free_udp_port

QUEUED = 40


def _odometry(time_usec: int) -> ev.Odometry:
    return ev.Odometry(time_usec=time_usec, frame_id=1, child_frame_id=12, position_m=(0.0, 0.0, 0.0),
                       q=(1.0, 0.0, 0.0, 0.0), velocity_m_s=(0.0, 0.0, 0.0), angular_velocity_rad_s=(0.0, 0.0, 0.0))


async def _answered_times() -> list[int]:
    params = load_vehicle(ROOT / "configs" / "vehicles" / "bluerov2_heavy.toml")
    bridge_port = free_udp_port()
    config = ServiceConfig(gcs_links=(LinkSpec("udpout", "127.0.0.1", free_udp_port()),),
                           vehicle_link=LinkSpec("udpin", "127.0.0.1", bridge_port), duration_s=1.5)
    ready = asyncio.Event()
    service = asyncio.create_task(run_service(params, config, ready=ready))
    await ready.wait()
    vehicle = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle.bind(("127.0.0.1", 0))
    vehicle.setblocking(False)
    codec = MavlinkCodec(1, 1)
    try:
        # sent without yielding to the loop: all of them wait on the bridge's socket before it reads one
        for k in range(1, QUEUED + 1):
            vehicle.sendto(codec.encode(_odometry(2000 * k)), ("127.0.0.1", bridge_port))
        await asyncio.sleep(0.3)
        answers: list[int] = []
        while True:
            try:
                data = vehicle.recv(65536)
            except BlockingIOError:
                break
            answers += [e.time_usec for e in codec.feed(data, 0.0) if isinstance(e, ev.HilActuatorControls)]
    finally:
        vehicle.close()
        await service
    return answers


def test_a_backlog_of_telemetry_is_answered_once_for_the_newest_sample():
    answers = asyncio.run(_answered_times())
    assert answers, "the bridge answered nothing"
    assert set(answers) == {2000 * QUEUED}, f"answered {len(set(answers))} samples, the first {answers[:5]}"
