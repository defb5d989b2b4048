"""Tests for the thrust curves (gcs_bridge.model.thrust_curve, re-exported by gcs_bridge.allocation)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from gcs_bridge.allocation import ThrustCurve, ThrustCurveSet

T200_CMD = [-1.0, -0.5, -0.1, 0.1, 0.5, 1.0]  # the vehicle-file example: deadband -0.1..0.1
T200_F = [-40.0, -12.0, 0.0, 0.0, 15.0, 51.5]
t200 = ThrustCurve.from_table(T200_CMD, T200_F)

commands = st.floats(-1, 1, allow_nan=False)
forces = st.floats(-40, 51.5, allow_nan=False)


def test_exact_at_table_points():
    for c, f in zip(T200_CMD, T200_F, strict=True):
        assert t200.force_from_command(c) == f
        if f != 0:
            assert t200.command_from_force(f) == c  # command -> force -> command is exact here
    assert t200.force_min_N == -40.0 and t200.force_max_N == 51.5


def test_interpolation_and_clamping():
    assert t200.force_from_command(0.3) == pytest.approx(7.5)
    assert t200.force_from_command(-0.3) == pytest.approx(-6.0)
    assert t200.force_from_command(0.05) == 0.0  # deadband
    assert t200.force_from_command(5.0) == 51.5 and t200.force_from_command(-5.0) == -40.0
    assert t200.command_from_force(7.5) == pytest.approx(0.3)
    assert t200.command_from_force(1000.0) == 1.0 and t200.command_from_force(-1000.0) == -1.0


def test_zero_and_small_forces_use_the_deadband_edges():
    assert t200.command_from_force(0.0) == 0.0  # 0 lies inside the deadband
    assert t200.command_from_force(1e-9) == pytest.approx(0.1)  # upper edge, positive branch
    assert t200.command_from_force(-1e-9) == pytest.approx(-0.1)  # lower edge, negative branch
    offset = ThrustCurve.from_table([-1, 0.05, 0.2, 1], [-10, 0, 0, 10])  # deadband not around 0
    assert offset.command_from_force(0.0) == 0.05
    crossing = ThrustCurve.from_table([-1, 0.2, 1], [-10, 0, 10])  # no deadband: the zero crossing
    assert crossing.command_from_force(0.0) == 0.2
    assert crossing.command_from_force(5.0) == pytest.approx(0.6)


def test_plateau_inverse_picks_least_effort():
    c = ThrustCurve.from_table([-1, -0.9, 0, 0.9, 1], [-30, -30, 0, 30, 30])
    assert c.command_from_force(30.0) == 0.9 and c.command_from_force(-30.0) == -0.9
    assert c.command_from_force(15.0) == pytest.approx(0.45)


def test_one_directional_thruster():
    c = ThrustCurve.from_table([-1, 0, 1], [0, 0, 20])  # cannot reverse
    assert c.force_min_N == 0.0
    assert c.command_from_force(-5.0) == 0.0 and c.command_from_force(10.0) == 0.5


@settings(max_examples=300, deadline=None)
@given(commands)
def test_round_trip_outside_deadband(c):
    back = t200.command_from_force(t200.force_from_command(c))
    if abs(c) > 0.1:
        assert back == pytest.approx(c, abs=1e-12)
    else:
        assert back == 0.0


@settings(max_examples=300, deadline=None)
@given(forces)
def test_force_round_trip(f):
    assert t200.force_from_command(t200.command_from_force(f)) == pytest.approx(f, abs=1e-12)


@settings(max_examples=200, deadline=None)
@given(hnp.arrays(np.float64, 20, elements=st.floats(-2, 2)),
       hnp.arrays(np.float64, 20, elements=st.floats(-80, 80)))
def test_monotone_and_vectorised(cmds, fs):
    cmds, fs = np.sort(cmds), np.sort(fs)
    out_f, out_c = t200.force_from_command(cmds), t200.command_from_force(fs)
    assert out_f.shape == cmds.shape and out_c.shape == fs.shape
    assert (np.diff(out_f) >= 0).all() and (np.diff(out_c) >= 0).all()
    assert ((out_c >= -1) & (out_c <= 1)).all()
    np.testing.assert_array_equal(out_f, [t200.force_from_command(float(c)) for c in cmds])


def test_scalar_and_shape_types():
    assert isinstance(t200.force_from_command(0.2), float)
    assert isinstance(t200.command_from_force(3.0), float)
    assert t200.force_from_command(np.zeros((2, 3))).shape == (2, 3)
    for bad in (np.nan, [0.0, np.inf]):
        with pytest.raises(ValueError, match="finite"):
            t200.force_from_command(bad)
        with pytest.raises(ValueError, match="finite"):
            t200.command_from_force(bad)


@pytest.mark.parametrize("cmd, force, match", [
    ([-1, 1], [0, 1, 2], "same length"),
    ([0.0], [0.0], "at least 2"),
    ([-1, np.nan, 1], [-1, 0, 1], "finite"),
    ([-1, 0, 0, 1], [-1, 0, 0, 1], "strictly increasing"),
    ([-1, 0.5, 0, 1], [-1, 0, 0.5, 1], "strictly increasing"),
    ([-0.9, 0, 1], [-1, 0, 1], "from -1 to 1"),
    ([-1, 0, 1.1], [-1, 0, 1], "from -1 to 1"),
    ([-1, 0, 1], [-1, 2, 1], "non-decreasing"),
    ([-1, 0, 1], [-1, 0.5, 1], "contain a 0"),
])
def test_validation(cmd, force, match):
    with pytest.raises(ValueError, match=match):
        ThrustCurve.from_table(cmd, force)


def test_tables_are_read_only_and_equality_by_value():
    with pytest.raises(ValueError):
        t200.command[0] = 0.0
    assert t200 == ThrustCurve(T200_CMD, T200_F) and hash(t200) == hash(ThrustCurve(T200_CMD, T200_F))
    assert t200 != ThrustCurve.from_table([-1, 0, 1], [-1, 0, 1])


def test_curve_set_matches_per_curve_loop():
    other = ThrustCurve.from_table([-1, 0, 1], [-20, 0, 25])
    curves = [t200, other, t200, t200, other, t200, t200, other]
    cs = ThrustCurveSet(curves)
    cmds = np.linspace(-1.2, 1.2, 8)
    fs = np.linspace(-45, 55, 8)
    np.testing.assert_array_equal(cs.force_from_command(cmds),
                                  [c.force_from_command(x) for c, x in zip(curves, cmds, strict=True)])
    np.testing.assert_array_equal(cs.command_from_force(fs),
                                  [c.command_from_force(x) for c, x in zip(curves, fs, strict=True)])
    np.testing.assert_array_equal(cs.force_min_N, [c.force_min_N for c in curves])
    np.testing.assert_array_equal(cs.force_max_N, [c.force_max_N for c in curves])
    same = ThrustCurveSet([t200] * 8)  # one shared curve: a single vectorised call
    np.testing.assert_array_equal(same.command_from_force(fs), t200.command_from_force(fs))
    with pytest.raises(ValueError, match="shape"):
        cs.force_from_command(np.zeros(7))
    with pytest.raises(ValueError):
        ThrustCurveSet([])
