"""Protocol-level tests in memory: a GCS, the bridge and the simulated vehicle joined without sockets.

`SystemPair` wires, on one explicit simulated clock::

    MemoryGcs (codec, GCS ids) ⇄ MemoryLink ⇄ codec ⇄ BridgeCore ⇄ codec ⇄ MemoryLink ⇄ codec ⇄ SimulatedVehicle

Every message is really encoded to MAVLink 2 bytes and decoded again by `MavlinkCodec` on both links
(the GCS link optionally signed; the simulator's telemetry packed by its `TelemetryEncoder`, the same
bytes), exactly as `gcs_bridge.service` and `sim_vehicle.node` do it over UDP,
but passed in memory (the idea of h11's ``ConnectionPair``). There are no sockets, threads or sleeps:
time moves only when the test moves it (`SystemPair.run`, `step`, `run_until`), so a run is
deterministic and much faster than real time.

The clock drives three periodic activities, handled in time order:

* the simulator step, every ``SimConfig.dt_s``: the step's telemetry goes out as one datagram (as the
  node packs it), the bridge answers each ODOMETRY with its actuator command, and the simulator
  integrates the step under the command in force;
* the bridge's ``tick`` when the core says something is due (`BridgeCore.next_tick_s`, asked after
  every datagram the bridge takes and every tick, as `gcs_bridge.service` does, and never ticked before
  it; a tick that leaves its own deadline in the past is retried ``RETICK_GUARD_S`` later), or every
  ``tick_period_s`` when one is given (the fixed tick the service had before its timers ran on demand):
  heartbeat, status, failsafes and the command floor;
* an optional test callback (``every``), e.g. a GCS streaming setpoints at 20 Hz.

With the default perfect links every step's ODOMETRY is answered before the simulator integrates it,
as in ``sim-vehicle --lockstep``; with a delay or losses on the vehicle link the simulator uses the last
command it has (and its actuator timeout), as in real time. `SystemPair.unanswered_steps` counts the
steps whose ODOMETRY was not answered in time.

Example (a pytest test; the ``system_pair`` fixture builds a BlueROV2 Heavy pair)::

    def test_forward(system_pair):
        pair = system_pair
        pair.gcs.arm_when_ready()
        pair.run(5.0, every=lambda p: p.gcs.velocity(0.3, 0.0, 0.0))
        assert abs(pair.truth_twist()[0] - 0.3) < 0.01

This module may import the packages; nothing in `gcs_bridge`, `sim_vehicle` or `protocols` imports it.
It needs pytest only for its fixtures (the ``dev`` extra).
"""

from __future__ import annotations

import heapq
import math
import random
from collections.abc import Callable
from dataclasses import dataclass, replace
from os import PathLike
from pathlib import Path
from typing import TypeVar

import numpy as np
import pytest
from numpy.typing import ArrayLike, NDArray

from gcs_bridge.core import BridgeConfig, BridgeCore, BridgeView, Outputs
from gcs_bridge.model import VehicleParams, load_vehicle
from gcs_bridge.model.plant import NU
from gcs_bridge.service import RETICK_GUARD_S
from protocols.mavlink import events as ev
from protocols.mavlink.codec import MavlinkCodec, SigningConfig
from protocols.mavlink.enums import MavCmd, MavComponent, MavFrame, MavModeFlag, MavParamType
from protocols.mavlink.signing import SignatureChecker
from sim_vehicle.config import SimConfig
from sim_vehicle.simulator import SimulatedVehicle, StepRecord
from sim_vehicle.telemetry_frames import TelemetryEncoder

Array = NDArray[np.float64]
E = TypeVar("E", bound=ev.MavlinkEvent)

