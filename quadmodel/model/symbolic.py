"""Chapter 3 and 6 in SymPy: frames, rigid-body equations, forces, linearisation at hover.

Everything here is symbolic; `quadmodel.model.linear` evaluates the Jacobians numerically and is
tested equal to the scalar equations 7.2-7.20. Symbols follow the report: Euler angles
``phi, theta, psi`` (3-2-1, eq. 2.1.1), body velocities ``v1, v2, v3``, body rates
``w_phi, w_theta, w_psi`` and their derivatives ``wd_*`` (the extra states of eq. 7.14).
"""

from __future__ import annotations

import sympy as sp

from quadmodel.memo import memo

__all__ = ["STATES", "INPUTS", "PARAMETER_SYMBOLS", "C_x", "C_y", "C_z", "bC_e", "eC_b",
           "bH_e", "eH_b", "printed_bC_e", "printed_bH_e", "printed_eH_b",
           "angular_acceleration", "translational_acceleration", "thrust_polynomial",
           "F_rot", "F_g", "F_tot", "rotor_torques", "rate_dynamics", "state_equations",
           "HOVER", "jacobians", "small_angle"]

phi, theta, psi = sp.symbols("phi theta psi", real=True)
phi_d, theta_d, psi_d = sp.symbols(r"\dot{\phi} \dot{\theta} \dot{\psi}", real=True)
x, y, z = sp.symbols("x y z", real=True)
v1, v2, v3 = sp.symbols("v_1 v_2 v_3", real=True)
w_phi, w_theta, w_psi = sp.symbols(r"\omega_\phi \omega_\theta \omega_\psi", real=True)
wd_phi, wd_theta, wd_psi = sp.symbols(r"\dot{\omega}_\phi \dot{\omega}_\theta \dot{\omega}_\psi",
                                      real=True)
S_phi, S_theta, S_psi, S_col, F_z = sp.symbols(r"S_\phi S_\theta S_\psi S_{col} F_z", real=True)
m, g, I_f = sp.symbols("m g I_f", real=True)
b0_phi, a1_phi, a0_phi = sp.symbols(r"b_{0\phi} a_{1\phi} a_{0\phi}", real=True)
b0_theta, a1_theta, a0_theta = sp.symbols(r"b_{0\theta} a_{1\theta} a_{0\theta}", real=True)
b0_psi, a1_psi, a0_psi = sp.symbols(r"b_{0\psi} a_{1\psi} a_{0\psi}", real=True)
c0, c1, c2, c3 = sp.symbols("c_0 c_1 c_2 c_3", real=True)

#: State vector of eq. 7.14, input vector [S_phi, S_theta, F_z, S_psi], outputs of eq. 7.25.
STATES = (x, y, z, phi, theta, psi, v1, v2, v3, w_phi, w_theta, w_psi, wd_phi, wd_theta, wd_psi)
INPUTS = (S_phi, S_theta, F_z, S_psi)

#: Map from the symbols above to `quadmodel.model.parameters.Parameters` field names.
PARAMETER_SYMBOLS = {
    m: "m", g: "g", I_f: "If",
    b0_phi: "b0_phi", a1_phi: "a1_phi", a0_phi: "a0_phi",
    b0_theta: "b0_theta", a1_theta: "a1_theta", a0_theta: "a0_theta",
    b0_psi: "b0_psi", a1_psi: "a1_psi", a0_psi: "a0_psi",
    c0: "c0", c1: "c1", c2: "c2", c3: "c3",
}


# --- 3.2.1 Transformation matrices -------------------------------------------------------

def C_x(a: sp.Expr = phi) -> sp.Matrix:
    """Rotation about x, eq. 3.1."""
    return sp.Matrix([[1, 0, 0], [0, sp.cos(a), sp.sin(a)], [0, -sp.sin(a), sp.cos(a)]])


def C_y(a: sp.Expr = theta) -> sp.Matrix:
    """Rotation about y, eq. 3.2."""
    return sp.Matrix([[sp.cos(a), 0, -sp.sin(a)], [0, 1, 0], [sp.sin(a), 0, sp.cos(a)]])


def C_z(a: sp.Expr = psi) -> sp.Matrix:
    """Rotation about z, eq. 3.3."""
    return sp.Matrix([[sp.cos(a), sp.sin(a), 0], [-sp.sin(a), sp.cos(a), 0], [0, 0, 1]])


def bC_e() -> sp.Matrix:
    """Earth-to-body direction cosine matrix ``C_x(phi) C_y(theta) C_z(psi)``, eq. 3.4."""
    return C_x(phi) * C_y(theta) * C_z(psi)


def eC_b() -> sp.Matrix:
    """Body-to-earth rotation, the transpose of `bC_e` (eq. 3.5-3.6)."""
    return bC_e().T


