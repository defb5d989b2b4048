"""`gcs-bridge run`: the asyncio shell around `BridgeCore` — UDP links in, events through the core,
datagrams out. Nothing here decides anything; it moves bytes and keeps time.
"""

from __future__ import annotations

import asyncio
import contextlib
import csv
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, TextIO

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.core import ActuatorCommand, BridgeConfig, BridgeCore, Outputs
from gcs_bridge.model import VehicleParams
from gcs_bridge.transports.udp import LinkSpec, UdpLink
from protocols.mavlink import events as ev
from protocols.mavlink.codec import MavlinkCodec
from protocols.mavlink.enums import HIL_CHANNELS

if TYPE_CHECKING:
    from gcs_bridge.can_link import CanLink, CanLinkConfig
    from gcs_bridge.core.arbitration import SetpointArbiter
    from gcs_bridge.transports.zenoh_session import ZenohSettings
    from gcs_bridge.zenoh_link import ZenohLink
    from protocols.mavlink.codec import SigningConfig

Emit = Callable[[Outputs, float], None]


@dataclass(frozen=True)
class ZenohOptions:
    vehicle_name: str
    settings: ZenohSettings
    publish_rate_hz: float = 50.0


@dataclass(frozen=True)
class SigningOptions:
    key: bytes                             # 32-byte secret (never logged)
    state_path: Path | None = None         # where the replay timestamps survive a restart
    link_id: int = 0


@dataclass(frozen=True)
class ServiceConfig:
    gcs_links: tuple[LinkSpec, ...]
    vehicle_link: LinkSpec
    bridge: BridgeConfig = field(default_factory=BridgeConfig)
    tick_period_s: float = 0.005
    duration_s: float | None = None        # stop after this long (demos, tests); None = until a signal
    log_path: Path | None = None           # CSV of every control step
    zenoh: ZenohOptions | None = None      # the optional zenoh data plane
    signing: SigningOptions | None = None  # MAVLink 2 signing on the GCS link(s)
    can: CanLinkConfig | None = None       # --output dronecan: actuator commands go to the CAN bus


class _StepLog:
    """CSV of the control: bridge time, telemetry time, ν, ν_d, τ delivered, actuator commands."""

    def __init__(self, path: Path, core: BridgeCore) -> None:
        self._file: TextIO = open(path, "w", newline="", buffering=1)  # noqa: SIM115 - line-buffered: readable live
        self._writer = csv.writer(self._file)
        d = core.dofs
        self._zero_tau = [0.0] * len(d)
        self._writer.writerow(["t_s", "time_usec", "armed", *[f"nu_{x}" for x in d], *[f"nu_d_{x}" for x in d],
                               *[f"tau_{x}" for x in d], *[f"cmd_{i}" for i in range(HIL_CHANNELS)]])

    def write(self, now: float, core: BridgeCore, command: ActuatorCommand) -> None:
        view = core.view()
        tel = view.telemetry
        if tel is None:
            return
        tau = view.tau_achieved if view.tau_achieved is not None else self._zero_tau
        self._writer.writerow([f"{now:.6f}", command.time_usec, int(view.armed),
                               *(f"{v:.6g}" for v in tel.nu), *(f"{v:.6g}" for v in view.nu_d),
                               *(f"{v:.6g}" for v in tau), *(f"{c:.5f}" for c in command.channels)])

    def close(self) -> None:
        self._file.close()