#: the vehicle files shipped with the repository (``SystemPair("bluerov2_heavy")`` looks here)
VEHICLES_DIR = Path(__file__).resolve().parent.parent / "configs" / "vehicles"
#: the fixed tick period the service used before its timers ran on demand (``tick_period_s``)
SERVICE_TICK_PERIOD_S = 0.005
#: Unix time of the pair's clock zero: signing timestamps are ``UNIX_EPOCH_S + now`` (never the wall clock)
UNIX_EPOCH_S = 1_800_000_000.0
VELOCITY_ONLY = 1479                # type_mask: velocities and yaw rate used, everything else ignored
ARMED_FLAG = MavModeFlag.SAFETY_ARMED

__all__ = [
    "SERVICE_TICK_PERIOD_S",
    "UNIX_EPOCH_S",
    "VEHICLES_DIR",
    "LinkImpairment",
    "MemoryGcs",
    "MemoryLink",
    "SystemPair",
    "armed_offboard_core",
    "system_pair",
    "system_pair_factory",
    "vehicle_params",
]


def vehicle_params(vehicle: VehicleParams | str | PathLike[str]) -> VehicleParams:
    """A vehicle: given as parameters, a vehicle-file path, or the name of a shipped one (``"as500"``)."""
    if isinstance(vehicle, VehicleParams):
        return vehicle
    path = Path(vehicle)
    if path.suffix != ".toml" and len(path.parts) == 1:
        path = VEHICLES_DIR / f"{path.name}.toml"
    return load_vehicle(path)


