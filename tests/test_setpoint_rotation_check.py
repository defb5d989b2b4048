"""The setpoint path's rotation check is still np.allclose(RᵀR, I, atol=1e-3), written out: the same
matrices pass and the same ones are refused, at and around the tolerance."""

from __future__ import annotations

import numpy as np
import pytest

from protocols.mavlink import events as ev
from protocols.mavlink.enums import MavFrame
from protocols.mavlink.setpoints import SetpointRejected, body_twist_from_position_target


def test_near_rotations_pass_or_fail_exactly_as_allclose_decides():
    rng = np.random.default_rng(5)
    msg = ev.SetPositionTargetLocalNed(time_boot_ms=0, coordinate_frame=MavFrame.LOCAL_NED, type_mask=1479,
                                       velocity_m_s=(0.3, 0.1, -0.2), yaw_rate_rad_s=0.1)
    outcomes = set()
    for _ in range(4000):
        rotation = np.linalg.qr(rng.normal(size=(3, 3)))[0]
        R = rotation + rng.normal(size=(3, 3)) * rng.choice([0.0, 2e-4, 4e-4, 5e-4, 7e-4, 2e-3])
        accepted = bool(np.allclose(R.T @ R, np.eye(3), atol=1e-3))
        if accepted:
            cmd = body_twist_from_position_target(msg, R)
            assert not isinstance(cmd, SetpointRejected)
            assert cmd.linear_m_s_B == tuple((R.T @ np.array(msg.velocity_m_s)).tolist())
        else:
            with pytest.raises(ValueError):
                body_twist_from_position_target(msg, R)
        outcomes.add(accepted)
    assert outcomes == {True, False}
