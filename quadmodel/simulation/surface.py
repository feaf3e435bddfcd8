"""The surface below a landing vehicle: the ground load on each rotor over the pad or the
floor, and the skids' contact (touchdown on the pad, a crash on the floor or the pad's edge).

`landing_campaign` flies with it; see its docstring for how the pieces fit. Geometry from
`quadmodel.model.ground_effect` (`rotor_geometry`: rotors 1-4 on +x_b, +y_b, -x_b, -y_b,
eq. 3.31-3.32; the landing surface a disc at the platform's height); the skids' centre lies
`Parameters.skid_drop` below the body origin along z_b. The ground load is
`disturbances.GroundLoad` (thrust ratio, edge moments, turbulence growth
`Parameters.ge_turbulence` by ``1 + g (k - 1) / (k_R - 1)``, k_R the ratio at one rotor
radius). Earth z down, metres, 3-2-1 Euler angles.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadmodel.control.frames import body_from_earth
from quadmodel.model import ground_effect
from quadmodel.model.parameters import Parameters
from quadmodel.simulation import disturbances

__all__ = ["LIFT_OFF", "body_axes", "earth_velocity", "Pose", "Surface", "rest_on_pad"]


def body_axes(x):
    """The body x, y, z axes in the earth frame (the rows of bC_e, eq. 3.4), each
    ``(B, 3)``: what the hubs and the skids are placed with."""
    bCe = body_from_earth(x[:, 3], x[:, 4], x[:, 5])
    return bCe[:, 0], bCe[:, 1], bCe[:, 2]


def earth_velocity(x):
    """Earth-frame velocity ``eC_b v`` ``(B, 3)`` of the body velocities ``v1, v2, v3``."""
    return np.einsum("bji,bj->bi", body_from_earth(x[:, 3], x[:, 4], x[:, 5]), x[:, 6:9])


class Surface:
    """The surface below a batch of vehicles for ground-effect `model` (`ground_effect.MODELS`
    or "none") and the geometry of `p`: `pose` places hubs and skids from the state, `load`
    gives the `disturbances.GroundLoad` of a pose, `contact` its touchdowns and crashes."""

    def __init__(self, p: Parameters, model: str):
        self.geo = ground_effect.rotor_geometry(p)
        self.model, self.drop, self.gain = model, p.skid_drop, p.ge_turbulence
        # The turbulence grows with the ground effect, by 1 + ge_turbulence at one rotor
        # radius of clearance (`Parameters.ge_turbulence`).
        self.k_ref = float(self._ratio(np.array([self.geo.R]))[0])

    def _ratio(self, clearance):
        g = self.geo
        if self.model == "cheeseman_bennett":
            return ground_effect.cheeseman_bennett(clearance, g.R)
        return ground_effect.sanchez_cuevas(clearance, g.R, g.d, g.b, g.K_b)

    def pose(self, x, pad_xy) -> "Pose":
        """Hubs, skid centre and what lies below them, from the true state ``(B, 15)``."""
        g = self.geo
        ex, ey, ez = body_axes(x)
        P = x[:, :3]
        # Rotors 1-4 on +x_b, +y_b, -x_b, -y_b (eq. 3.31-3.32; `ground_effect.rotor_positions`).
        hubs = np.stack([P + g.l * ex, P + g.l * ey, P - g.l * ex, P - g.l * ey], axis=1)
        hub_off = np.hypot(hubs[..., 0] - pad_xy[:, None, 0], hubs[..., 1] - pad_xy[:, None, 1])
        skid = P + self.drop * ez
        off = np.hypot(skid[:, 0] - pad_xy[:, 0], skid[:, 1] - pad_xy[:, 1])
        return Pose(hubs, hub_off, skid, off)

    def load(self, pose: "Pose", active) -> disturbances.GroundLoad:
        B = active.size
        if self.model == "none":
            one = np.ones(B)
            return disturbances.GroundLoad(one, np.zeros(B), np.zeros(B), one)
        g = self.geo
        below = np.where(pose.hub_off <= g.surface_radius, g.surface_height, 0.0)
        clearance = -pose.hubs[..., 2] - below
        # A run that has touched down is no longer flown: out of ground effect there.
        clearance = np.where(active[:, None], np.maximum(clearance, 1e-3), 1e3)
        k = self._ratio(clearance)
        thrust = k.mean(axis=1)
        turbulence = 1.0 + self.gain * (thrust - 1.0) / (self.k_ref - 1.0)
        return disturbances.GroundLoad(thrust, k[:, 3] - k[:, 1], k[:, 0] - k[:, 2],
                                       turbulence)

    def contact(self, pose: "Pose"):
        """``(touch, crash)`` per run: the skids' centre on the pad, and floor or pad-edge
        contact (a crash)."""
        g = self.geo
        over = pose.skid_off <= g.surface_radius
        height = -pose.skid[:, 2]
        touch = over & (height <= g.surface_height)
        edge = ((np.abs(pose.hub_off - g.surface_radius) <= g.R)
                & (-pose.hubs[..., 2] <= g.surface_height))
        crash = (~over & (height <= 0.0)) | edge.any(axis=1)
        return touch & ~crash, crash


@dataclass(frozen=True)
class Pose:
    hubs: np.ndarray
    hub_off: np.ndarray
    skid: np.ndarray
    skid_off: np.ndarray


#: [m] A take-off has left the pad once the skids are this far above it (true state).
LIFT_OFF = 0.01


def rest_on_pad(x, resting, z_pad, pad_x, pad_y, pad_vx, pad_vy) -> None:
    """The pad carries a vehicle that has not lifted off yet (take-off): where `resting`,
    the state is put back on the pad's top (`z_pad`, body origin), moving with it, with no
    vertical speed. Only a thrust above the weight lifts it; a sinking integration is the
    pad's reaction (a one-sided contact, in place on `x`)."""
    if not resting.any():
        return
    psi = x[resting, 5]
    vx, vy = pad_vx[resting], pad_vy[resting]
    x[resting, 0], x[resting, 1], x[resting, 2] = pad_x[resting], pad_y[resting], z_pad
    # Body-frame velocity of the pad's motion at the vehicle's yaw (level on the pad).
    x[resting, 6] = np.cos(psi) * vx + np.sin(psi) * vy
    x[resting, 7] = -np.sin(psi) * vx + np.cos(psi) * vy
    x[resting, 8] = 0.0