def armed_offboard_core(vehicle: VehicleParams | str | PathLike[str], telemetry: ev.Odometry,
                        now: float = 0.0) -> BridgeCore:
    """A bare `BridgeCore` (no pair) that has ``telemetry``, a live zero setpoint stream, OFFBOARD and ARM, as
    a GCS would leave it: for tests of what reads or feeds a running core (zenoh, arbitration, payloads)."""
    core = BridgeCore(vehicle_params(vehicle))
    core.on_vehicle(telemetry, now)
    core.accept_twist((0.0,) * 6, now)
    for command, params in ((MavCmd.DO_SET_MODE, (1.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
                            (MavCmd.COMPONENT_ARM_DISARM, (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))):
        core.on_gcs(ev.CommandLong(command=command, params=params, target_system=core.config.system_id,
                                   target_component=core.config.component_id), now)
    if not core.armed:
        raise AssertionError(f"the core did not arm: {core.view().state}")
    return core


@dataclass(frozen=True, slots=True)
class LinkImpairment:
    """What one direction of an in-memory link does to datagrams (as ``tools/udp_impair.py`` does to
    UDP): a fixed ``delay_s`` plus a uniform random ``jitter_s`` (datagrams overtake each other when the
    jitter exceeds their spacing), a ``loss`` probability and a ``duplicate`` probability (the copy gets
    its own jitter). Drawn from the link's own generator seeded with ``seed``: a run is reproducible."""

    delay_s: float = 0.0
    loss: float = 0.0
    seed: int = 0
    jitter_s: float = 0.0
    duplicate: float = 0.0

    def __post_init__(self) -> None:
        for name in ("delay_s", "jitter_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be >= 0, got {value}")
        for name in ("loss", "duplicate"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")


class MemoryLink:
    """One direction of a datagram link in memory. `send` queues a datagram for ``now + delay_s``
    (unless it is lost, the link is ``down``, or `drop_next` asked for it); `due` hands out the
    datagrams whose time has come, in the order they were sent."""

    def __init__(self, name: str, impairment: LinkImpairment | None = None) -> None:
        imp = impairment or LinkImpairment()
        self.name = name
        self.delay_s = imp.delay_s
        self.jitter_s = imp.jitter_s
        self.loss = imp.loss
        self.duplicate = imp.duplicate
        self.duplicated = 0
        self.down = False                  #: drop everything while True (a cut cable)
        self.capture: list[bytes] | None = None   #: set to a list to keep a copy of every datagram sent
        self.sent = 0
        self.dropped = 0
        self.delivered = 0
        self._drop_next = 0
        self._rng = random.Random(imp.seed)
        self._queue: list[tuple[float, int, bytes]] = []
        self._order = 0                    # ties at one arrival time keep the sending order

    def drop_next(self, count: int = 1) -> None:
        """Lose the next ``count`` datagrams sent on this link."""
        self._drop_next += count

    def send(self, data: bytes, now: float) -> None:
        self.sent += 1
        if self.capture is not None:
            self.capture.append(data)
        if self.down or self._drop_next > 0 or (self.loss > 0 and self._rng.random() < self.loss):
            self._drop_next = max(0, self._drop_next - 1)
            self.dropped += 1
            return
        copies = 2 if self.duplicate > 0 and self._rng.random() < self.duplicate else 1
        self.duplicated += copies - 1
        for _ in range(copies):
            jitter = self._rng.uniform(0.0, self.jitter_s) if self.jitter_s > 0 else 0.0
            self._order += 1
            heapq.heappush(self._queue, (now + self.delay_s + jitter, self._order, data))

    def next_time(self) -> float:
        """When the next queued datagram arrives (inf if none)."""
        return self._queue[0][0] if self._queue else math.inf

    def ready(self, now: float) -> bool:
        """Whether a datagram is due by ``now`` (what `due` would hand out, without building the list)."""
        queue = self._queue
        return bool(queue) and queue[0][0] <= now

    def due(self, now: float) -> list[bytes]:
        out: list[bytes] = []
        while self._queue and self._queue[0][0] <= now:
            out.append(heapq.heappop(self._queue)[2])
        self.delivered += len(out)
        return out

    @property
    def in_flight(self) -> int:
        return len(self._queue)


class MemoryGcs:
    """The GCS end of a `SystemPair`: a `MavlinkCodec` with GCS ids (255/190 by default) that sends
    events to the bridge and keeps what the bridge sends back, stamped with the pair's clock."""

    def __init__(self, pair: SystemPair, codec: MavlinkCodec, signed: bool) -> None:
        self._pair = pair
        self.codec = codec
        self.signed = signed
        self.target_system = pair.core.config.system_id
        self.target_component = pair.core.config.component_id
        self.events: list[tuple[float, ev.MavlinkEvent]] = []   #: (pair time, event), in arrival order

    # --- sending ----------------------------------------------------------------------------------

    def encode(self, event: ev.MavlinkEvent) -> bytes:
        """The frame `send` would send now (signed with the pair clock's timestamp when signing is on);
        useful to capture a frame and replay it later with `send_raw`."""
        if self.signed:
            return self.codec.encode(event, UNIX_EPOCH_S + self._pair.now)
        return self.codec.encode(event)

    def send(self, event: ev.MavlinkEvent) -> None:
        """Encode ``event`` and send it to the bridge now."""
        self.send_raw(self.encode(event))

    def send_raw(self, data: bytes) -> None:
        """Send bytes as one datagram to the bridge now (captures, forgeries, fuzz)."""
        self._pair.gcs_to_bridge.send(data, self._pair.now)
        self._pair.deliver()

    def command(self, command: int, *params: float) -> None:
        """COMMAND_LONG to the bridge (missing params are 0)."""
        if len(params) > 7:
            raise ValueError(f"COMMAND_LONG has 7 parameters, got {len(params)}")
        p = [*params, *(0.0,) * (7 - len(params))]
        self.send(ev.CommandLong(command=command, params=(p[0], p[1], p[2], p[3], p[4], p[5], p[6]),
                                 target_system=self.target_system, target_component=self.target_component))

    def heartbeat(self) -> None:
        self.send(ev.Heartbeat(type=6, autopilot=8, base_mode=0, custom_mode=0, system_status=4))

    def arm(self) -> None:
        self.command(MavCmd.COMPONENT_ARM_DISARM, 1.0)

    def disarm(self) -> None:
        self.command(MavCmd.COMPONENT_ARM_DISARM, 0.0)

    def set_offboard(self) -> None:
        self.command(MavCmd.DO_SET_MODE, 1.0, 6.0)

    def arm_when_ready(self, timeout_s: float = 2.0) -> None:
        """Heartbeat, a zero velocity setpoint (the stream PX4 wants before OFFBOARD, as MAVSDK sends it
        before ``offboard.start()``), OFFBOARD and ARM, repeated every 0.1 s of pair time until the bridge
        acknowledges the arm (it refuses until vehicle telemetry flows). Raises AssertionError after
        ``timeout_s``."""
        since = self._pair.now
        end = since + timeout_s
        while True:
            self.heartbeat()
            self.velocity(0.0, 0.0, 0.0)
            self.set_offboard()
            self.arm()
            if (MavCmd.COMPONENT_ARM_DISARM, 0) in self.acks(since):   # acks may come late on a slow link
                return
            if self._pair.now >= end:
                raise AssertionError(f"the bridge did not accept arming within {timeout_s} s: {self.texts()}")
            self._pair.run(0.1)
            if (MavCmd.COMPONENT_ARM_DISARM, 0) in self.acks(since):
                return

    def velocity(self, u: float, v: float, w: float, yaw_rate: float = 0.0, *, frame: int = MavFrame.BODY_FRD,
                 type_mask: int = VELOCITY_ONLY) -> None:
        """SET_POSITION_TARGET_LOCAL_NED with velocities and yaw rate (body FRD, only those used by default)."""
        self.send(ev.SetPositionTargetLocalNed(time_boot_ms=int(self._pair.now * 1000) % 2**32,
                                               coordinate_frame=frame, type_mask=type_mask, velocity_m_s=(u, v, w),
                                               yaw_rate_rad_s=yaw_rate, target_system=self.target_system,
                                               target_component=self.target_component))

    def manual(self, x: int = 0, y: int = 0, z: int = 0, r: int = 0) -> None:
        """MANUAL_CONTROL (spec range ±1000)."""
        self.send(ev.ManualControl(target=self.target_system, x=x, y=y, z=z, r=r))

    def param_set(self, name: str, value: float) -> None:
        self.send(ev.ParamSet(param_id=name, value=value, param_type=MavParamType.REAL32,
                              target_system=self.target_system, target_component=self.target_component))

    def request_params(self) -> list[ev.ParamValue]:
        """PARAM_REQUEST_LIST; returns the PARAM_VALUEs it was answered with."""
        seen = len(self.events)
        self.send(ev.ParamRequestList(target_system=self.target_system, target_component=self.target_component))
        return [e for _, e in self.events[seen:] if isinstance(e, ev.ParamValue)]

    def param(self, name: str) -> float:
        """The value in force of one parameter (PARAM_REQUEST_READ by name)."""
        seen = len(self.events)
        self.send(ev.ParamRequestRead(param_id=name, param_index=-1, target_system=self.target_system,
                                      target_component=self.target_component))
        values = [e for _, e in self.events[seen:] if isinstance(e, ev.ParamValue) and e.param_id == name]
        if not values:
            raise KeyError(name)
        return values[-1].value

    # --- receiving --------------------------------------------------------------------------------

    def receive(self, data: bytes, now: float) -> None:
        self.events.extend((now, e) for e in self.codec.feed(data, now))

    def of_type(self, kind: type[E], since: float = -math.inf) -> list[E]:
        """The events of one type received at or after ``since`` (pair time)."""
        return [e for t, e in self.events if isinstance(e, kind) and t >= since]

    def timed(self, kind: type[E], since: float = -math.inf) -> list[tuple[float, E]]:
        """As `of_type`, with the arrival time of each."""
        return [(t, e) for t, e in self.events if isinstance(e, kind) and t >= since]

    def texts(self, since: float = -math.inf) -> list[str]:
        return [e.text for e in self.of_type(ev.StatusText, since)]

    def acks(self, since: float = -math.inf) -> list[tuple[int, int]]:
        """(command, result) of every COMMAND_ACK since ``since``."""
        return [(e.command, e.result) for e in self.of_type(ev.CommandAck, since)]


class SystemPair:
    """A GCS, the bridge core and the simulated vehicle on one simulated clock; see the module docstring.

    ``vehicle``: the bridge's vehicle (parameters, a file, or a shipped name); ``sim``: the simulator's
    scenario (`SimConfig`, default: 100 Hz, no noise); ``sim_vehicle``: the simulator's truth vehicle when
    it differs from the bridge's; ``x0``: its initial state (13,); ``bridge``: the core's `BridgeConfig`;
    ``tick_period_s``: tick the core this often instead of when it has something due (None: on demand, as
    the service does); ``signing_key``: 32 bytes to sign the GCS link with
    (both ends, as ``--signing-key-file`` does; the bridge's replay state is ``bridge_signing``);
    ``gcs_link`` / ``vehicle_link``: impairments applied to both directions of a link;
    ``record_truth``: keep one truth-log row per step (`truth_csv`); ``gcs_heartbeat_period_s``: the GCS
    sends its HEARTBEAT this often, as every ground station does (None: only when a test says so).
    """

    def __init__(self, vehicle: VehicleParams | str | PathLike[str] = "bluerov2_heavy", *,
                 sim: SimConfig | None = None, sim_vehicle: VehicleParams | str | PathLike[str] | None = None,
                 x0: ArrayLike | None = None, bridge: BridgeConfig | None = None,
                 tick_period_s: float | None = None, signing_key: bytes | None = None,
                 gcs_signing_link_id: int = 2, gcs_system_id: int = 255, gcs_component_id: int = 190,
                 gcs_link: LinkImpairment | None = None, vehicle_link: LinkImpairment | None = None,
                 record_truth: bool = False, gcs_heartbeat_period_s: float | None = 1.0) -> None:
        if tick_period_s is not None and not (math.isfinite(tick_period_s) and tick_period_s > 0):
            raise ValueError(f"tick_period_s must be positive, got {tick_period_s}")
        self.params = vehicle_params(vehicle)
        self.sim_config = sim or SimConfig()
        truth = self.params if sim_vehicle is None else vehicle_params(sim_vehicle)
        self.vehicle = SimulatedVehicle(truth, self.sim_config, x0)
        self.bridge_config = bridge or BridgeConfig()
        self.tick_period_s = tick_period_s
        self._signing_key = signing_key
        self.bridge_alive = True
        self._start_core(None)
        self.sim_codec = MavlinkCodec(self.sim_config.system_id, MavComponent.AUTOPILOT1)   #: decodes the commands
        #: packs the simulator's telemetry, as `sim_vehicle.node` does
        self.sim_encoder = TelemetryEncoder(self.sim_config.system_id, MavComponent.AUTOPILOT1, self.sim_config.noise)
        gcs_signing = (SigningConfig(SignatureChecker(signing_key), link_id=gcs_signing_link_id)
                       if signing_key is not None else None)
        self.gcs_to_bridge = MemoryLink("gcs→bridge", gcs_link)
        self.bridge_to_gcs = MemoryLink("bridge→gcs", _reseeded(gcs_link, 1))
        self.vehicle_to_bridge = MemoryLink("vehicle→bridge", vehicle_link)
        self.bridge_to_vehicle = MemoryLink("bridge→vehicle", _reseeded(vehicle_link, 1))
        self._queues = tuple(link._queue for link in (self.gcs_to_bridge, self.bridge_to_gcs,  # noqa: SLF001
                                                      self.vehicle_to_bridge, self.bridge_to_vehicle))
        self.gcs = MemoryGcs(self, MavlinkCodec(gcs_system_id, gcs_component_id, signing=gcs_signing),
                             signed=gcs_signing is not None)
        self.now = 0.0
        self.vehicle_paused = False          #: the simulator neither steps nor speaks (as under SIGSTOP)
        self.vehicle_commands: list[tuple[float, ev.HilActuatorControls]] = []   #: as the simulator decoded them
        self.unanswered_steps = 0            #: steps integrated before the answer to their ODOMETRY arrived
        self.last_record: StepRecord | None = None
        self.truth_rows: list[str] | None = [] if record_truth else None
        self._next_step_s = 0.0
        self._step_base_s = 0.0              # steps run at base + n·dt (no drift from summing dt)
        self._steps_since_base = 0
        self._tick_at_s = -math.inf if tick_period_s is None else 0.0   # the next tick; the first at once
        self._tick_index = 0                   # with a fixed period: ticks at index · period (no drift)
        self._awaited_usec: int | None = None
        self.gcs_heartbeat_period_s = gcs_heartbeat_period_s
        self._next_gcs_heartbeat_s = 0.0 if gcs_heartbeat_period_s is not None else math.inf

    # --- the clock --------------------------------------------------------------------------------

    @property
    def dt_s(self) -> float:
        return self.sim_config.dt_s

    def run(self, seconds: float, every: Callable[[SystemPair], None] | None = None, every_s: float = 0.05) -> None:
        """Advance the clock by ``seconds``; ``every(pair)`` is called at the start and then every
        ``every_s`` (e.g. a GCS streaming setpoints at 20 Hz)."""
        self.advance_to(self.now + seconds, every, every_s)

    def step(self, count: int = 1) -> None:
        """Advance the clock through the next ``count`` simulator steps."""
        for _ in range(count):
            self.advance_to(self._next_step_s)

    def run_until(self, predicate: Callable[[ev.MavlinkEvent], bool], timeout_s: float,
                  every: Callable[[SystemPair], None] | None = None,
                  every_s: float = 0.05, since: float | None = None) -> tuple[float, ev.MavlinkEvent]:
        """Run until the GCS has received, at or after ``since`` (default: now, so an answer that came
        back at once counts), an event for which ``predicate`` is true; returns (time, event).
        Raises AssertionError if none arrives within ``timeout_s`` of pair time."""
        start = self.now if since is None else since
        seen = next((i for i, (t, _) in enumerate(self.gcs.events) if t >= start), len(self.gcs.events))
        end = self.now + timeout_s
        next_every = self.now
        while True:
            for t, e in self.gcs.events[seen:]:
                if predicate(e):
                    return t, e
            seen = len(self.gcs.events)
            if self.now >= end:
                raise AssertionError(f"no matching event within {timeout_s} s (until t = {self.now:.3f} s); "
                                     f"texts: {self.gcs.texts()}")
            if every is not None and self.now >= next_every:
                every(self)
                next_every += every_s
                continue
            self.advance_to(min(self._next_event_s(), end, next_every if every is not None else math.inf))

    def advance_to(self, t_end: float, every: Callable[[SystemPair], None] | None = None,
                   every_s: float = 0.05) -> None:
        """Process everything due up to and including ``t_end`` in time order, then set the clock to it.
        At equal times: link deliveries, then ``every``, then the simulator step, then the bridge tick."""
        next_every = self.now if every is not None else math.inf
        while True:
            t = min(self._next_event_s(), next_every)
            if t > t_end:
                break
            self.now = max(self.now, t)
            self.deliver()
            if next_every <= self.now:
                assert every is not None
                every(self)
                next_every += every_s
            if self._next_gcs_heartbeat_s <= self.now and self.gcs_heartbeat_period_s is not None:
                self._next_gcs_heartbeat_s += self.gcs_heartbeat_period_s
                self.gcs.heartbeat()
            if not self.vehicle_paused and self._next_step_s <= self.now:
                self._simulator_step()
            if self._tick_at_s <= self.now:
                self._tick()
        self.now = max(self.now, t_end)
        self.deliver()

    def _next_event_s(self) -> float:
        t = min(math.inf if self.vehicle_paused else self._next_step_s, self._tick_at_s, self._next_gcs_heartbeat_s)
        for queue in self._queues:              # `MemoryLink.next_time` of the four links, without the calls
            if queue and queue[0][0] < t:
                t = queue[0][0]
        return t

    def _tick(self) -> None:
        now, period = self.now, self.tick_period_s
        if period is not None:
            self._tick_index += 1
            self._tick_at_s = self._tick_index * period
            if self.bridge_alive:
                self._emit(self.core.tick(now))
            return
        self._tick_at_s = math.inf
        if not self.bridge_alive:
            return
        self._emit(self.core.tick(now))
        due = self.core.next_tick_s()
        self._tick_at_s = due if due > now else now + RETICK_GUARD_S

    def _schedule_tick(self) -> None:
        """After the bridge took a datagram: its next deadline as things now stand (later, too: a
        command just sent moves the floor's deadline on, and a tick before it would find nothing to do)."""
        if self.tick_period_s is None and self.bridge_alive:
            self._tick_at_s = self.core.next_tick_s()

    def pause_vehicle(self) -> None:
        """Freeze the simulator: no telemetry, no steps (the clock and the bridge go on)."""
        self.vehicle_paused = True

    def resume_vehicle(self) -> None:
        """The simulator goes on from where it stopped; its next step is now."""
        self.vehicle_paused = False
        if self._next_step_s < self.now:
            self._next_step_s = self._step_base_s = self.now
            self._steps_since_base = 0

    # --- the wire ---------------------------------------------------------------------------------

    def deliver(self) -> None:
        """Hand every datagram due by now to its receiver, until no link has anything due."""
        now = self.now
        gcs_in, vehicle_in, vehicle_out, gcs_out = (self.gcs_to_bridge, self.vehicle_to_bridge, self.bridge_to_vehicle,
                                                    self.bridge_to_gcs)
        queues = self._queues
        while True:
            for queue in queues:                # nothing due on any link (`MemoryLink.ready`): the usual case
                if queue and queue[0][0] <= now:
                    break
            else:
                return
            moved = False
            if gcs_in.ready(now):
                moved = True
                for data in gcs_in.due(now):
                    for event in self.bridge_gcs_codec.feed(data, now) if self.bridge_alive else ():
                        self._emit(self.core.on_gcs(event, now))
                    self._schedule_tick()
            if vehicle_in.ready(now):
                moved = True
                for data in vehicle_in.due(now):
                    for event in self.bridge_vehicle_codec.feed(data, now) if self.bridge_alive else ():
                        self._emit(self.core.on_vehicle(event, now))
                    self._schedule_tick()
            if vehicle_out.ready(now):
                moved = True
                for data in vehicle_out.due(now):
                    for event in self.sim_codec.feed(data, now):
                        if isinstance(event, ev.HilActuatorControls):
                            self.vehicle_commands.append((now, event))
                            self.vehicle.receive(event, now)
                            if event.time_usec == self._awaited_usec:
                                self._awaited_usec = None
            if gcs_out.ready(now):
                moved = True
                for data in gcs_out.due(now):
                    self.gcs.receive(data, now)
            if not moved:
                return

    def _emit(self, out: Outputs) -> None:
        """What `gcs_bridge.service` does with the core's outputs: one datagram per event, GCS first."""
        for event in out.to_gcs:
            data = (self.bridge_gcs_codec.encode(event, UNIX_EPOCH_S + self.now) if self.bridge_signing is not None
                    else self.bridge_gcs_codec.encode(event))
            self.bridge_to_gcs.send(data, self.now)
        for event in out.to_vehicle:
            self.bridge_to_vehicle.send(self.bridge_vehicle_codec.encode(event), self.now)

    def _simulator_step(self) -> None:
        vehicle = self.vehicle
        data = vehicle.telemetry_datagram(self.sim_encoder)
        if data:
            self.vehicle_to_bridge.send(data, self.now)
        self._awaited_usec = vehicle.time_usec if vehicle.odometry_due() else None
        self.deliver()
        if self._awaited_usec is not None:
            self.unanswered_steps += 1
            self._awaited_usec = None
        record = vehicle.step(self.now)
        self.last_record = record
        if self.truth_rows is not None:
            self.truth_rows.append(vehicle.truth_row(record))
        self._steps_since_base += 1
        self._next_step_s = self._step_base_s + self._steps_since_base * self.dt_s

    # --- the bridge's lifecycle and state ------------------------------------------------------------

    def _start_core(self, signing_state: dict[str, object] | None) -> None:
        self.core = BridgeCore(self.params, self.bridge_config)
        cfg = self.core.config
        self.bridge_signing: SigningConfig | None = None
        if self._signing_key is not None:
            checker = (SignatureChecker(self._signing_key) if signing_state is None
                       else SignatureChecker.from_state(self._signing_key, signing_state))
            self.bridge_signing = SigningConfig(checker, link_id=0)
        self.bridge_gcs_codec = MavlinkCodec(cfg.system_id, cfg.component_id, signing=self.bridge_signing)
        self.bridge_vehicle_codec = MavlinkCodec(cfg.system_id, cfg.component_id)

    def kill_bridge(self) -> None:
        """The bridge dies at once (kill -9): no zero command, no more ticks; datagrams to it are lost."""
        self.bridge_alive = False

    def start_bridge(self, signing_state: dict[str, object] | None = None) -> None:
        """A new bridge process takes over (fresh core and codecs, as a restart); with signing on,
        ``signing_state`` is what ``--signing-state`` restored (`SignatureChecker.state`), else none."""
        self._start_core(signing_state)
        self.bridge_alive = True
        period = self.tick_period_s
        if period is None:
            self._tick_at_s = self.now
        else:
            self._tick_index = math.ceil(self.now / period)
            self._tick_at_s = self._tick_index * period

    def signing_state(self) -> dict[str, object]:
        """The bridge's replay state (what the service saves to ``--signing-state`` on exit)."""
        if self.bridge_signing is None:
            raise ValueError("the pair was made without a signing key")
        return self.bridge_signing.checker.state()

    def shutdown(self) -> None:
        """The bridge stops (SIGTERM): its zero command and STATUSTEXT go out; the simulator runs on."""
        self._emit(self.core.shutdown())
        self.deliver()

    def bridge_view(self) -> BridgeView:
        """The bridge's state now (`BridgeCore.view`: armed, mode, ν_d, τ, channels, counters ...)."""
        return self.core.view()

    # --- the simulator's truth -------------------------------------------------------------------------

    def truth_twist(self) -> Array:
        """The vehicle's true body twist ν (6: u, v, w, p, q, r) now."""
        return np.array(self.vehicle.plant.x[NU], dtype=float)

    def truth_csv(self) -> str:
        """The truth log so far (header and one row per step), as ``sim-vehicle --truth-log`` writes it."""
        if self.truth_rows is None:
            raise ValueError("the pair was made without record_truth=True")
        return self.vehicle.truth_format.header() + "".join(self.truth_rows)


def _reseeded(impairment: LinkImpairment | None, offset: int) -> LinkImpairment | None:
    """The impairment of the reverse direction: the same delay and loss, its own random sequence."""
    if impairment is None:
        return None
    return replace(impairment, seed=impairment.seed + offset)


@pytest.fixture
def system_pair() -> SystemPair:
    """A fresh BlueROV2 Heavy pair: simulator at 100 Hz without noise, the bridge's defaults, clock at 0."""
    return SystemPair()


@pytest.fixture
def system_pair_factory() -> type[SystemPair]:
    """`SystemPair` itself, for tests that build their own: ``system_pair_factory("as500", sim=...)``.
    A pair holds no sockets, threads or files, so there is nothing to close."""
    return SystemPair
