"""Chapter 6 claims of docs/thesis-claims.md: the parametric (sensitivity) study.

The thesis's settings: CONCIC III, +20 % per parameter, 10-degree steps on both axles, 2 s,
the sixth-order model (6.24)-(6.30). concic reads the steps in counter phase (a turn; see
concic.analysis.sensitivity); the front-only reading is checked beside it where the verdict
depends on it. Steady states are held to the closed-form steady turn of the 2-DOF model
(roll adds nothing to the plane steady state: p = p' = 0), written here from equations.md:

    Omega = V (delta_f - delta_r) / (L (1 + A_s V^2)),   A_s = M (b C_r - a C_f) / (L^2 C_f C_r)
    V_w   = V delta_r + b Omega - M V^2 a Omega / (L C_r)      (rear slip = F_r / C_r)
    phi   = M_s h V Omega / (M_s g h - K_phi)                  ((4.43) at steady state)
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest

from concic.analysis.sensitivity import PARAMETER_NAMES, PARAMETERS, run_study
from concic.dynamics.linear import linear6, steer_map
from concic.vehicles import PRESETS

V3 = PRESETS["concic3"]
G = 9.81
J = {p: i for i, p in enumerate(PARAMETER_NAMES)}
VW, OM, P, PHI = 0, 1, 2, 3
ROLL = ("M_s", "I_x", "K_phi", "D_phi", "h")
STEP = math.radians(10.0)


@cache
def study(mode: str = "counter", horizon_s: float = 2.0):
    return run_study(V3, steer_mode=mode, horizon_s=horizon_s, n_samples=801)


def steady_turn(values: dict, delta_f: float, delta_r: float) -> np.ndarray:
    """[V_w, Omega, phi] of the steady turn from the parameter values (closed form above)."""
    m, ms, a, b, h, v = (values[k] for k in ("M", "M_s", "a", "b", "h", "V"))
    cf, cr, k_phi = values["C_f"], values["C_r"], values["K_phi"]
    wb = a + b
    a_s = m * (b * cr - a * cf) / (wb**2 * cf * cr)
    omega = v * (delta_f - delta_r) / (wb * (1.0 + a_s * v * v))
    v_w = v * delta_r + b * omega - m * v * v * a * omega / (wb * cr)
    phi = ms * h * v * omega / (ms * G * h - k_phi)
    return np.array([v_w, omega, phi])


def nominal_values(speed: float = 1.0) -> dict:
    out = {p: (getattr(V3, f) if f else speed) for p, f in PARAMETERS.items()}
    out.update(M=V3.mass_kg)
    return out


def closed_form_log_sensitivity(name: str, mode: str) -> np.ndarray:
    """d[V_w, Omega, phi]/d ln(alpha) of the steady turn, central differences of the closed form."""
    d_f, d_r = STEP * steer_map(mode)[:, 0]
    base, h = nominal_values(), 1e-6
    hi, lo = dict(base), dict(base)
    hi[name] *= math.exp(h)
    lo[name] *= math.exp(-h)
    return (steady_turn(hi, d_f, d_r) - steady_turn(lo, d_f, d_r)) / (2 * h)


@pytest.mark.parametrize("mode", ["counter", "front"])
def test_transients_die_out_by_about_1_3_s(mode):
    """Line 2561: "all transient parts of the responses of the original system die out after
    almost 1.3 second". The slowest mode of the sixth-order model (the roll pair, its decay
    rate from numpy's eigenvalues of linear6) has decayed to < 1 % by 1.3 s, and every state
    of the step response is within 2 % of its peak of its final value from 1.3 s on."""
    a_mat, _ = linear6(V3, 1.0)
    slowest = np.min(-np.linalg.eigvals(a_mat).real)
    assert math.exp(-slowest * 1.3) < 0.01
    s = study(mode)
    late = s.time_s >= 1.3
    for i in (VW, OM, P, PHI):
        x = s.nominal[:, i]
        assert np.max(np.abs(x[late] - x[-1])) <= 0.02 * np.max(np.abs(x)), i
    # not trivially: before 0.3 s the yaw rate is still far from its final value
    assert (
        np.abs(s.nominal[s.time_s <= 0.3, OM] - s.nominal[-1, OM]).max() > 0.3 * s.nominal[-1, OM]
    )


@pytest.mark.parametrize("mode", ["counter", "front"])
def test_steady_state_changes_are_the_closed_form_turn(mode):
    """The steady-state parts of figs 6.3-6.16: the study's log-sensitivities of V_w, Omega
    and phi at 8 s equal the closed-form steady turn's, for all twelve parameters. Then the
    thesis's steady-state statements, read on those numbers:
    * line 2573 (fig 6.3): "any increase in mass decreases the steady-state lateral velocity"
    * line 2580 (fig 6.5): I_x has "no effect on the steady-state values"; I_z and D_phi alike
    * line 2600 (figs 6.8-6.9): C_f and C_r act on the steady yaw rate with opposite signs
    * line 2617 (figs 6.13-6.14): "any increase on a or b reduces the steady-state value of
      yaw rate"; line 2629 (fig 6.16): a speed increase "considerably increases yaw rate"."""
    s = study(mode, 8.0)
    scale = np.abs(s.nominal[-1, [VW, OM, PHI]])
    for name in PARAMETER_NAMES:
        got = s.sensitivity[J[name], -1, [VW, OM, PHI]] * s.alpha[J[name]]
        want = closed_form_log_sensitivity(name, mode)
        assert np.all(np.abs(got - want) <= 1e-6 * scale.max() + 1e-5 * scale), name
    mu = {n: s.sensitivity[J[n], -1] * s.alpha[J[n]] for n in PARAMETER_NAMES}
    omega = s.nominal[-1, OM]
    assert mu["M"][VW] < 0.0  # heavier: lower (signed) steady V_w
    for name in ("I_x", "I_z", "D_phi"):
        assert np.all(
            np.abs(mu[name][[VW, OM, PHI]]) <= 1e-9 * np.abs(s.nominal[-1, [VW, OM, PHI]]).max()
        )
    assert mu["C_f"][OM] > 0.0 > mu["C_r"][OM]
    assert mu["a"][OM] < 0.0 and mu["b"][OM] < 0.0
    assert mu["a"][VW] * mu["b"][VW] < 0.0  # "adverse effect on lateral velocity": opposite
    assert mu["V"][OM] == pytest.approx(omega, rel=0.01)  # Omega ~ V: +20 % speed, +20 % yaw