async def run_service(params: VehicleParams, config: ServiceConfig, *, ready: asyncio.Event | None = None) -> int:
    """Run the bridge until SIGINT/SIGTERM or ``duration_s``; zero thrust is sent before returning."""
    loop = asyncio.get_running_loop()
    core = BridgeCore(params, config.bridge)
    bridge_cfg = config.bridge
    signing = _signing(config.signing)
    gcs_codec = MavlinkCodec(bridge_cfg.system_id, bridge_cfg.component_id, signing=signing)
    vehicle_codec = MavlinkCodec(bridge_cfg.system_id, bridge_cfg.component_id)
    log = _StepLog(config.log_path, core) if config.log_path else None
    gcs_links: list[UdpLink] = []
    vehicle_links: list[UdpLink] = []
    can_link: CanLink | None = None

    zenoh_link: ZenohLink | None = None
    arbiter: SetpointArbiter | None = None
    zenoh_period = 1.0 / config.zenoh.publish_rate_hz if config.zenoh is not None else 0.0
    zenoh_last = [-1e9]

    def emit(out: Outputs, now: float) -> None:
        for event in out.to_gcs:
            data = gcs_codec.encode(event, time.time()) if signing is not None else gcs_codec.encode(event)
            for link in gcs_links:
                link.send(data)
        for event in out.to_vehicle:
            data = vehicle_codec.encode(event)
            for link in vehicle_links:
                link.send(data)
        for command in out.actuator_commands:
            if can_link is not None:
                can_link.send_commands(command.channels.tolist(), command.armed, now)
            if log is not None:
                log.write(now, core, command)

    def on_gcs(data: bytes) -> None:
        now = loop.time()
        for event in gcs_codec.feed(data, now):
            out = core.on_gcs(event, now)
            emit(out, now)
            if arbiter is not None and out.setpoint_accepted:
                arbiter.mavlink_setpoint(now)   # a live MAVLink stream has priority over zenoh

    def on_vehicle(data: bytes) -> None:
        now = loop.time()
        for event in vehicle_codec.feed(data, now):
            if zenoh_link is not None:
                zenoh_link.observe_vehicle(event)
            emit(core.on_vehicle(event, now), now)   # the actuator datagram goes out first ...
            if zenoh_link is not None and isinstance(event, ev.Odometry) and now - zenoh_last[0] >= zenoh_period:
                zenoh_last[0] = now
                zenoh_link.publish(core, now, arbiter)   # ... then the zenoh snapshot, at ≤ publish_rate_hz

    for spec in config.gcs_links:
        gcs_links.append(await UdpLink.open(spec, on_gcs))
    vehicle_links.append(await UdpLink.open(config.vehicle_link, on_vehicle))
    if config.can is not None:
        can_link = await _start_can(config.can, core, emit, loop)
    if config.zenoh is not None:
        zenoh_link, arbiter = _start_zenoh(config.zenoh, core, emit, loop)

    stop = asyncio.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    if config.duration_s is not None:
        loop.call_later(config.duration_s, stop.set)
    if ready is not None:
        ready.set()
    try:
        while not stop.is_set():
            emit(core.tick(loop.time()), loop.time())
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(stop.wait(), config.tick_period_s)
    finally:
        now = loop.time()
        emit(core.shutdown(now), now)
        if can_link is not None:
            await can_link.close()  # sends the zero command first
            print(f"gcs-bridge: {can_link.stats.summary()}", file=sys.stderr)
        await asyncio.sleep(0.05)   # let the zero command leave before the sockets close
        for link in (*gcs_links, *vehicle_links):
            link.close()
        if zenoh_link is not None:
            zenoh_link.close()
        if signing is not None and config.signing is not None and config.signing.state_path is not None:
            _save_signing_state(signing, config.signing.state_path)
        if log is not None:
            log.close()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
    print(f"gcs-bridge: stopped; {core.counters}", file=sys.stderr)
    return 0


async def _start_can(config: CanLinkConfig, core: BridgeCore, emit: Emit,
                     loop: asyncio.AbstractEventLoop) -> CanLink:
    """The DroneCAN output: ESC health re-allocates the core; CAN events become STATUSTEXT."""
    from gcs_bridge.can_link import CanLink

    def on_health(mask: NDArray[np.bool_]) -> None:
        now = loop.time()
        emit(core.set_thruster_health(mask, now), now)

    def on_report(severity: int, text: str) -> None:
        print(f"gcs-bridge: {text}", file=sys.stderr)
        emit(Outputs(to_gcs=[ev.StatusText(severity=severity, text=text[: ev.STATUSTEXT_LEN])]), loop.time())

    link = CanLink(config, on_health=on_health, on_report=on_report)
    await link.start()
    return link


def _start_zenoh(options: ZenohOptions, core: BridgeCore, emit: Emit,
                 loop: asyncio.AbstractEventLoop) -> tuple[ZenohLink, SetpointArbiter]:
    """The zenoh data plane: publishes the core's state, takes cmd/velocity through the arbiter."""
    from gcs_bridge.core.arbitration import SetpointArbiter
    from gcs_bridge.zenoh_link import Twist6, ZenohLink

    arbiter = SetpointArbiter(timeout_s=core.settings.setpoint_timeout_s)

    def on_twist(twist: Twist6, source: str, now: float) -> None:
        arbiter.timeout_s = core.settings.setpoint_timeout_s
        if arbiter.offer_zenoh(source, now).accepted:
            emit(core.accept_twist(twist, now), now)

    s = options.settings
    link = ZenohLink(options.vehicle_name, mode=s.mode, connect=s.connect, listen=s.listen,
                     multicast_scouting=s.multicast_scouting, on_twist=on_twist, loop=loop,
                     publish_every_n=1)
    link.start(core)
    return link, arbiter


def _signing(options: SigningOptions | None) -> SigningConfig | None:
    """The GCS link's signing configuration, with the replay state of the last run restored."""
    if options is None:
        return None
    import json

    from protocols.mavlink.codec import SigningConfig
    from protocols.mavlink.signing import SignatureChecker

    checker = SignatureChecker(options.key)
    if options.state_path is not None and options.state_path.exists():
        checker = SignatureChecker.from_state(options.key, json.loads(options.state_path.read_text()))
    return SigningConfig(checker, link_id=options.link_id)


def _save_signing_state(signing: SigningConfig, path: Path) -> None:
    import json

    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(signing.checker.state()))
    tmp.replace(path)
