"""Tests for gcs_bridge.allocation: effectiveness matrix and allocators."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from scipy.optimize import linprog, lsq_linear

from gcs_bridge.allocation import (
    PseudoInverseAllocator,
    ThrusterAllocator,
    WrenchBoxAllocator,
    effectiveness_matrix,
)

# BlueROV2 Heavy-like vectored frame, body FRD. Horizontal thrusters T1..T4 at the corners, axes at 45°
# (all with a forward component, front pair mirrored in y, rear pair opposite to the front); vertical
# thrusters T5..T8 with mixed spin directions.
H = np.sqrt(0.5)
POSITIONS = [
    (0.156, -0.111, 0.085), (0.156, 0.111, 0.085), (-0.156, -0.111, 0.085), (-0.156, 0.111, 0.085),
    (0.12, -0.218, 0.0), (0.12, 0.218, 0.0), (-0.12, -0.218, 0.0), (-0.12, 0.218, 0.0),
]
AXES = [(H, -H, 0), (H, H, 0), (H, H, 0), (H, -H, 0), (0, 0, 1), (0, 0, -1), (0, 0, -1), (0, 0, 1)]
B_HEAVY = effectiveness_matrix(POSITIONS, AXES)
F_MIN = np.full(8, -40.0)
F_MAX = np.full(8, 51.5)
GROUPS = ((2, 3, 4), (0, 1, 5))  # heave-roll-pitch first, then surge-sway-yaw

heavy = ThrusterAllocator(B_HEAVY, F_MIN, F_MAX, priority_groups=GROUPS)
heavy_single = ThrusterAllocator(B_HEAVY, F_MIN, F_MAX)

taus = hnp.arrays(np.float64, 6, elements=st.floats(-400, 400, allow_nan=False, allow_subnormal=False))
masks = hnp.arrays(np.bool_, 8)
# Round values give repeated and parallel columns (degenerate geometry); no entries below 1e-6 (a
# lever arm of 1e-300 m is not a geometry, and scaled to it every pseudo-inverse overflows).
geometry_entries = st.one_of(st.sampled_from([0.0, 1.0, -1.0, 0.5]),
                             st.floats(-2, 2).filter(lambda x: x == 0 or abs(x) > 1e-6))


def lp_max_alpha(B, lo, hi, d, base=None):
    """LP optimum of max alpha in [0, 1] s.t. B f = base + alpha d, lo <= f <= hi."""
    n, N = B.shape
    c = np.zeros(N + 1)
    c[-1] = -1.0
    res = linprog(c, A_eq=np.hstack([B, -d[:, None]]), b_eq=np.zeros(n) if base is None else base,
                  bounds=[*zip(lo, hi, strict=True), (0.0, 1.0)], method="highs")
    assert res.status == 0
    return res.x[-1]


def check_invariants(alloc, tau, B, lo, hi, healthy):
    r = alloc.allocate(tau)
    f = r.forces_N
    assert f.shape == (B.shape[1],) and np.isfinite(f).all()
    assert (f >= np.where(healthy, lo, 0)).all() and (f <= np.where(healthy, hi, 0)).all()  # exact
    assert (f[~healthy] == 0.0).all()
    np.testing.assert_array_equal(r.wrench_achieved, B @ f)
    np.testing.assert_array_equal(r.wrench_unallocated, tau - r.wrench_achieved)
    if isinstance(alloc, ThrusterAllocator):  # the baseline's projection coefficient may leave [0, 1]
        assert ((r.group_scale >= 0) & (r.group_scale <= 1)).all()
    return r


# --- effectiveness matrix ---------------------------------------------------------------------------

def test_effectiveness_hand_computed_columns():
    B = effectiveness_matrix([(1, 0, 0), (0, 0, 1), (0, -2, 0)], [(0, 1, 0), (1, 0, 0), (0, 0, -1)])
    np.testing.assert_allclose(B[:, 0], [0, 1, 0, 0, 0, 1])  # sway thruster ahead of CO: +Y, +N
    np.testing.assert_allclose(B[:, 1], [1, 0, 0, 0, 1, 0])  # surge thruster below CO: +X, nose up +M
    np.testing.assert_allclose(B[:, 2], [0, 0, -1, 2, 0, 0])  # upward thrust on the port side: +K


def test_effectiveness_reduced_selection_is_row_selection():
    np.testing.assert_array_equal(effectiveness_matrix(POSITIONS, AXES, (0, 1, 5)), B_HEAVY[[0, 1, 5]])


@pytest.mark.parametrize("kwargs, match", [
    ({"axes": [(1, 1, 0)]}, "unit"),
    ({"axes": [(1, 0)]}, "shape"),
    ({"dof_indices": (0, 6)}, "dof_indices"),
    ({"dof_indices": (1, 1)}, "dof_indices"),
    ({"positions_m": [(np.nan, 0, 0)]}, "finite"),
])
def test_effectiveness_rejects_bad_input(kwargs, match):
    args = {"positions_m": [(0, 0, 0)], "axes": [(1, 0, 0)], "dof_indices": range(6)} | kwargs
    with pytest.raises(ValueError, match=match):
        effectiveness_matrix(**args)


def test_heavy_layout_is_full_rank():
    assert np.linalg.matrix_rank(B_HEAVY) == 6
    assert heavy.unreachable_dofs == () and heavy.rank_deficit == 0
    np.testing.assert_allclose(B_HEAVY[:, 4], [0, 0, 1, -0.218, -0.12, 0])  # T5: r x e = (y, -x, 0)


# --- fast path and invariants -----------------------------------------------------------------------

@settings(max_examples=300, deadline=None)
@given(taus)
def test_invariants_and_exact_tracking_when_pinv_feasible(tau):
    r = check_invariants(heavy, tau, B_HEAVY, F_MIN, F_MAX, np.ones(8, bool))
    f_pinv = np.linalg.pinv(B_HEAVY) @ tau
    if ((f_pinv > F_MIN) & (f_pinv < F_MAX)).all():
        np.testing.assert_allclose(r.forces_N, f_pinv, atol=1e-9)
        np.testing.assert_allclose(r.wrench_achieved, tau, atol=1e-9)
        assert not r.saturated.any() and (r.group_scale == 1).all()


@settings(max_examples=300, deadline=None)
@given(taus)
def test_saturated_groups_preserve_direction(tau):
    r = heavy.allocate(tau)
    for g, alpha in zip(GROUPS, r.group_scale, strict=True):
        assert 0 <= alpha <= 1
        np.testing.assert_allclose(r.wrench_achieved[list(g)], alpha * tau[list(g)], atol=1e-8)
    if r.group_scale[0] < 1:  # stage 1 stopped at a bound (a later group may move that thruster again)
        alone = np.where(np.isin(np.arange(6), GROUPS[0]), tau, 0.0)
        assert heavy.allocate(alone).saturated.any()


@settings(max_examples=200, deadline=None)
@given(taus, taus)
def test_higher_priority_group_ignores_lower_priority_request(tau, other):
    """Greedy rule: group 1 is delivered as if it were requested alone (lower groups cannot steal)."""
    mixed = tau.copy()
    mixed[list(GROUPS[1])] = other[list(GROUPS[1])]
    a = heavy.allocate(tau).group_scale[0]
    b = heavy.allocate(mixed).group_scale[0]
    assert a == pytest.approx(b, abs=1e-9)


@settings(max_examples=200, deadline=None)
@given(taus, masks)
def test_failed_thrusters_are_exactly_zero(tau, healthy):
    alloc = heavy.with_health(healthy)
    check_invariants(alloc, tau, B_HEAVY, F_MIN, F_MAX, healthy)
    check_invariants(PseudoInverseAllocator(B_HEAVY, F_MIN, F_MAX, healthy=healthy), tau, B_HEAVY, F_MIN,
                     F_MAX, healthy)


@settings(max_examples=150, deadline=None)
@given(st.integers(2, 6).flatmap(lambda n: st.tuples(
    hnp.arrays(np.float64, (n, n + 3), elements=geometry_entries),
    hnp.arrays(np.float64, n, elements=st.floats(-50, 50, allow_subnormal=False)),
    hnp.arrays(np.bool_, n + 3),
    st.permutations(range(n)), st.integers(1, n))),
    hnp.arrays(np.float64, 2, elements=st.floats(0.1, 3)))
def test_random_geometry_invariants(case, bounds):
    """Any geometry, masks (also rank-deficient) and groups: achieved = sum_k alpha_k R tau_k."""
    B, tau, healthy, order, cut = case
    n, N = B.shape
    groups = [order[:cut], order[cut:]] if cut < n else [order]
    lo, hi = np.full(N, -bounds[0]), np.full(N, bounds[1])
    alloc = ThrusterAllocator(B, lo, hi, priority_groups=groups, healthy=healthy)
    r = check_invariants(alloc, tau, B, lo, hi, healthy)
    Bh = B * healthy
    R = Bh @ np.linalg.pinv(Bh, rcond=1e-9 * np.linalg.norm(B, 2) / max(np.linalg.norm(Bh, 2), 1e-300))
    expected = sum(a * (R[:, g] @ tau[g]) for a, g in zip(r.group_scale, groups, strict=True))
    np.testing.assert_allclose(r.wrench_achieved, expected, atol=1e-6 * (1 + np.abs(tau).max()))


@pytest.mark.parametrize("bad", [np.array([1, 2, np.nan, 0, 0, 0]), np.array([np.inf, 0, 0, 0, 0, 0]),
                                 np.zeros(5)])
def test_bad_tau_raises(bad):
    for alloc in (heavy, PseudoInverseAllocator(B_HEAVY, F_MIN, F_MAX), WrenchBoxAllocator(np.ones(6))):
        with pytest.raises(ValueError):
            alloc.allocate(bad)


def test_huge_and_large_tau():
    with pytest.raises(ValueError, match="finite"), pytest.warns(RuntimeWarning):
        heavy.allocate(np.array([1e200, 0, 0, 0, 0, 0]))  # squared norm overflows: a caller bug too
    r = heavy.allocate(np.array([1e12, 0, 0, 0, 0, 0]))
    assert r.group_scale[1] == pytest.approx(4 * 51.5 * H / 1e12) and r.group_scale[0] == 1


@pytest.mark.parametrize("kwargs, match", [
    ({"force_min_N": np.full(8, 1.0)}, "bounds"),
    ({"priority_groups": [(0, 1, 2), (2, 3, 4, 5)]}, "priority_groups"),
    ({"priority_groups": [(0, 1, 2)]}, "priority_groups"),
    ({"wrench_weights": np.zeros(6)}, "positive"),
    ({"healthy": np.ones(7, bool)}, "healthy"),
])
def test_constructor_validation(kwargs, match):
    args = {"B": B_HEAVY, "force_min_N": F_MIN, "force_max_N": F_MAX} | kwargs
    with pytest.raises(ValueError, match=match):
        ThrusterAllocator(**args)


# --- failures / reachability ------------------------------------------------------------------------

@pytest.mark.parametrize("failed", range(8))
def test_single_failure_keeps_all_dofs_and_exact_tracking(failed):
    healthy = np.ones(8, bool)
    healthy[failed] = False
    alloc = heavy.with_health(healthy)
    assert alloc.unreachable_dofs == () and alloc.rank_deficit == 0
    tau = np.array([8.0, -5.0, 10.0, 0.4, -0.6, 0.15])
    r = alloc.allocate(tau)
    np.testing.assert_allclose(r.wrench_achieved, tau, atol=1e-9)
    assert r.forces_N[failed] == 0.0 and (r.group_scale == 1).all()
    # Same as building from scratch with the mask.
    fresh = ThrusterAllocator(B_HEAVY, F_MIN, F_MAX, priority_groups=GROUPS, healthy=healthy)
    np.testing.assert_allclose(fresh.allocate(3 * tau).forces_N, alloc.allocate(3 * tau).forces_N, atol=1e-12)


@pytest.mark.parametrize("failed, unreachable", [
    # Both port verticals (T5, T7): the starboard pair gives K_v = 0.218 Z; horizontals give K_h = -0.085 Y,
    # so every wrench satisfies K = 0.218 Z - 0.085 Y: pure Y, Z and K are out of reach.
    ((4, 6), (1, 2, 3)),
    # Both front verticals (T5, T6): M = 0.12 Z + 0.085 X, so pure X, Z and M are out of reach.
    ((4, 5), (0, 2, 4)),
    # All four horizontals: X, Y, N are gone.
    ((0, 1, 2, 3), (0, 1, 5)),
])
def test_double_failure_reports_unreachable_dofs(failed, unreachable):
    healthy = np.ones(8, bool)
    healthy[list(failed)] = False
    alloc = heavy.with_health(healthy)
    assert alloc.unreachable_dofs == unreachable
    assert alloc.rank_deficit == np.linalg.matrix_rank(B_HEAVY) - np.linalg.matrix_rank(B_HEAVY[:, healthy])
    # A reachable wrench is still tracked exactly.
    tau = B_HEAVY[:, healthy] @ np.linspace(-4, 4, healthy.sum())
    np.testing.assert_allclose(alloc.allocate(tau).wrench_achieved, tau, atol=1e-9)


def test_negligible_column_is_not_a_thruster():
    """A thruster whose column is below the rank cutoff neither spans its DOF nor fakes delivery when it
    is the only one left free (the cutoff is absolute, not relative to each subset)."""
    alloc = ThrusterAllocator([[1.0, 0.0], [0.0, 1e-12]], [-1, -1], [1, 1])
    assert alloc.unreachable_dofs == (1,) and alloc.rank_deficit == 1
    r = alloc.allocate([2.0, 0.0])
    assert r.group_scale[0] == pytest.approx(0.5) and r.forces_N[0] == 1.0


def test_all_failed():
    alloc = heavy.with_health(np.zeros(8, bool))
    assert alloc.unreachable_dofs == tuple(range(6)) and alloc.rank_deficit == 6
    r = alloc.allocate(np.ones(6))
    # Nothing is reachable: the projected request is 0 and "fully delivered"; the loss shows in unallocated.
    assert (r.forces_N == 0).all() and (r.wrench_unallocated == 1).all() and (r.group_scale == 1).all()


# --- references: bounded least squares and the LP optimum -------------------------------------------

def random_taus(count, seed):
    rng = np.random.default_rng(seed)
    return rng.normal(size=(count, 6)) * [60, 60, 60, 8, 8, 2] * rng.uniform(0.3, 3, (count, 1))


def test_lsq_linear_feasible_requests_are_delivered(record_property):
    """Requests B f with f near the corners of the box, kept when bounded least squares reaches 1.05 tau
    exactly and the pseudo-inverse does not fit: the single-group allocator delivers every one exactly
    (seed 5: 72 such cases of 100, all delivered). With the two priority groups about a fifth are not
    delivered in full (group 1 alone, lower groups at zero, can be infeasible): reported, not asserted."""
    rng = np.random.default_rng(5)
    P = np.linalg.pinv(B_HEAVY)
    cases, two_group_short = 0, 0
    for _ in range(100):
        tau = B_HEAVY @ (np.where(rng.random(8) < 0.5, F_MIN, F_MAX) * rng.uniform(0.6, 0.95, 8))
        ref = lsq_linear(B_HEAVY, 1.05 * tau, bounds=(F_MIN, F_MAX), method="bvls")
        f_pinv = P @ tau
        pinv_fits = ((f_pinv > F_MIN) & (f_pinv < F_MAX)).all()
        if np.linalg.norm(ref.fun) > 1e-9 * (1 + np.linalg.norm(tau)) or pinv_fits:
            continue
        cases += 1
        r = heavy_single.allocate(tau)
        assert r.group_scale[0] == 1.0 and r.saturated.any()
        np.testing.assert_allclose(r.wrench_achieved, tau, atol=1e-8)
        two_group_short += int(heavy.allocate(tau).group_scale.min() < 1)
    record_property("two_group_not_full_fraction", float(two_group_short / cases))
    print(f"lsq-feasible saturated cases: {cases}; two-group allocator short on {two_group_short}")
    assert cases > 50


def test_single_group_vs_lp_optimum(record_property):
    """Greedy alpha <= LP optimum always. On this layout the measured ratio is 1.0 in every one of 1300
    random cases (min 1 - 1e-13); we assert mean > 0.99 and min > 0.98."""
    ratios = []
    for tau in random_taus(200, seed=2):
        best = lp_max_alpha(B_HEAVY, F_MIN, F_MAX, tau)
        ours = heavy_single.allocate(tau).group_scale[0]
        assert ours <= best + 1e-7
        if best > 1e-9:
            ratios.append(ours / best)
    ratios = np.array(ratios)
    record_property("greedy_over_lp_mean", float(ratios.mean()))
    print(f"heavy: greedy/LP alpha mean {ratios.mean():.6f}, min {ratios.min():.6f}")
    assert ratios.mean() > 0.99 and ratios.min() > 0.98


def test_random_geometry_vs_lp_optimum(record_property):
    """Less structured 6x10 geometries show the greedy shortfall: measured mean 0.9991, min 0.955 over these
    160 cases (0.9985 / 0.87 over 400 cases of another seed). Asserted: never above the LP, mean > 0.98."""
    rng = np.random.default_rng(3)
    ratios = []
    for _ in range(20):
        B = rng.normal(size=(6, 10))
        lo, hi = -rng.uniform(0.5, 2, 10), rng.uniform(0.5, 2, 10)
        alloc = ThrusterAllocator(B, lo, hi)
        for tau in rng.normal(size=(8, 6)) * 3:
            best = lp_max_alpha(B, lo, hi, tau)
            ours = alloc.allocate(tau).group_scale[0]
            assert ours <= best + 1e-7
            if best > 1e-9:
                ratios.append(ours / best)
    ratios = np.array(ratios)
    record_property("greedy_over_lp_mean_random", float(ratios.mean()))
    print(f"random 6x10: greedy/LP alpha mean {ratios.mean():.6f}, min {ratios.min():.6f}")
    assert ratios.mean() > 0.98


def test_second_group_vs_lp_given_first():
    """Lexicographic check: with group 1 held at our alpha_1, our alpha_2 never beats the LP."""
    for tau in random_taus(60, seed=4):
        r = heavy.allocate(tau)
        d1, d2 = np.zeros(6), np.zeros(6)
        d1[list(GROUPS[0])], d2[list(GROUPS[1])] = tau[list(GROUPS[0])], tau[list(GROUPS[1])]
        assert r.group_scale[0] <= lp_max_alpha(B_HEAVY, F_MIN, F_MAX, d1) + 1e-7
        assert r.group_scale[1] <= lp_max_alpha(B_HEAVY, F_MIN, F_MAX, d2, r.group_scale[0] * d1) + 1e-7


# --- baselines --------------------------------------------------------------------------------------

def test_pseudo_inverse_baseline_clips():
    base = PseudoInverseAllocator(B_HEAVY, F_MIN, F_MAX, priority_groups=GROUPS)
    tau = np.array([150.0, 0, 0, 0, 0, 0])
    r = base.allocate(tau)
    raw = np.linalg.pinv(B_HEAVY) @ tau  # the verticals must cancel the pitch moment of the horizontals
    np.testing.assert_allclose(r.forces_N, np.clip(raw, F_MIN, F_MAX), atol=1e-12)
    np.testing.assert_array_equal(r.saturated, (raw <= F_MIN) | (raw >= F_MAX))
    assert r.saturated[:4].all() and not r.saturated[4:].any()
    assert abs(r.wrench_achieved[4]) > 0.1  # clipping the horizontals leaves a parasitic pitch moment
    ours = heavy.allocate(tau)
    assert abs(ours.wrench_achieved[4]) < 1e-9 and ours.wrench_achieved[0] > r.wrench_achieved[0] - 1e-9
    small = np.array([5.0, 1, 2, 0, 0, 0])
    np.testing.assert_allclose(base.allocate(small).wrench_achieved, small, atol=1e-9)


def test_wrench_box():
    box = WrenchBoxAllocator([107, 13, 40, 27, 267, 0])
    r = box.allocate([200, -5, -50, 0, 1, 3])
    np.testing.assert_array_equal(r.forces_N, [107, -5, -40, 0, 1, 0])
    np.testing.assert_array_equal(r.wrench_achieved, r.forces_N)
    np.testing.assert_array_equal(r.wrench_unallocated, [93, 0, -10, 0, 0, 3])
    np.testing.assert_array_equal(r.saturated, [True, False, True, False, False, True])
    np.testing.assert_allclose(r.group_scale, [107 / 200, 1, 0.8, 1, 1, 0])
    assert box.unreachable_dofs == (5,) and box.rank_deficit == 1
    with pytest.raises(ValueError):
        WrenchBoxAllocator([1, -1])
