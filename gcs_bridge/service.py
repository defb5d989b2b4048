"""`gcs-bridge run`: the asyncio shell around `BridgeCore` — UDP links in, events through the core,
datagrams out. Nothing here decides anything; it moves bytes and keeps time.
"""

from __future__ import annotations

import asyncio
import dataclasses
import functools
import json
import math
import os
import signal
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np
from numpy.typing import NDArray

from gcs_bridge.core import ActuatorCommand, BridgeConfig, BridgeCore, Outputs
from gcs_bridge.core import vehicle_state as vs
from gcs_bridge.core.publish_schedule import PublishSchedule
from gcs_bridge.model import VehicleParams
from gcs_bridge.transports.udp import LinkSpec, UdpLink
from protocols.mavlink import events as ev
from protocols.mavlink.codec import MavlinkCodec, MavlinkStats
from protocols.mavlink.enums import HIL_CHANNELS, MavSeverity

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
    state_path: Path | None = None         # where the replay timestamps survive a restart or a crash
    link_id: int = 0
    state: Mapping[str, Any] | None = None  # what state_path held at start (`SignatureChecker.state`)


#: at most one "command ignored" STATUSTEXT per link and this period: an operator learns why, a flood
#: of bad frames does not become a flood of replies
REJECTION_NOTICE_PERIOD_S = 2.0
#: a zenoh twist the arbiter let through but the core refused (the core says which in a STATUSTEXT)
REFUSED_BY_CORE = "refused by the bridge: vehicle in hold or unflyable twist"
UNSIGNED_NOTICE = "unsigned command ignored: signing required"
BAD_SIGNATURE_NOTICE = "signed command ignored: wrong signing key"


@dataclass
class LinkSigningCounters:
    """Frames one GCS link refused because of signing (also in its SYS_STATUS errors_count1..3)."""

    unsigned: int = 0
    bad_signature: int = 0
    replayed: int = 0
    notice_sent_s: float = -math.inf

    def summary(self) -> str:
        return f"{self.unsigned} unsigned, {self.bad_signature} bad signature, {self.replayed} replayed refused"


#: a tick that left its own deadline in the past (a clock reading that rounds onto a strict deadline) is
#: retried this much later rather than at once, so that no deadline can spin the loop
RETICK_GUARD_S = 1e-4
@dataclass(frozen=True)
class ServiceConfig:
    gcs_links: tuple[LinkSpec, ...]
    vehicle_link: LinkSpec
    bridge: BridgeConfig = field(default_factory=BridgeConfig)
    duration_s: float | None = None        # stop after this long (demos, tests); None = until a signal
    log_path: Path | None = None           # CSV of every control step
    zenoh: ZenohOptions | None = None      # the optional zenoh data plane
    signing: SigningOptions | None = None  # MAVLink 2 signing on the GCS link(s)
    can: CanLinkConfig | None = None       # --output dronecan: actuator commands go to the CAN bus


class _StepLog:
    """CSV of the control: bridge time, telemetry time, ν, ν_d, τ allocated, actuator commands, then what
    identification reads (docs/identification.md): τ delivered by the channels sent, attitude."""

    def __init__(self, path: Path, core: BridgeCore, params: VehicleParams) -> None:
        import csv

        from gcs_bridge.identification.flight_log import DeliveredWrench, identification_columns

        self._file: TextIO = open(path, "w", newline="", buffering=1)  # noqa: SIM115 - line-buffered: readable live
        self._writer = csv.writer(self._file)
        d = core.dofs
        self._zero_tau = [0.0] * len(d)
        self._delivered = DeliveredWrench(params)
        self._writer.writerow(["t_s", "time_usec", "armed", *[f"nu_{x}" for x in d], *[f"nu_d_{x}" for x in d],
                               *[f"tau_{x}" for x in d], *[f"cmd_{i}" for i in range(HIL_CHANNELS)],
                               *identification_columns(d)])

    def write(self, now: float, core: BridgeCore, command: ActuatorCommand) -> None:
        view = core.view()
        tel = view.telemetry
        if tel is None:
            return
        tau = view.tau_achieved if view.tau_achieved is not None else self._zero_tau
        from gcs_bridge.identification.flight_log import quaternion_from_rotation

        delivered = self._delivered.of(command.channels, command.armed, view.healthy)
        q = quaternion_from_rotation(tel.R_NB)
        euler = (math.atan2(tel.R_NB[2, 1], tel.R_NB[2, 2]), math.asin(max(-1.0, min(1.0, -tel.R_NB[2, 0]))),
                 math.atan2(tel.R_NB[1, 0], tel.R_NB[0, 0]))
        self._writer.writerow([f"{now:.6f}", command.time_usec, int(view.armed),
                               *(f"{v:.6g}" for v in tel.nu), *(f"{v:.6g}" for v in view.nu_d),
                               *(f"{v:.6g}" for v in tau), *(f"{c:.5f}" for c in command.channels),
                               *(f"{v:.7g}" for v in delivered), *(f"{v:.9f}" for v in q),
                               *(f"{v:.7f}" for v in euler)])

    def close(self) -> None:
        self._file.close()


