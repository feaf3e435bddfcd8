"""The plant additions that make the simulator a vehicle: disturbances, latency, drag, dropouts.

Chapter 14's idealised plant hovers about 100 times better than the flights of Table 14.1.
This module adds the physics the flights show, each a `Parameters` field, each **off at its
default** (so `quadmodel.simulation.simulate.simulate` runs the idealised plant's code, with
its numbers bit for bit, unless a field below is set):

1. Coloured disturbances (`dist_sigma_*`, `dist_tau_*`): on each channel
   ``c in (x, y, z, phi, theta, psi)`` a first-order Gauss-Markov process, the stationary
   solution of ``tau_c dd/dt = -d + sigma_c sqrt(2 tau_c) w(t)`` (w white, unit intensity),
   sampled at the controller instants and held over each period (ZOH). Its exact
   discretisation is

       d[k+1] = a d[k] + sigma sqrt(1 - a^2) n[k],   a = exp(-T / tau),   n[k] ~ N(0, 1),

   started stationary, ``d[0] = sigma n[0]``: variance ``sigma^2`` at every sample and
   lag-1 correlation ``a`` (tested). ``x, y, z`` are forces [N] in the earth frame (gusts;
   rotated into the body by ``bC_e``, see `quadmodel.model.nonlinear.rhs`); ``phi, theta,
   psi`` are torques expressed as the stick input that has the same effect [stick units],
   added to the sticks of the attitude transfer functions eq. 4.4-4.6 (the model has no
   inertia: those identified transfer functions lump it with the onboard rate loop), so
   ``omega'' = -a1 omega' - a0 omega + b0 (S + d)``. A Dryden shaping filter is not
   provided: its longitudinal form is this first-order process with ``tau = L / V``.
2. Latency (`delay_samples`, `motor_tau`): the sticks reach the rotors ``N_d`` samples late,
   ``u_applied[k] = u[k - N_d]`` (before the first command arrives the rotors run on it,
   ``u[0]``). Then the motor's first-order lag on the collective,
   ``tau_m dS/dt = S_applied - S`` (exact for the held input; integrated inside the RK4,
   `quadmodel.model.nonlinear.rk4_zoh_effects`). Only the collective lags: the attitude
   transfer functions were identified from stick to body rate in flight (ch. 4) and already
   contain the motors, whereas the thrust polynomial eq. A.4 is static (Appendix A.2).
3. Translational drag (`drag_lin`, `drag_quad`): in the rotor plane, on the air speed
   (still air: the body velocity), ``F_i = -(k_l + k_q sqrt(v1^2 + v2^2)) v_i``, ``i = 1, 2``
   [N]. Along body z the inflow term ``I_f v3`` (eq. 3.27) is already the linear drag.
4. Measurement: the Vicon noise of ``vicon_variance`` as before, plus dropouts at
   `dropout_rate` of mean length `dropout_duration` (ch. 8.1.3): the `Dropouts` model of
   `simulate`, built from these fields (`dropouts_of`).

Seeding: the disturbance of run ``run`` is drawn from
``default_rng(SeedSequence(seed, spawn_key=(run, 2)))`` (the noise uses ``(run,)``, the
dropouts ``(run, 1)``), in blocks of `CHUNK` samples whose length does not change the stream;
all six channels draw, so switching one channel on or off changes no other channel and no
noise. A run's numbers therefore depend on ``(seed, run)`` only: not on its batch, nor on
how an executor splits it (tested).

Speed: the white samples of a block are drawn per run with one generator call, and the
recursion runs compiled over the block (numba, with a numpy fallback); the delay is a ring
buffer and the lag and drag live in the compiled integrator, so nothing runs per run and
sample in Python.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from quadmodel.control.frames import body_from_earth
from quadmodel.model import nonlinear

try:
    import numba
except ImportError:                       # the numpy recursion below is used instead
    numba = None

__all__ = ["CHANNELS", "SIGMA_FIELDS", "TAU_FIELDS", "EFFECT_FIELDS", "CHUNK",
           "DisturbanceError", "active", "gauss_markov_coefficients", "gauss_markov",
           "GaussMarkovStream", "sequence", "delay_of", "dropouts_of", "DisturbedPlant",
           "GroundLoad"]

CHANNELS = ("x", "y", "z", "phi", "theta", "psi")
SIGMA_FIELDS = tuple(f"dist_sigma_{c}" for c in CHANNELS)
TAU_FIELDS = tuple(f"dist_tau_{c}" for c in CHANNELS)
#: The fields that switch a plant addition on when non-zero (dropouts: see `dropouts_of`).
EFFECT_FIELDS = SIGMA_FIELDS + ("delay_samples", "motor_tau", "drag_lin", "drag_quad")
#: Samples of disturbance drawn per block (any value gives the same numbers).
CHUNK = 256
_STREAM = 2                               # spawn_key=(run, 2): see the module docstring


class DisturbanceError(nonlinear.SimulationError):
    """Plant-addition parameters a simulation cannot use (a fractional delay, ...)."""


def _per_run(p, name: str, B: int) -> np.ndarray:
    return np.broadcast_to(np.asarray(getattr(p, name), dtype=float), (B,))


def active(p) -> bool:
    """True if any plant addition of `EFFECT_FIELDS` is on in `p` (a `Parameters` or the
    simulator's per-run stack)."""
    return any(np.any(np.asarray(getattr(p, n)) != 0) for n in EFFECT_FIELDS)


def gauss_markov_coefficients(sigma, tau, T: float) -> tuple[np.ndarray, np.ndarray]:
    """``(a, b)`` of ``d[k+1] = a d[k] + b n[k]``: ``a = exp(-T/tau)``,
    ``b = sigma sqrt(1 - a^2)`` (written with expm1 so that ``tau >> T`` keeps its digits)."""
    sigma, tau = np.asarray(sigma, dtype=float), np.asarray(tau, dtype=float)
    return np.exp(-T / tau), sigma * np.sqrt(-np.expm1(-2.0 * T / tau))


def _recursion(w, a, b, sigma, d, start):
    # d (B, 6) holds the previous sample (ignored where start: the stationary first draw).
    B, n, C = w.shape
    out = np.empty_like(w)
    for r in range(B):
        for c in range(C):
            prev = d[r, c]
            for i in range(n):
                if start and i == 0:
                    prev = sigma[r, c] * w[r, 0, c]
                else:
                    prev = a[r, c] * prev + b[r, c] * w[r, i, c]
                out[r, i, c] = prev
            d[r, c] = prev
    return out


def _recursion_numpy(w, a, b, sigma, d, start):
    out = np.empty_like(w)
    prev = d.copy()
    for i in range(w.shape[1]):
        prev = sigma * w[:, 0] if (start and i == 0) else a * prev + b * w[:, i]
        out[:, i] = prev
    d[:] = prev
    return out


_recursion_compiled = (numba.njit(cache=True, nogil=True)(_recursion) if numba is not None
                       else None)


def gauss_markov(w: np.ndarray, a, b, sigma, d: np.ndarray, start: bool) -> np.ndarray:
    """The Gauss-Markov samples ``(B, n, 6)`` driven by the white samples `w` ``(B, n, 6)``
    with the per-run coefficients `a`, `b`, `sigma` ``(B, 6)``. `d` ``(B, 6)`` is the last
    sample of the previous block (updated in place); with `start` the block opens the run
    (``d[0] = sigma n[0]``)."""
    shape = w.shape[:1] + w.shape[2:]
    a, b, sigma = (np.ascontiguousarray(np.broadcast_to(v, shape), dtype=float)
                   for v in (a, b, sigma))
    if _recursion_compiled is not None:
        return _recursion_compiled(np.ascontiguousarray(w), a, b, sigma, d, bool(start))
    return _recursion_numpy(w, a, b, sigma, d, bool(start))


class GaussMarkovStream:
    """The disturbances of a batch, block by block: ``at(k)`` is ``(B, 6)`` at sample ``k``
    (called with ``k = 0, 1, 2, ...`` in order). `p` is a `Parameters` or a per-run stack."""

    def __init__(self, p, run_ids, seed: int, T: float):
        B = len(run_ids)
        self.sigma = np.column_stack([_per_run(p, n, B) for n in SIGMA_FIELDS])
        tau = np.column_stack([_per_run(p, n, B) for n in TAU_FIELDS])
        self.a, self.b = gauss_markov_coefficients(self.sigma, tau, T)
        self.gens = [np.random.default_rng(np.random.SeedSequence(int(seed),
                                                                  spawn_key=(int(r), _STREAM)))
                     for r in run_ids]
        self.d = np.zeros((B, len(CHANNELS)))
        self.w = np.empty((B, CHUNK, len(CHANNELS)))
        self.block = np.zeros((0, B, len(CHANNELS)))

    def at(self, k: int) -> np.ndarray:
        j = k % CHUNK
        if j == 0:
            for g, buf in zip(self.gens, self.w):
                g.standard_normal(out=buf)        # the stream of standard_normal((CHUNK, 6))
            # Sample-major, so that `at` is one contiguous (B, 6) slice; a new array per
            # block, so that what `at` returned earlier stays valid.
            self.block = np.ascontiguousarray(gauss_markov(
                self.w, self.a, self.b, self.sigma, self.d, k == 0).transpose(1, 0, 2))
        return self.block[j]


def sequence(p, n: int, *, seed: int = 0, run: int = 0) -> np.ndarray:
    """The ``(n, 6)`` disturbance samples run `run` of a simulation seeded `seed` sees with
    parameters `p` (channels `CHANNELS`; forces [N], torques [stick units])."""
    stream = GaussMarkovStream(p, [run], seed, float(p.T))
    return np.stack([stream.at(k)[0] for k in range(n)])


def delay_of(p, B: int) -> np.ndarray:
    """The per-run delays ``(B,)`` in whole samples; a fractional value is refused."""
    D = _per_run(p, "delay_samples", B)
    if np.any(D != np.round(D)):
        raise DisturbanceError(f"delay_samples must be a whole number of samples, got "
                               f"{sorted(set(D[D != np.round(D)].tolist()))}; round it (the "
                               f"delay is in samples of T = {p.T} s)")
    return D.astype(np.int64)


def dropouts_of(p):
    """``(rate, mean_duration)`` of the Vicon dropouts `p` asks for, or None when
    ``dropout_rate`` is 0; all runs of a batch must share them."""
    values = []
    for name in ("dropout_rate", "dropout_duration"):
        v = np.unique(np.asarray(getattr(p, name), dtype=float))
        if v.size != 1:
            raise DisturbanceError(f"all runs of a batch must share {name}, got {v.tolist()}; "
                                   "simulate the groups separately")
        values.append(float(v[0]))
    return None if values[0] == 0 else tuple(values)


class DisturbedPlant:
    """One sample period of the plant with its additions, for the simulator's loop:
    ``step(x, u, k, t, out)`` applies the delayed, lagged sticks of the commands so far and
    the disturbance of sample `k`, integrating with `nonlinear.rk4_zoh_effects`."""

    def __init__(self, p, run_ids, seed: int, T: float, substeps: int, battery: bool):
        B = len(run_ids)
        self.B, self.substeps, self.battery, self.h = B, substeps, battery, T / substeps
        self.P = nonlinear.kernel_parameters(p, B)
        self.E = nonlinear.kernel_parameters(p, B, nonlinear.EFFECT_PARAMETERS)
        self.D = delay_of(p, B)
        # The commands of the last max(D) + 1 samples, sample-major (a ring buffer); with
        # one delay for the batch the delayed commands are one slice, else one per run.
        self.hist = np.empty((int(self.D.max()) + 1, B, 4))
        self.rows = np.arange(B)
        self.common = int(self.D[0]) if np.all(self.D == self.D[0]) else None
        self.lag = np.empty(B)
        coloured = any(np.any(_per_run(p, n, B) != 0) for n in SIGMA_FIELDS)
        self.stream = GaussMarkovStream(p, run_ids, seed, T) if coloured else None
        self.u = np.empty((1, B, 4))
        self.f = np.zeros((1, B, 3))
        self.arm = _per_run(p, "arm_length", B)
        self.inertia = _per_run(p, "inertia_xy", B)

    def step(self, x: np.ndarray, u: np.ndarray, k: int, t: float, out: np.ndarray,
             ground: "GroundLoad | None" = None) -> None:
        L = self.hist.shape[0]
        if k == 0:
            self.hist[:] = u                    # before the first command: the first command
            self.lag[:] = u[:, 2]               # the motor runs at it (no start transient)
        self.hist[k % L] = u
        if self.common is not None:
            self.u[0] = self.hist[(k - self.common) % L]
        else:
            self.u[0] = self.hist[(k - self.D) % L, self.rows]
        if self.stream is not None:
            d = self.stream.at(k)
            if ground is not None:
                d = d * ground.turbulence[:, None]
            self.f[0] = d[:, :3]
            self.u[0, :, 0] += d[:, 3]
            self.u[0, :, 1] += d[:, 4]
            self.u[0, :, 3] += d[:, 5]
        elif ground is not None:
            self.f[0] = 0.0
        if ground is not None:
            self._ground_load(x, t, ground)
        nonlinear.rk4_zoh_effects(x, self.u, self.f, self.P, self.E, self.lag, self.h,
                                  self.substeps, t, True, self.battery, out=out)

    def _ground_load(self, x: np.ndarray, t: float, ground: "GroundLoad") -> None:
        # The extra thrust and moments of the rotors' thrust ratios, held over the period
        # like the disturbances, from the thrust of the applied (delayed) collective: the
        # motor lag of a few samples is neglected in the *extra* thrust only.
        P = self.P
        S = self.u[0, :, 2]
        if self.battery:
            S = S - ((P[9] * t + P[8]) * t + P[7]) * t
        thrust = ((P[6] * S + P[5]) * S + P[4]) * S + P[3]
        dT = (ground.thrust - 1.0) * thrust
        # Thrust acts along -z_b: its earth components are minus the third row of bC_e.
        z_b = body_from_earth(x[:, 3], x[:, 4], x[:, 5])[:, 2]
        self.f[0] -= dT[:, None] * z_b
        # tau = factor l F per rotor (F = thrust / 4); a slowly varying torque on the
        # identified attitude dynamics omega'' = -a1 omega' - a0 omega + b0 S is the stick
        # offset a1 tau / (I b0) (see GroundLoad).
        rotor = thrust / 4.0
        self.u[0, :, 0] += P[10] * ground.roll * self.arm * rotor / (self.inertia * P[12])
        self.u[0, :, 1] += P[13] * ground.pitch * self.arm * rotor / (self.inertia * P[15])


@dataclass(frozen=True)
class GroundLoad:
    """What the surface below does to the rotors over one sample period, per run ``(B,)``
    (`DisturbedPlant.step`'s `ground`): the collective thrust ratio `thrust` (the mean
    T_IGE/T_OGE of the four rotors, `quadmodel.model.ground_effect.GroundEffect.thrust`),
    the moment factors `roll` = k_4 - k_2 and `pitch` = k_1 - k_3 (eq. 3.31-3.32 with each
    rotor's thrust scaled) and the factor `turbulence` on every disturbance channel (the
    recirculation near the surface, `Parameters.ge_turbulence`).

    The extra collective ``(thrust - 1) T(S)`` acts along the body's -z axis (an earth-frame
    force through ``eC_b``). The moments ``tau_x = roll l T/4``, ``tau_y = pitch l T/4``
    [N m] enter the identified attitude dynamics of eq. 4.4-4.6 (which have no explicit
    inertia) as the stick offset with the same slow effect: with an angular acceleration
    ``tau / I`` added to the rate's derivative, ``omega'' = -a1 omega' - a0 omega + b0 S``
    becomes ``... + b0 (S + a1 tau / (I b0))`` for a constant ``tau``
    (`Parameters.inertia_xy`, an assumption)."""

    thrust: np.ndarray
    roll: np.ndarray
    pitch: np.ndarray
    turbulence: np.ndarray
