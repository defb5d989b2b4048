"""The bridge's optional zenoh data plane: publishes state, setpoint, wrench, actuators and status of one
vehicle, takes velocity setpoints on ``gcs_bridge/<vehicle>/cmd/velocity`` and answers the queryable
``gcs_bridge/<vehicle>/config`` (key space and layouts: `protocols.zenoh_schema`, docs/zenoh.md).

Wiring into the asyncio shell (the service calls these; nothing here decides about control)::

    arbiter = SetpointArbiter(timeout_s=core.settings.setpoint_timeout_s)

    def on_twist(twist, source, now):                  # runs on the event loop (loop= given below)
        arbiter.timeout_s = core.settings.setpoint_timeout_s
        decision = arbiter.offer_zenoh(source, now)
        if not decision.accepted:
            return decision.reason                     # counted as rejected; the reason goes in Status
        emit(core.accept_twist(twist, now), now)
        return None

    link = ZenohLink(name, mode="client", connect=["tcp/127.0.0.1:7447"], on_twist=on_twist, loop=loop,
                     publish_every_n=max(1, round(control_rate_hz / 50)))    # publish at ~50 Hz
    link.start(core)                                   # raises ZenohLinkError (one sentence)
    # on_vehicle, per decoded event:
    link.observe_vehicle(event)
    emit(core.on_vehicle(event, now), now)             # the actuator datagram goes out first ...
    if isinstance(event, ev.Odometry):                 # ... then, once per control step, the snapshot
        link.publish(core, now, arbiter)               #     (decimated by publish_every_n)
    # on_gcs, per decoded event:
    out = core.on_gcs(event, now)
    emit(out, now)
    if out.setpoint_accepted:
        arbiter.mavlink_setpoint(now)
    # on exit:
    link.close()

Threads: zenoh runs callbacks on its own threads. With ``loop`` given, `on_twist` is scheduled on that
event loop (``call_soon_threadsafe``) and ``now`` is ``loop.time()`` at delivery, so the core is only
touched from the loop thread. The config queryable reads ``core.params``/``core.settings`` from a zenoh
thread: both are replaced whole, never mutated, so a reply is a consistent snapshot.

`publish` never blocks and never raises: publishers use CongestionControl.DROP (a slow or absent
router drops samples rather than stalling the control loop) and errors are counted in `stats`.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import zenoh

from gcs_bridge.core.arbitration import SequenceFilter, SetpointArbiter
from gcs_bridge.core.bridge import BridgeCore
from gcs_bridge.core.zenoh_payloads import Snapshotter, config_document
from gcs_bridge.transports.zenoh_session import ZenohSessionError, ZenohSettings, open_session
from protocols import zenoh_schema as zs
from protocols.mavlink import events as ev
from protocols.mavlink.enums import MavFrame

log = logging.getLogger("gcs_bridge.zenoh")

Twist6 = tuple[float | None, float | None, float | None, float | None, float | None, float | None]
#: (twist, source id, now) -> why it was refused, or None when it went to the controller
OnTwist = Callable[[Twist6, str, float], str | None]
PAYLOAD_ENCODING = zenoh.Encoding.APPLICATION_OCTET_STREAM.with_schema(f"gcs_bridge/{zs.SCHEMA_VERSION}")
LOG_INTERVAL_S = 5.0


class ZenohLinkError(Exception):
    """The zenoh link cannot be set up; the message is one sentence for the person at the keyboard."""


@dataclass
class ZenohLinkStats:
    publishes: int = 0               # snapshots published (after decimation)
    publish_errors: int = 0
    commands: int = 0                # cmd/velocity samples received
    commands_malformed: int = 0      # not a valid CmdVelocity (SchemaError) — dropped
    commands_stale: int = 0          # duplicate or out-of-order sequence — dropped
    commands_delivered: int = 0      # handed to on_twist
    commands_accepted: int = 0       # on_twist took it (returned no reason)
    commands_rejected: int = 0       # on_twist refused it (arbitration or the core), with a reason
    last_rejection: str = ""         # why the last refused, malformed or stale command was not used
    queries: int = 0
    callback_errors: int = 0         # on_twist raised (logged; the subscriber keeps running)


class ZenohLink:
    """One vehicle's zenoh session. ``publish_every_n``: publish every n-th `publish` call (decimation
    from the control rate). ``clock``: the time source for ``now`` when no ``loop`` is given."""

    def __init__(self, vehicle_name: str, mode: str = "peer", connect: Sequence[str] = (),
                 listen: Sequence[str] = (), multicast_scouting: bool = False, publish_every_n: int = 1,
                 on_twist: OnTwist | None = None, loop: asyncio.AbstractEventLoop | None = None,
                 clock: Callable[[], float] = time.monotonic, sequence_restart_s: float = 1.0,
                 reconnect_period_s: float = 0.5, settings: ZenohSettings | None = None) -> None:
        try:
            self.vehicle = zs.check_vehicle_name(vehicle_name)
            # ``settings`` (TLS, authentication) replaces mode/connect/listen/... when given
            self.settings = settings if settings is not None else ZenohSettings(
                mode, tuple(connect), tuple(listen), multicast_scouting, reconnect_period_s)
        except (zs.SchemaError, ZenohSessionError) as exc:
            raise ZenohLinkError(str(exc)) from None
        if not isinstance(publish_every_n, int) or publish_every_n < 1:
            raise ZenohLinkError(f"publish_every_n must be a positive integer, got {publish_every_n!r}")
        self.publish_every_n = publish_every_n
        self.on_twist = on_twist
        self.loop = loop
        self.clock = clock
        self.stats = ZenohLinkStats()
        self.sequence = SequenceFilter(restart_after_s=sequence_restart_s)
        self.keys = {topic: zs.bridge_key(self.vehicle, topic) for topic in zs.BRIDGE_TOPICS}
        self.cmd_key = zs.bridge_key(self.vehicle, zs.CMD_VELOCITY_TOPIC)
        self.config_key = zs.bridge_key(self.vehicle, zs.CONFIG_TOPIC)
        self.position_m_N: tuple[float, float, float] | None = None
        # frames the GCS links refused because of signing (the shell keeps this current): Status carries it
        self.signing_counters: tuple[int, int, int] = (0, 0, 0)
        # the DroneCAN output's counters (zenoh_schema.CAN_COUNTER_NAMES order; the shell keeps this current)
        self.can_counters: tuple[int, ...] = (0,) * len(zs.CAN_COUNTER_NAMES)
        self._session: zenoh.Session | None = None
        self._publishers: list[tuple[zenoh.Publisher, str]] = []
        self._declared: list[zenoh.Subscriber[None] | zenoh.Queryable[None]] = []
        self._core: BridgeCore | None = None
        self._snapshotter: Snapshotter | None = None
        self._calls = 0
        self._last_log_s: dict[str, float] = {}

    # ------------------------------------------------------------------ lifecycle
    def start(self, core: BridgeCore | None = None) -> None:
        """Open the session, declare publishers, the cmd/velocity subscriber and the config queryable.
        ``core``: answers config queries (also taken from the first `publish`)."""
        if self._session is not None:
            return
        try:
            session = open_session(self.settings)
        except ZenohSessionError as exc:
            raise ZenohLinkError(str(exc)) from None
        self._session = session
        if core is not None:
            self._attach(core)
        try:
            self._publishers = [
                (session.declare_publisher(self.keys[topic], encoding=PAYLOAD_ENCODING,
                                           congestion_control=zenoh.CongestionControl.DROP,
                                           priority=zenoh.Priority.DATA), topic)
                for topic in zs.BRIDGE_TOPICS]
            self._declared.append(session.declare_subscriber(self.cmd_key, self._on_cmd_sample))
            self._declared.append(session.declare_queryable(self.config_key, self._on_config_query))
        except zenoh.ZError as exc:
            self.close()
            raise ZenohLinkError(f"cannot declare the zenoh keys of {self.vehicle}: {exc}") from None

    def close(self) -> None:
        """Undeclare everything and close the session (idempotent)."""
        session, self._session = self._session, None
        if session is None:
            return
        for entity in (*(p for p, _ in self._publishers), *self._declared):
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()  # type: ignore[no-untyped-call]  # zenoh's stubs leave undeclare untyped
        self._publishers, self._declared = [], []
        with contextlib.suppress(zenoh.ZError):
            session.close()  # type: ignore[no-untyped-call]  # zenoh's stubs leave Session.close untyped

    @property
    def session(self) -> zenoh.Session | None:
        return self._session

    def routers(self) -> int:
        """How many routers the session is connected to (0 when closed)."""
        if self._session is None:
            return 0
        try:
            return len(self._session.info.routers_zid())
        except zenoh.ZError:
            return 0

    @property
    def next_seq(self) -> int:
        """The sequence number the next publish will carry (one per snapshot, on all five keys)."""
        return self._snapshotter.seq if self._snapshotter is not None else 0

    def _attach(self, core: BridgeCore) -> None:
        self._core = core
        self._snapshotter = Snapshotter(core.params)

    # ------------------------------------------------------------------ publishing
    def observe_vehicle(self, event: ev.MavlinkEvent) -> None:
        """Keep the vehicle's latest NED position for the state's η (the core keeps only velocity and
        attitude). Give it every decoded vehicle event; it looks at ODOMETRY and LOCAL_POSITION_NED."""
        if isinstance(event, ev.Odometry) and event.frame_id != MavFrame.LOCAL_NED:
            return
        if isinstance(event, ev.Odometry | ev.LocalPositionNed) and all(map(math.isfinite, event.position_m)):
            x, y, z = event.position_m
            self.position_m_N = (x, y, z)

    def publish(self, core: BridgeCore, now: float, arbiter: SetpointArbiter | None = None) -> bool:
        """Publish a snapshot of ``core`` on the five keys, on every ``publish_every_n``-th call.
        Returns whether it published. Never blocks, never raises (errors are counted)."""
        self._calls += 1
        if (self._calls - 1) % self.publish_every_n or self._session is None:
            return False
        if self._core is not core or self._snapshotter is None:
            self._attach(core)
        snapshotter = self._snapshotter
        assert snapshotter is not None
        try:
            payloads = snapshotter.encoded(core.view(), now, arbiter, self.position_m_N, self.signing_counters,
                                           self.can_counters, self.command_counters, self.stats.last_rejection)
            # one zenoh timestamp (wall clock, HLC) per snapshot: a subscriber measures latency against it
            # (the payloads carry only the vehicle's clock)
            stamp = self._session.new_timestamp()
            for (publisher, _), payload in zip(self._publishers, payloads, strict=True):
                publisher.put(payload, timestamp=stamp)
        except Exception as exc:   # noqa: BLE001 - the control loop must never see a zenoh error
            self.stats.publish_errors += 1
            self._log("publish", f"zenoh publish failed: {exc}")
            return False
        self.stats.publishes += 1
        return True

    # ------------------------------------------------------------------ input
    def _on_cmd_sample(self, sample: zenoh.Sample) -> None:
        """zenoh thread: decode, order per source, hand over (to the loop when given)."""
        self.stats.commands += 1
        if sample.kind != zenoh.SampleKind.PUT:
            return
        try:
            cmd = zs.decode(sample.payload.to_bytes(), zs.CmdVelocity)
            assert isinstance(cmd, zs.CmdVelocity)   # decode checked it
        except zs.SchemaError as exc:
            self.stats.commands_malformed += 1
            self.stats.last_rejection = f"malformed: {exc}"
            self._log("cmd", f"dropped a malformed zenoh velocity command on {self.cmd_key}: {exc}")
            return
        if self.loop is not None:
            with contextlib.suppress(RuntimeError):   # the loop is closed: we are shutting down
                self.loop.call_soon_threadsafe(self._deliver, cmd, None)
        else:
            self._deliver(cmd, self.clock())

    def _deliver(self, cmd: zs.CmdVelocity, now: float | None) -> None:
        if now is None:
            now = self.loop.time() if self.loop is not None else self.clock()
        if not self.sequence.accept(cmd.source_id, cmd.seq, now):
            self.stats.commands_stale += 1
            self.stats.last_rejection = f"duplicate or out-of-order seq {cmd.seq} from {cmd.source_id!r}"
            return
        self.stats.commands_delivered += 1
        if self.on_twist is None:
            self.stats.commands_accepted += 1
            return
        try:
            reason = self.on_twist(cmd.twist, cmd.source_id, now)
        except Exception as exc:   # noqa: BLE001 - a bug in the callback must not kill the subscriber
            self.stats.callback_errors += 1
            self.stats.commands_rejected += 1
            self.stats.last_rejection = "internal error in the bridge"
            self._log("callback", f"on_twist raised {type(exc).__name__}: {exc}")
            return
        if reason:
            self.stats.commands_rejected += 1
            self.stats.last_rejection = reason
        else:
            self.stats.commands_accepted += 1

    @property
    def command_counters(self) -> tuple[int, int, int, int]:
        """zenoh_schema.ZENOH_COMMAND_COUNTER_NAMES order: accepted, rejected, malformed, stale."""
        st = self.stats
        return st.commands_accepted, st.commands_rejected, st.commands_malformed, st.commands_stale

    def _on_config_query(self, query: zenoh.Query) -> None:
        self.stats.queries += 1
        core = self._core
        try:
            if core is None:
                query.reply_err(b"the bridge has no vehicle attached yet")
                return
            query.reply(self.config_key, zs.encode_config(config_document(core, self.vehicle)),
                        encoding=zenoh.Encoding.APPLICATION_JSON)
        except (zenoh.ZError, zs.SchemaError) as exc:
            self._log("query", f"config query not answered: {exc}")

    def _log(self, key: str, message: str) -> None:
        now = time.monotonic()
        if now - self._last_log_s.get(key, -math.inf) >= LOG_INTERVAL_S:
            self._last_log_s[key] = now
            log.warning(message)


__all__ = ["OnTwist", "Twist6", "ZenohLink", "ZenohLinkError", "ZenohLinkStats"]