async def run_service(params: VehicleParams, config: ServiceConfig, *, ready: asyncio.Event | None = None) -> int:
    """Run the bridge until SIGINT/SIGTERM or ``duration_s``; zero thrust is sent before returning."""
    loop = asyncio.get_running_loop()
    core = BridgeCore(params, config.bridge)
    bridge_cfg = config.bridge
    persona = core.personality
    if vs.Mode.OFFBOARD not in persona.modes:
        print(f"gcs-bridge: personality {persona.name} ({persona.family}): no setpoint mode for a {params.kind}; "
              "setpoint streams (MAVLink and zenoh) are ignored (use --personality px4 for OFFBOARD)", file=sys.stderr)
    signing = _signing(config.signing)
    state_path = config.signing.state_path if config.signing is not None else None
    gcs_codec = MavlinkCodec(bridge_cfg.system_id, bridge_cfg.component_id, signing=signing)
    vehicle_codec = MavlinkCodec(bridge_cfg.system_id, bridge_cfg.component_id)
    log = _StepLog(config.log_path, core, params) if config.log_path else None
    gcs_links: list[UdpLink] = []
    vehicle_links: list[UdpLink] = []
    can_link: CanLink | None = None

    zenoh_link: ZenohLink | None = None
    arbiter: SetpointArbiter | None = None
    # deadline scheduling: the rate is publish_rate_hz, not lower by the telemetry's phase (issue 13)
    zenoh_schedule = PublishSchedule(1.0 / config.zenoh.publish_rate_hz) if config.zenoh is not None else None

    signing_counters = [LinkSigningCounters() for _ in config.gcs_links]

    def encode_for_gcs(event: ev.MavlinkEvent) -> bytes:
        return gcs_codec.encode(event, time.time()) if signing is not None else gcs_codec.encode(event)

    # the frames for each GCS link that one callback produced, sent when the callback ends (one datagram
    # each: MAVProxy, signed, loses frames that share a datagram): the actuator datagram does not wait for them
    gcs_pending: list[list[bytes]] = [[] for _ in config.gcs_links]

    def emit(out: Outputs, now: float) -> None:
        for event in out.to_vehicle:
            data = vehicle_codec.encode(event)
            for link in vehicle_links:
                link.send(data)
        if can_link is not None or log is not None:
            for command in out.actuator_commands:
                if can_link is not None:
                    can_link.send_commands(command.channels.tolist(), command.armed, now)
                if log is not None:
                    log.write(now, core, command)
        for event in out.to_gcs:
            if isinstance(event, ev.SysStatus) and signing is not None:
                # each link's own refusals, in the autopilot-specific error counters
                for pending, counters in zip(gcs_pending, signing_counters, strict=True):
                    pending.append(encode_for_gcs(dataclasses.replace(event, errors_count=(
                        counters.unsigned, counters.bad_signature, counters.replayed, event.errors_count[3]))))
                continue
            data = encode_for_gcs(event)
            for pending in gcs_pending:
                pending.append(data)

    def flush_gcs() -> None:
        for link, pending in zip(gcs_links, gcs_pending, strict=True):
            if pending:
                for frame in pending:
                    link.send(frame)
                pending.clear()

    # the core's timers run when they are due (`BridgeCore.next_tick_s`), not on a fixed tick
    stop = asyncio.Event()
    tick_handle: asyncio.TimerHandle | None = None
    tick_at = math.inf

    def schedule_tick(due: float) -> None:
        nonlocal tick_handle, tick_at
        if due < tick_at and not stop.is_set():      # no timers once the shutdown has begun
            if tick_handle is not None:
                tick_handle.cancel()
            tick_at, tick_handle = due, loop.call_at(due, on_tick)

    def on_tick() -> None:
        nonlocal tick_handle, tick_at
        tick_handle, tick_at = None, math.inf
        now = loop.time()
        emit(core.tick(now), now)
        flush_gcs()
        save_signing_if_due()
        due = core.next_tick_s()
        schedule_tick(due if due > now else now + RETICK_GUARD_S)

    def after_event() -> None:
        """What every callback that fed the core ends with."""
        flush_gcs()
        schedule_tick(core.next_tick_s())

    def save_signing_if_due() -> None:
        if signing is not None and state_path is not None and signing.checker.save_due():
            _save_signing_state(signing, state_path)

    def on_gcs(index: int, data: bytes) -> None:
        now = loop.time()
        link, before = gcs_links[index], gcs_codec.stats
        events = gcs_codec.feed(data, now)
        after = gcs_codec.stats
        if link.source is not None and (after.signature_ok > before.signature_ok if signing is not None
                                        else after.frames_ok > before.frames_ok):
            link.learn_peer(link.source)     # only a sender that authenticated gets the telemetry
        if signing is not None:
            _count_refusals(link, signing_counters[index], before, after, now)
        for event in events:
            out = core.on_gcs(event, now)
            emit(out, now)
            if arbiter is not None and out.setpoint_accepted:
                arbiter.mavlink_setpoint(now)   # a live MAVLink stream has priority over zenoh
        after_event()
        if signing is not None and signing.checker.new_streams_unsaved:
            save_signing_if_due()            # a new stream is on disk before anything else can happen

    def _count_refusals(link: UdpLink, counters: LinkSigningCounters, before: MavlinkStats,
                        after: MavlinkStats, now: float) -> None:
        unsigned = after.unsigned_rejected - before.unsigned_rejected
        bad = after.bad_signature - before.bad_signature
        counters.unsigned += unsigned
        counters.bad_signature += bad
        counters.replayed += after.replayed - before.replayed
        notice = UNSIGNED_NOTICE if unsigned else BAD_SIGNATURE_NOTICE if bad else None
        if notice is None or link.source is None or now - counters.notice_sent_s < REJECTION_NOTICE_PERIOD_S:
            return
        counters.notice_sent_s = now
        print(f"gcs-bridge: {link.spec} from {link.source[0]}:{link.source[1]}: {notice}", file=sys.stderr)
        link.send_to(encode_for_gcs(ev.StatusText(severity=MavSeverity.WARNING, text=notice)), link.source)

    superseded = [0]   # ODOMETRY not answered because a newer one had arrived with it

    def on_vehicle(data: bytes) -> None:
        """The datagram and any queued behind it; only the newest ODOMETRY is controlled on. A bridge
        slower than the telemetry would otherwise answer each sample a full receive buffer late
        (~170 datagrams: 0.3 s at 500 Hz), which no feedback gain survives (docs/tuning.md)."""
        now = loop.time()
        waiting = vehicle_links[0].read_waiting()
        events = vehicle_codec.feed(data, now)
        for queued in waiting:
            events += vehicle_codec.feed(queued, now)
        if len(events) == 1:                             # the datagram of one sample: the usual case
            feed_vehicle(events[0], now)
        else:
            newest = max((i for i, e in enumerate(events) if isinstance(e, ev.Odometry)), default=-1)
            for i, event in enumerate(events):
                if isinstance(event, ev.Odometry) and i != newest:
                    superseded[0] += 1
                    continue
                feed_vehicle(event, now)
        after_event()                                    # ... then what goes to the GCS

    def feed_vehicle(event: ev.MavlinkEvent, now: float) -> None:
        if zenoh_link is not None:
            zenoh_link.observe_vehicle(event)
        emit(core.on_vehicle(event, now), now)   # the actuator datagram goes out first ...
        if (zenoh_link is not None and zenoh_schedule is not None and isinstance(event, ev.Odometry)
                and zenoh_schedule.due(now)):
            zenoh_link.signing_counters = (sum(c.unsigned for c in signing_counters),
                                           sum(c.bad_signature for c in signing_counters),
                                           sum(c.replayed for c in signing_counters))
            if can_link is not None:
                zenoh_link.can_counters = can_link.zenoh_counters()
            zenoh_link.publish(core, now, arbiter)   # ... then the zenoh snapshot, at publish_rate_hz

    def emit_elsewhere(out: Outputs, now: float) -> None:
        """`emit` for the CAN and zenoh callbacks, which feed the core outside a datagram callback."""
        emit(out, now)
        after_event()

    for index, spec in enumerate(config.gcs_links):
        gcs_links.append(await UdpLink.open(spec, functools.partial(on_gcs, index), learn_peers=False))
    vehicle_links.append(await UdpLink.open(config.vehicle_link, on_vehicle))
    if config.can is not None:
        can_link = await _start_can(config.can, core, emit_elsewhere, loop)
    if config.zenoh is not None:
        zenoh_link, arbiter = _start_zenoh(config.zenoh, core, emit_elsewhere, loop)

    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    if config.duration_s is not None:
        loop.call_later(config.duration_s, stop.set)
    if ready is not None:
        ready.set()
    try:
        on_tick()
        await stop.wait()
    finally:
        if tick_handle is not None:
            tick_handle.cancel()
        now = loop.time()
        emit(core.shutdown(now), now)
        flush_gcs()
        if can_link is not None:
            await can_link.close()  # sends the zero command first
            print(f"gcs-bridge: {can_link.stats.summary()}", file=sys.stderr)
        await asyncio.sleep(0.05)   # let the zero command leave before the sockets close
        for link in (*gcs_links, *vehicle_links):
            link.close()
        if zenoh_link is not None:
            zenoh_link.close()
        if signing is not None and state_path is not None:
            _save_signing_state(signing, state_path)
        if log is not None:
            log.close()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
    print(f"gcs-bridge: stopped; {core.counters}; {superseded[0]} telemetry samples superseded by a newer one "
          "before they were answered", file=sys.stderr)
    if signing is not None:
        for spec, counters in zip(config.gcs_links, signing_counters, strict=True):
            print(f"gcs-bridge: signing on {spec}: {counters.summary()}", file=sys.stderr)
    return 0