@memo(None)
def bH_e() -> sp.ImmutableMatrix:
    """Euler rates to body rates, ``b_omega = bH_e(Theta) Theta_dot``, built as eq. 3.7 does.

    ``b_omega = [phi_d, 0, 0] + C_x(phi) ([0, theta_d, 0] + C_y(theta) [0, 0, psi_d])``;
    the matrix is the Jacobian of that vector with respect to the Euler rates.
    """
    rates = sp.Matrix([phi_d, theta_d, psi_d])
    b_omega = (sp.Matrix([phi_d, 0, 0])
               + C_x(phi) * (sp.Matrix([0, theta_d, 0]) + C_y(theta) * sp.Matrix([0, 0, psi_d])))
    return sp.ImmutableMatrix(sp.simplify(b_omega.jacobian(rates)))


@memo(None)
def eH_b() -> sp.ImmutableMatrix:
    """Body rates to Euler rates, ``bH_e^-1``, eq. 3.8 (singular at theta = +-pi/2)."""
    return sp.ImmutableMatrix(sp.simplify(bH_e().inv()))


# The matrices exactly as printed, for the checks in notebook 03 (c = cos, s = sin, t = tan).
_c, _s, _t = sp.cos, sp.sin, sp.tan


def printed_bC_e() -> sp.Matrix:
    """eq. 3.4 as printed (element (2,1) reads ``s(phi) s(theta) s(psi)``)."""
    return sp.Matrix([
        [_c(theta) * _c(psi), _c(theta) * _s(psi), -_s(theta)],
        [-_c(phi) * _s(psi) + _s(phi) * _s(theta) * _s(psi),
         _c(phi) * _c(psi) + _s(phi) * _s(theta) * _s(psi), _s(phi) * _c(theta)],
        [_s(phi) * _s(psi) + _c(phi) * _s(theta) * _c(psi),
         -_s(phi) * _c(psi) + _c(phi) * _s(theta) * _s(psi), _c(phi) * _c(theta)],
    ])


def printed_bH_e() -> sp.Matrix:
    """eq. 3.7 as printed."""
    return sp.Matrix([[1, 0, -_s(theta)],
                      [0, _c(phi), _s(phi) * _c(theta)],
                      [0, -_s(phi), _c(phi) * _c(theta)]])


def printed_eH_b() -> sp.Matrix:
    """eq. 3.8 as printed."""
    return sp.Matrix([[1, _t(theta) * _s(phi), _t(theta) * _c(phi)],
                      [0, _c(phi), -_s(phi)],
                      [0, _s(phi) / _c(theta), _c(phi) / _c(theta)]])


# --- 3.2.2-3.2.3 Rigid body ---------------------------------------------------------------

def angular_acceleration(J: sp.Matrix, tau: sp.Matrix, omega: sp.Matrix) -> sp.Matrix:
    """``b_omega_dot = J^-1 (b_tau - b_omega x J b_omega)``, eq. 3.17."""
    return J.inv() * (tau - omega.cross(J * omega))


def translational_acceleration(F: sp.Matrix, omega: sp.Matrix, v: sp.Matrix,
                               mass: sp.Expr = m) -> sp.Matrix:
    """``b_v_dot = b_F / m - b_omega x b_v``, eq. 3.23."""
    return F / mass - omega.cross(v)


# --- 3.3 Forces and torques ----------------------------------------------------------------

def thrust_polynomial(s: sp.Expr = S_col) -> sp.Expr:
    """Upward rotor thrust [N] as a function of the collective stick, eq. A.4."""
    return c3 * s**3 + c2 * s**2 + c1 * s + c0


def F_rot(s: sp.Expr = S_col) -> sp.Matrix:
    """Rotor force in the body frame, eq. 3.26 (body z points down, so thrust is negative)."""
    return sp.Matrix([0, 0, -thrust_polynomial(s)])


def F_g() -> sp.Matrix:
    """Gravity in the body frame, ``bC_e [0, 0, g] m``, eq. 3.25."""
    return bC_e() * sp.Matrix([0, 0, g]) * m


def F_tot(rotor: sp.Matrix) -> sp.Matrix:
    """Total body force with the induced-inflow emulation ``I_f v3``, eq. 3.27."""
    return rotor + F_g() + sp.Matrix([0, 0, I_f * v3])