def test_inertia_parameters_roles_in_figs_6_3_to_6_6():
    """Lines 2572-2582. Reproduced: mass has "little effect on transient response of roll"
    (less than any roll parameter); I_z is the inertia parameter that moves the yaw rate most.
    Contradicted in part: I_z's effect on "the other states" is not "very little" in
    proportion: the roll rate, a pure transient (zero at steady state) excited by the yaw
    build-up through the lateral acceleration, changes by a larger fraction (4 %) than the yaw
    rate (0.5 %), whose steady part I_z cannot touch (closed form: no I_z in the steady turn)."""
    for mode in ("counter", "front"):
        eff = study(mode).relative_effect()
        assert eff[J["M"], P] < min(eff[J[p], P] for p in ("M_s", "I_x", "K_phi", "D_phi"))
        assert eff[J["I_z"], OM] > 5.0 * max(eff[J[p], OM] for p in ("M", "M_s", "I_x"))
        assert eff[J["I_z"], P] > eff[J["I_z"], OM]
    assert not np.any(closed_form_log_sensitivity("I_z", "counter"))


def test_inertia_and_stiffness_groups_change_the_motion_equally_and_oppositely():
    """Lines 2590-2592 (fig 6.7), 2606-2609 (fig 6.12) and 2664-2665, CONTRADICTED: the inertia
    group is "mostly influential on transient parts", the stiffness group "very effective on
    the steady-state value of Omega". Every term of (6.17)-(6.19) is linear in [M, M_s, I_x,
    I_z, C_f, C_r, K_phi, D_phi] (M_s g h with M_s), so scaling all eight by 1.2 leaves the
    motion unchanged (re-simulated exactly here with linear6): to first order Delta x of
    alpha_1 is minus that of alpha_2 at every instant, transient and steady alike, and their L2
    measures (6.16) are equal. Neither group moves the steady yaw rate by more than the
    understeer term allows: at 1 m/s A_s V^2 = 2.7e-3, so Omega = V delta / L to that order;
    a +20 % group change moves it by 0.05 %."""
    s = study()
    d1, d2 = s.vector_delta_x("alpha_1"), s.vector_delta_x("alpha_2")
    size = np.abs(s.nominal).max(axis=0) + 1e-300
    assert np.all(np.abs(d1 + d2).max(axis=0) <= 1e-6 * size)
    assert np.allclose(s.l2_measure("alpha_1"), s.l2_measure("alpha_2"), rtol=1e-5)
    # the identity itself, independently: all eight scaled by 1.2, the same step response
    eight = ("M", "M_s", "I_x", "I_z", "C_f", "C_r", "K_phi", "D_phi")
    scaled = V3.replace(**{PARAMETERS[p]: 1.2 * getattr(V3, PARAMETERS[p]) for p in eight})
    for v in (V3, scaled):
        a_mat, b_mat = linear6(v, 1.0)
        x_ss = -np.linalg.solve(a_mat, b_mat @ (STEP * steer_map("counter")[:, 0]))
        if v is V3:
            ref, eig = x_ss, np.sort_complex(np.linalg.eigvals(a_mat))
        else:
            assert x_ss == pytest.approx(ref, rel=1e-9, abs=1e-15)
            assert np.sort_complex(np.linalg.eigvals(a_mat)) == pytest.approx(eig, rel=1e-9)
    # the inertia group does change the steady state (V_w: the mass), as much as the stiffness one
    assert abs(d1[-1, VW]) > 0.5 * abs(s.nominal[-1, VW])
    # the stiffness group's steady yaw change is the understeer term's, not more
    cf, cr = V3.cornering_stiffness_front_n_per_rad, V3.cornering_stiffness_rear_n_per_rad
    a, b, wb = V3.cg_to_front_m, V3.cg_to_rear_m, V3.wheelbase_m
    a_s_v2 = V3.mass_kg * (b * cr - a * cf) / (wb**2 * cf * cr)
    assert a_s_v2 == pytest.approx(2.68e-3, rel=0.01)  # vehicles.md
    s8 = study("counter", 8.0)
    d2_ss = s8.vector_delta_x("alpha_2")[-1, OM] / s8.nominal[-1, OM]
    assert d2_ss == pytest.approx(0.2 * a_s_v2 / (1 + a_s_v2), rel=0.02)