async def _start_can(config: CanLinkConfig, core: BridgeCore, emit: Emit,
                     loop: asyncio.AbstractEventLoop) -> CanLink:
    """The DroneCAN output: ESC health re-allocates the core; CAN events become STATUSTEXT."""
    from gcs_bridge.can_link import CanLink
    from gcs_bridge.transports.can_bus import route_python_can_logging

    route_python_can_logging("gcs-bridge")   # python-can's warnings: prefixed and rate-limited, not raw on stderr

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

    def on_twist(twist: Twist6, source: str, now: float) -> str | None:
        """Why the twist was refused (it shows in the zenoh Status), or None when the core took it."""
        arbiter.timeout_s = core.settings.setpoint_timeout_s
        decision = arbiter.offer_zenoh(source, now)
        if not decision.accepted:
            return decision.reason
        out = core.accept_twist(twist, now)
        emit(out, now)
        return None if out.setpoint_accepted else REFUSED_BY_CORE

    link = ZenohLink(options.vehicle_name, settings=options.settings, on_twist=on_twist, loop=loop,
                     publish_every_n=1)
    link.start(core)
    return link, arbiter


def _signing(options: SigningOptions | None) -> SigningConfig | None:
    """The GCS link's signing configuration, with the replay state of the last run restored and the
    local timestamp the larger of the system clock and the stored one (the signing guide's rule)."""
    if options is None:
        return None
    from protocols.mavlink.codec import SigningConfig
    from protocols.mavlink.signing import SignatureChecker, timestamp_from_unix

    checker = (SignatureChecker.from_state(options.key, options.state) if options.state is not None
               else SignatureChecker(options.key))
    checker.advance_clock(timestamp_from_unix(time.time()))
    return SigningConfig(checker, link_id=options.link_id)


def _save_signing_state(signing: SigningConfig, path: Path) -> None:
    """Write the replay state atomically (a crash leaves the old file or the new one, never half)."""
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "w") as f:
            json.dump(signing.checker.state(), f)
            f.flush()
            os.fsync(f.fileno())
        tmp.replace(path)
    except OSError as exc:
        print(f"gcs-bridge: cannot save the signing state to {path} ({exc.strerror}); retrying",
              file=sys.stderr)
    signing.checker.mark_saved()   # also after a failure: retry at the next period, not every tick
