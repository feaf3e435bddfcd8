import numpy as np
import pytest
import sympy as sp

from quadmodel.model import linear, symbolic as s
from quadmodel.model.parameters import Parameters


def zero(M):
    return sp.simplify(M) == sp.zeros(*M.shape)


@pytest.mark.slow
def test_direction_cosine_matrix_is_orthonormal():
    C = s.bC_e()
    assert zero(C * C.T - sp.eye(3))
    assert sp.simplify(C.det()) == 1


def test_eH_b_is_the_inverse_of_bH_e_and_equals_eq_3_8():
    assert zero(s.eH_b() * s.bH_e() - sp.eye(3))
    assert zero(s.eH_b() - s.printed_eH_b())
    assert zero(s.bH_e() - s.printed_bH_e())


def test_printed_eq_3_4_differs_only_in_element_2_1():
    diff = (s.bC_e() - s.printed_bC_e()).applyfunc(sp.simplify)
    nonzero = [(i, j) for i in range(3) for j in range(3) if diff[i, j] != 0]
    assert nonzero == [(1, 0)]
    # The derived element has cos(psi) where the print has sin(psi).
    assert sp.simplify(s.bC_e()[1, 0] - (-sp.cos(s.phi) * sp.sin(s.psi)
                                         + sp.sin(s.phi) * sp.sin(s.theta) * sp.cos(s.psi))) == 0


def test_small_angle_rule_gives_eq_6_8_and_6_10():
    eC = s.small_angle(s.eC_b())
    assert eC == sp.Matrix([[1, -s.psi, s.theta], [s.psi, 1, -s.phi], [-s.theta, s.phi, 1]])
    H = s.small_angle(s.eH_b())
    assert H == sp.Matrix([[1, 0, s.theta], [0, 1, -s.phi], [0, s.phi, 1]])


def test_sympy_jacobian_equals_the_scalar_equations_of_ch_7():
    for p in (Parameters(), Parameters().replace(m=0.62, If=-0.3, g=9.81, a1_psi=30.0)):
        A, B = linear.from_symbolic(p)
        sys = linear.continuous(p)
        np.testing.assert_allclose(A, sys.A, rtol=1e-14, atol=0)
        np.testing.assert_allclose(B, sys.B, rtol=1e-14, atol=0)


def test_gyro_torques_vanish_at_equal_rotor_speeds():
    t = s.rotor_torques()
    O = sp.symbols(r"\Omega_1 \Omega_2 \Omega_3 \Omega_4", real=True)
    equal = {o: sp.Symbol("Omega") for o in O}
    F = sp.symbols("F_1 F_2 F_3 F_4", real=True)
    hover = {**equal, **{f: sp.Symbol("F") for f in F}}
    assert sp.simplify(t["tau_tot_x"].subs(hover)) == 0
    assert sp.simplify(t["tau_tot_y"].subs(hover)) == 0
