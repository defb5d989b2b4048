"""The simulator's scenario: everything except the vehicle file, as one frozen, validated value."""

from __future__ import annotations

import math
from dataclasses import dataclass, field


class ScenarioError(ValueError):
    """A scenario value a person gave is unusable; the message is one sentence."""


@dataclass(frozen=True, slots=True)
class SensorNoise:
    """Standard deviations of the white noise added to the telemetry (never to the truth).

    position_m (NED), attitude_rad (a random small rotation of the body attitude), velocity_m_s (body),
    angular_rate_rad_s (body). All zero = no noise.
    """

    position_m: float = 0.0
    attitude_rad: float = 0.0
    velocity_m_s: float = 0.0
    angular_rate_rad_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("position_m", "attitude_rad", "velocity_m_s", "angular_rate_rad_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ScenarioError(f"noise {name} must be a finite number >= 0, got {value}")

    @property
    def enabled(self) -> bool:
        return any((self.position_m, self.attitude_rad, self.velocity_m_s, self.angular_rate_rad_s))

    @classmethod
    def parse(cls, text: str) -> SensorNoise:
        """``"POS,ATT,VEL,RATE"`` (m, rad, m/s, rad/s) or a single number used for all four."""
        parts = [p.strip() for p in text.split(",")]
        try:
            values = [float(p) for p in parts]
        except ValueError:
            raise ScenarioError(f"noise {text!r} must be POS,ATT,VEL,RATE standard deviations "
                                "(m, rad, m/s, rad/s) or one number for all") from None
        if len(values) == 1:
            values *= 4
        if len(values) != 4:
            raise ScenarioError(f"noise {text!r} must have 1 or 4 comma-separated values, got {len(values)}")
        return cls(*values)


@dataclass(frozen=True, slots=True)
class ThrusterFailure:
    """Thruster ``index`` (position in the vehicle file's [[thrusters]] list) gives 0 N from ``time_s``."""

    index: int
    time_s: float

    @classmethod
    def parse(cls, text: str) -> ThrusterFailure:
        """``"IDX@T"``, e.g. ``"3@10.5"``."""
        idx, sep, t = text.partition("@")
        try:
            index, time_s = int(idx), float(t)
        except ValueError:
            index, time_s = -1, math.nan
        if not sep or index < 0 or not math.isfinite(time_s) or time_s < 0:
            raise ScenarioError(f"thruster failure {text!r} must look like IDX@T "
                                "(thruster index >= 0, sim time in s >= 0)")
        return cls(index, time_s)


@dataclass(frozen=True, slots=True)
class SimConfig:
    """Scenario of one simulator run (the vehicle file gives the rest).

    rate_hz: fixed integration step rate; telemetry_rate_hz: ODOMETRY rate (None = rate_hz);
    attitude_rate_hz: ATTITUDE and LOCAL_POSITION_NED (≤ 50 Hz and ≤ the telemetry rate by default);
    mass_scale: multiplies M_RB (the paper's Case 2 is 0.5); thruster_time_constant_s: first-order lag
    of each thruster's force (0 = none); actuator_timeout_s: an ESC's command time-to-live;
    duration_s: simulated seconds to run (None = until stopped).
    """

    rate_hz: float = 100.0
    telemetry_rate_hz: float | None = None
    attitude_rate_hz: float | None = None
    heartbeat_rate_hz: float = 1.0
    mass_scale: float = 1.0
    thruster_time_constant_s: float = 0.05
    actuator_timeout_s: float = 0.2
    noise: SensorNoise = field(default_factory=SensorNoise)
    seed: int = 0
    system_id: int = 1
    lockstep: bool = False
    start_when_armed: bool = False   # lockstep: hold at t = 0 until the first armed command arrives
    lockstep_resend_s: float = 0.2
    max_real_time_factor: float | None = None   # lockstep: no faster than this multiple of real time
    duration_s: float | None = None
    failures: tuple[ThrusterFailure, ...] = ()

    def __post_init__(self) -> None:
        def positive(name: str, value: float) -> None:
            if not (math.isfinite(value) and value > 0):
                raise ScenarioError(f"{name} must be a positive number, got {value}")

        positive("rate", self.rate_hz)
        positive("mass scale", self.mass_scale)
        positive("actuator timeout", self.actuator_timeout_s)
        positive("heartbeat rate", self.heartbeat_rate_hz)
        positive("lockstep resend period", self.lockstep_resend_s)
        if not (math.isfinite(self.thruster_time_constant_s) and self.thruster_time_constant_s >= 0):
            raise ScenarioError(f"thruster time constant must be >= 0 s, got {self.thruster_time_constant_s}")
        rates = (("telemetry rate", self.telemetry_rate_hz), ("attitude rate", self.attitude_rate_hz))
        for name, value in rates:
            if value is not None:
                positive(name, value)
                if value > self.rate_hz:
                    raise ScenarioError(f"{name} {value:g} Hz is above the step rate {self.rate_hz:g} Hz")
        if self.duration_s is not None:
            positive("duration", self.duration_s)
        if self.max_real_time_factor is not None:
            positive("max real-time factor", self.max_real_time_factor)
            if not self.lockstep:
                raise ScenarioError("a max real-time factor paces lockstep only (real time runs at 1)")
        if not 1 <= self.system_id <= 255:
            raise ScenarioError(f"system id must be in 1..255, got {self.system_id}")

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def lockstep_pace_s(self) -> float:
        """Least wall time between lockstep steps (0: as fast as the bridge answers)."""
        return 0.0 if self.max_real_time_factor is None else self.dt_s / self.max_real_time_factor

    @property
    def odometry_rate_hz(self) -> float:
        return self.rate_hz if self.telemetry_rate_hz is None else self.telemetry_rate_hz

    @property
    def attitude_position_rate_hz(self) -> float:
        if self.attitude_rate_hz is not None:
            return self.attitude_rate_hz
        return min(self.odometry_rate_hz, 50.0)

    @property
    def steps(self) -> int | None:
        """Number of steps of a run with a duration (at least one)."""
        return None if self.duration_s is None else max(1, round(self.duration_s * self.rate_hz))