@pytest.mark.parametrize("mode", ["counter", "front"])
def test_geometric_group_is_not_the_most_effective_on_yaw(mode):
    """Lines 2631-2636 (fig 6.17) and 2660-2663, CONTRADICTED: the geometric-kinematic vector
    [a, b, h, V] is "the most effective ... with yaw rate being the most sensitive". Its L2
    measure on Omega is below the inertia (and, equal to it, stiffness) vector's in either
    reading. Why: kinematically Omega = V delta / L, and raising a, b and V together by the
    same fraction leaves V/L unchanged; only the understeer term is left, so the group's first
    order steady yaw change is -A_s V^2 / (1 + A_s V^2) per unit log (closed form), while each
    member alone moves Omega by about its full share (V: +1, a: -a/L, b: -b/L)."""
    s = study(mode)
    assert s.l2_measure("alpha_3")[-1, OM] < s.l2_measure("alpha_1")[-1, OM]
    members = [closed_form_log_sensitivity(p, mode)[1] for p in ("a", "b", "h", "V")]
    omega = steady_turn(nominal_values(), *(STEP * steer_map(mode)[:, 0]))[1]
    cf, cr = V3.cornering_stiffness_front_n_per_rad, V3.cornering_stiffness_rear_n_per_rad
    a, b, wb = V3.cg_to_front_m, V3.cg_to_rear_m, V3.wheelbase_m
    a_s_v2 = V3.mass_kg * (b * cr - a * cf) / (wb**2 * cf * cr)
    assert sum(members) / omega == pytest.approx(-a_s_v2 / (1 + a_s_v2), rel=0.02)
    assert members[3] / omega == pytest.approx(1.0, abs=0.01)
    s8 = study(mode, 8.0)
    group = sum(s8.sensitivity[J[p], -1, OM] * s8.alpha[J[p]] for p in ("a", "b", "h", "V"))
    assert group == pytest.approx(sum(members), rel=0.02)