def rotor_torques() -> dict[str, sp.Expr]:
    """Torques from rotor lifts and gyro effects, eq. 3.28-3.35 (for display in ch. 3)."""
    F1, F2, F3, F4, l, J_r = sp.symbols("F_1 F_2 F_3 F_4 l J_r", real=True)
    t1, t2, t3, t4 = sp.symbols(r"\tau_1 \tau_2 \tau_3 \tau_4", real=True)
    O1, O2, O3, O4 = sp.symbols(r"\Omega_1 \Omega_2 \Omega_3 \Omega_4", real=True)
    wx, wy = sp.symbols(r"\omega_x \omega_y", real=True)
    tau_x = (-F2 + F4) * l                                   # eq. 3.31
    tau_y = (F1 - F3) * l                                    # eq. 3.32
    tau_z = -t1 + t2 - t3 + t4                               # eq. 3.33
    gyro_x = J_r * wy * (O1 + O3 - O2 - O4)                  # eq. 3.34
    gyro_y = J_r * wx * (O2 + O4 - O1 - O3)                  # eq. 3.35
    return {"tau_tot_x": tau_x + gyro_x, "tau_tot_y": tau_y + gyro_y,  # eq. 3.28-3.29
            "tau_tot_z": tau_z}                                        # eq. 3.30


# --- 3.4 Revised structure and chapter 6 linearisation --------------------------------------

def rate_dynamics() -> sp.Matrix:
    """Derivatives of ``[w, wd]`` for the three stick-to-rate transfer functions.

    ``b0 / (s^2 + a1 s + a0)`` in the states of eq. 7.14: ``w_dot = wd`` and
    ``wd_dot = -a1 wd - a0 w + b0 S`` (eq. 7.18-7.20). This replaces eq. 3.17 (ch. 3.4).
    """
    return sp.Matrix([
        wd_phi, wd_theta, wd_psi,
        -a1_phi * wd_phi - a0_phi * w_phi + b0_phi * S_phi,
        -a1_theta * wd_theta - a0_theta * w_theta + b0_theta * S_theta,
        -a1_psi * wd_psi - a0_psi * w_psi + b0_psi * S_psi,
    ])


@memo(None)
def state_equations(collective: str = "F_z") -> sp.Matrix:
    """Right-hand side ``f(x, u)`` of the revised nonlinear model (ch. 3.4), 15 states.

    ``collective="F_z"`` uses ``F_z = F_rot + m g`` as the collective input (eq. 6.20-6.21),
    so that the rotor force is ``[0, 0, F_z - m g]``; ``collective="S_col"`` uses the stick
    through the thrust polynomial of eq. 3.26.
    """
    if collective == "F_z":
        rotor = sp.Matrix([0, 0, F_z - m * g])
    elif collective == "S_col":
        rotor = F_rot(S_col)
    else:
        raise ValueError(f"collective must be 'F_z' or 'S_col', got {collective!r}")
    v = sp.Matrix([v1, v2, v3])
    omega = sp.Matrix([w_phi, w_theta, w_psi])
    p_dot = eC_b() * v                                          # eq. 3.19 / 6.6
    Theta_dot = eH_b() * omega                                  # eq. 3.9 / 6.7
    v_dot = translational_acceleration(F_tot(rotor), omega, v)  # eq. 3.23, 3.27
    return sp.Matrix.vstack(p_dot, Theta_dot, v_dot, rate_dynamics())


HOVER = {s: 0 for s in STATES}  # eq. 6.3-6.5: angles, rates and velocities zero.


@memo(None)
def jacobians() -> tuple[sp.Matrix, sp.Matrix]:
    """``(A, B) = (df/dx, df/du)`` at hover (eq. 6.3-6.5) with ``F_z = 0`` (eq. 6.21)."""
    f = state_equations("F_z")
    at = {**HOVER, **{u: 0 for u in INPUTS}}
    A = f.jacobian(sp.Matrix(STATES)).subs(at)
    B = f.jacobian(sp.Matrix(INPUTS)).subs(at)
    return sp.simplify(A), sp.simplify(B)


def small_angle(expr: sp.Expr | sp.Matrix, order: int = 1) -> sp.Expr | sp.Matrix:
    """The report's small-angle rule: ``sin a -> a``, ``tan a -> a``, ``cos a -> 1`` (ch. 6.3).

    With ``order=1`` products of two or more small quantities are then dropped too, as the
    last step of eq. 6.8 and 6.10 does; ``order=None`` keeps them (the middle step).
    """
    small = [phi, theta, psi]
    rule = {}
    for a in small:
        rule[sp.sin(a)] = a
        rule[sp.tan(a)] = a
        rule[sp.cos(a)] = 1
    out = expr.subs(rule)
    if order is None:
        return sp.expand(out)
    eps = sp.Symbol("epsilon")
    scaled = out.subs({a: eps * a for a in small}, simultaneous=True)
    if isinstance(scaled, sp.MatrixBase):
        return scaled.applyfunc(lambda e: sp.series(e, eps, 0, order + 1).removeO().subs(eps, 1))
    return sp.series(scaled, eps, 0, order + 1).removeO().subs(eps, 1)
