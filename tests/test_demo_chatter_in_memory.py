"""`make demo`'s chain on a busy computer, in memory and reproducible: the AS500 at 500 Hz with the
shipped gains, the scripted GCS's profile (27) at 20 Hz as two messages a setpoint (velocity, then body
rates), and links that lose and delay datagrams as a starved bridge and GCS do (`LinkImpairment`,
seeded). The shipped file stays below the demo's bound; the paper's printed gains, on the same chain, do
not. (Before ν̇_d was taken per component, the two messages' jittered arrivals gave p and q rates over
intervals of a few ms: 2.2 /s worst at a 5 Hz cutoff; since, 0.73 at 5 Hz and 0.49 at the file's 1 Hz,
docs/tuning.md.)"""

from __future__ import annotations

import numpy as np
import pytest

from gcs_bridge.model import load_vehicle
from gcs_bridge.testing import LinkImpairment, SystemPair
from gcs_bridge.tuning.chatter import DEMO_CHATTER_BOUND_PER_S, total_variation_per_s
from gcs_bridge.tuning.profiles import PaperProfile
from protocols.mavlink import events as ev
from protocols.mavlink.enums import MavFrame
from sim_vehicle.config import SimConfig
from tests.conftest import ROOT

pytestmark = pytest.mark.slow

DEMO_BOX = {"wrench_box.max_abs": [107.0, 13.0, 40.0, 27.0, 267.0, 60.0]}   # tools/demo.py
RATES_ONLY = 128 | 64 | 4            # SET_ATTITUDE_TARGET: roll and pitch rates used (tools/scripted_gcs.py)
ARMED = 128
#: a busy computer: 10 ms of jitter on the setpoints; 60 % of telemetry and of commands lost each way
#: (the bridge answering about one sample in six) with 10 ms of jitter
BUSY_GCS = LinkImpairment(jitter_s=0.01, seed=2)
BUSY_VEHICLE = LinkImpairment(loss=0.6, jitter_s=0.01, seed=1)


def _worst_chatter(overrides: dict[str, object], duration_s: float = 20.0) -> float:
    params = load_vehicle(ROOT / "configs" / "vehicles" / "as500.toml", {**DEMO_BOX, **overrides})
    pair = SystemPair(params, sim=SimConfig(rate_hz=500, thruster_time_constant_s=0.0), gcs_link=BUSY_GCS,
                      vehicle_link=BUSY_VEHICLE)
    pair.gcs.arm_when_ready()
    profile, start = PaperProfile(), pair.now

    def stream(p: SystemPair) -> None:
        nu_d = profile(p.now - start)[0]
        p.gcs.velocity(*nu_d[:3], nu_d[5], frame=MavFrame.BODY_FRD)
        p.gcs.send(ev.SetAttitudeTarget(time_boot_ms=int(p.now * 1000), type_mask=RATES_ONLY, q=(0.0, 0.0, 0.0, 0.0),
                                        body_rates_rad_s=(nu_d[3], nu_d[4], 0.0), thrust=0.0, target_system=1,
                                        target_component=1))

    pair.run(duration_s, every=stream, every_s=0.05)
    armed = [(t, c.controls[:6]) for t, c in pair.vehicle_commands if c.mode & ARMED and t > start + 1.0]
    assert len(armed) > 20 * (duration_s - 1.0), f"only {len(armed)} armed commands reached the vehicle"
    commands = np.array([c for _, c in armed])
    return float(total_variation_per_s(commands, armed[-1][0] - armed[0][0]).max())


def test_demo_chain_on_a_busy_computer_stays_below_the_chatter_bound():
    assert _worst_chatter({}) < DEMO_CHATTER_BOUND_PER_S


def test_the_printed_gains_chatter_on_the_same_busy_computer():
    from gcs_bridge.paper.runs import PRINTED_GAIN_OVERRIDES

    assert _worst_chatter(dict(PRINTED_GAIN_OVERRIDES)) > 3.0 * DEMO_CHATTER_BOUND_PER_S