def test_counter_phase_reading_reorders_the_roll_and_speed_rankings():
    """CONTRADICTED under concic's counter-phase reading of the 10-degree steps, REPRODUCED
    under the front-only one:
    * line 2616 (figs 6.13-6.14): a and b have "little effect on transient part of roll";
      line 2627 (fig 6.16): "the roll motion has been affected very little" by the speed;
      line 2655: "forward speed ... most significant ... with yaw rate being the most
      sensitive mode".
    Counter phase, CONCIC III turns about a point near its CG (2 cm ahead of mid-wheelbase), so
    the steady V_w is nearly zero (V delta_r + b Omega - M V^2 a Omega / (L C_r): 0.4 % of
    V delta, closed form), and any change is large against it; the roll is driven by the
    lateral acceleration V Omega, which counter phase doubles and a, b, V move directly
    (steady phi ~ V Omega). Front only, the thesis's ranking
    holds: the roll parameters lead the roll rate, and the speed moves the yaw rate most."""
    counter, front = study("counter"), study("front")
    vw_ss = steady_turn(nominal_values(), STEP, -STEP)[0]
    assert abs(vw_ss) < 0.01 * 1.0 * STEP  # under 1 % of the crab speed V delta
    assert counter.nominal[-1, VW] == pytest.approx(vw_ss, rel=0.01)
    eff_c, eff_f = counter.relative_effect(), front.relative_effect()
    rank_c, rank_f = counter.ranking(), front.ranking()
    # counter phase: geometry and speed lead the roll rate, ahead of every roll parameter
    assert set(rank_c["roll_rate_radps"][:3]) == {"a", "b", "V"}
    # ...and the speed moves V_w (relatively) far more than the yaw rate
    assert eff_c[J["V"], VW] > 10 * eff_c[J["V"], OM]
    # front only: the roll parameters lead the roll rate, a and b far behind K_phi
    assert set(rank_f["roll_rate_radps"][:4]) == {"K_phi", "I_x", "M_s", "h"}
    assert max(eff_f[J["a"], P], eff_f[J["b"], P]) < 0.5 * eff_f[J["K_phi"], P]
    assert eff_f[J["V"], OM] >= max(eff_f[J["V"], VW], eff_f[J["V"], P])
    assert rank_f["yaw_rate_radps"][0] == "V" and rank_f["lateral_speed_mps"][0] == "V"
    # in both readings the speed moves roll as much as a roll parameter does: steady phi ~ V^2
    for eff in (eff_c, eff_f):
        assert eff[J["V"], P] > min(eff[J[p], P] for p in ROLL)
    assert closed_form_log_sensitivity("V", "front")[2] / steady_turn(nominal_values(), STEP, 0.0)[
        2
    ] == pytest.approx(2.0, abs=0.01)


@pytest.mark.parametrize("mode", ["counter", "front"])
def test_cornering_stiffness_moves_the_roll_transient_more_than_the_yaw_rate(mode):
    """Lines 2597-2599 (figs 6.8-6.9), CONTRADICTED: "the transient part of all state
    variables are sensitive to the changes in C_f and C_r with Omega being the highest". In
    proportion to each state's own size the roll rate changes most, the yaw rate least: the
    yaw rate is mostly its steady, kinematic part (A_s V^2 = 2.7e-3, so a tyre can move it by
    about M V^2 b / (L^2 C_f) = 2.8 % per unit log, closed form), while the roll rate is a pure
    transient driven by the lateral acceleration the tyres build up."""
    eff = study(mode).relative_effect()
    for name in ("C_f", "C_r"):
        assert eff[J[name], P] > 2.0 * eff[J[name], OM], name
    cf = V3.cornering_stiffness_front_n_per_rad
    bound = V3.mass_kg * V3.cg_to_rear_m / (V3.wheelbase_m**2 * cf)
    assert abs(closed_form_log_sensitivity("C_f", mode)[1]) / abs(
        steady_turn(nominal_values(), *(STEP * steer_map(mode)[:, 0]))[1]
    ) == pytest.approx(bound, rel=0.01)
