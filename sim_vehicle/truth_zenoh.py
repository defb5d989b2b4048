"""Ground truth on zenoh: ``sim_vehicle/<vehicle>/truth`` (a `protocols.zenoh_schema.Truth` per step, or
per n-th step). For plots, recorders and fleet tools; the bridge never reads it (it would be cheating:
the bridge sees only what a real vehicle reports).

Wiring into `sim_vehicle.node.VehicleNode` (one call per step, after ``vehicle.step``)::

    truth = TruthPublisher(name, vehicle.params.dof_indices, mode="client", connect=["tcp/127.0.0.1:7447"],
                           rate_hz=vehicle.config.rate_hz, publish_every_n=1)
    truth.start()                       # raises TruthPublisherError (one sentence)
    ... in _step():  record = vehicle.step(now); truth.publish(record)
    ... on exit:     truth.close()

`publish` never blocks (CongestionControl.DROP) and never raises.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import zenoh

from gcs_bridge.model.plant import NU, P_N, Q_NB
from gcs_bridge.transports.zenoh_session import ZenohSessionError, ZenohSettings, open_session
from protocols import zenoh_schema as zs
from sim_vehicle.simulator import StepRecord
from sim_vehicle.telemetry import euler_zyx, time_usec_of_step

PAYLOAD_ENCODING = zenoh.Encoding.APPLICATION_OCTET_STREAM.with_schema(f"gcs_bridge/{zs.SCHEMA_VERSION}")


class TruthPublisherError(Exception):
    """The truth publisher cannot be set up; one sentence."""


def truth_payload(record: StepRecord, dof_indices: Sequence[int], seq: int, rate_hz: float | None = None) -> zs.Truth:
    """The Truth message of one step: the state at t_k, the wrench (6 axes, zeros outside the model's
    DOFs) and thruster forces over [t_k, t_k + dt), and whether the ESCs were armed. With ``rate_hz``
    ``time_usec`` is exactly the step's ODOMETRY time_usec (joinable with the bridge's State)."""
    x = record.x
    q = x[Q_NB]
    norm = float(np.linalg.norm(q))
    q = q / norm if norm > 0 else q
    tau = [0.0] * 6
    for i, value in zip(dof_indices, np.asarray(record.output.tau).tolist(), strict=False):
        tau[i] = value
    time_usec = time_usec_of_step(record.step_index, rate_hz) if rate_hz else round(record.t_s * 1e6)
    px, py, pz = (float(v) for v in x[P_N])
    qw, qx, qy, qz = (float(v) for v in q)
    u, v, w, p, q_rate, r = (float(v) for v in x[NU])
    X, Y, Z, K, M, N = tau
    return zs.Truth(seq=seq, time_usec=time_usec, armed=bool(record.output.armed),
                    eta=(px, py, pz, *euler_zyx(q)), q_NB=(qw, qx, qy, qz),
                    nu=(u, v, w, p, q_rate, r), tau=(X, Y, Z, K, M, N),
                    forces_N=tuple(np.asarray(record.output.forces_N, dtype=float).tolist()))


@dataclass
class TruthStats:
    published: int = 0
    errors: int = 0


class TruthPublisher:
    """Publishes one vehicle's truth; ``publish_every_n`` decimates from the step rate."""

    def __init__(self, vehicle_name: str, dof_indices: Sequence[int], mode: str = "peer",
                 connect: Sequence[str] = (), listen: Sequence[str] = (), multicast_scouting: bool = False,
                 publish_every_n: int = 1, reconnect_period_s: float = 0.5, rate_hz: float | None = None) -> None:
        try:
            self.vehicle = zs.check_vehicle_name(vehicle_name)
            self.settings = ZenohSettings(mode, tuple(connect), tuple(listen), multicast_scouting,
                                          reconnect_period_s)
        except (zs.SchemaError, ZenohSessionError) as exc:
            raise TruthPublisherError(str(exc)) from None
        if not isinstance(publish_every_n, int) or publish_every_n < 1:
            raise TruthPublisherError(f"publish_every_n must be a positive integer, got {publish_every_n!r}")
        self.key = zs.truth_key(self.vehicle)
        self.dof_indices = tuple(dof_indices)
        self.publish_every_n = publish_every_n
        self.rate_hz = rate_hz
        self.stats = TruthStats()
        self._session: zenoh.Session | None = None
        self._publisher: zenoh.Publisher | None = None
        self._calls = 0
        self._seq = 0

    def start(self) -> None:
        if self._session is not None:
            return
        try:
            self._session = open_session(self.settings)
            self._publisher = self._session.declare_publisher(
                self.key, encoding=PAYLOAD_ENCODING, congestion_control=zenoh.CongestionControl.DROP)
        except ZenohSessionError as exc:
            raise TruthPublisherError(str(exc)) from None
        except zenoh.ZError as exc:
            self.close()
            raise TruthPublisherError(f"cannot declare {self.key}: {exc}") from None

    def publish(self, record: StepRecord) -> bool:
        """Publish the step's truth on every n-th call; True if it did. Never raises."""
        self._calls += 1
        if (self._calls - 1) % self.publish_every_n or self._publisher is None:
            return False
        try:
            payload = truth_payload(record, self.dof_indices, self._seq, self.rate_hz)
            self._publisher.put(zs.encode(payload))
        except (zenoh.ZError, zs.SchemaError, ValueError):
            self.stats.errors += 1
            return False
        self._seq = (self._seq + 1) & 0xFFFFFFFF
        self.stats.published += 1
        return True

    def close(self) -> None:
        session, self._session = self._session, None
        publisher, self._publisher = self._publisher, None
        try:
            if publisher is not None:
                publisher.undeclare()  # type: ignore[no-untyped-call]  # zenoh's stubs leave undeclare untyped
            if session is not None:
                session.close()  # type: ignore[no-untyped-call]  # zenoh's stubs leave Session.close untyped
        except zenoh.ZError:
            pass


__all__ = ["TruthPublisher", "TruthPublisherError", "TruthStats", "truth_payload"]
