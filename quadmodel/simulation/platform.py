"""Chapter 12: the moving platform as a path model (App. A.4.2) and the velocity-compensated
reference of eq. 12.1.

The platform (Appendix A.4.2) is an iRobot Create "capable of moving autonomously within a
confined territory with a maximum velocity of ~0.3 m/s", placed "in a physically confined
territory of size 2 x 2 m"; ch. 14.4 adds that the reference changes velocity and direction
rapidly "every time the reference platform reaches the boundary of its territory". The
report gives no other description of the motion (no flight log survives, Appendix C), so
`random_path` is a documented random model of it:

From the report
    * a square territory of side ``area = 2`` m (App. A.4.2, step 4);
    * speed ``speed = 0.3`` m/s (App. A.4.2, "maximum velocity of ~0.3 m/s");
    * direction changes where the platform meets the boundary (ch. 14.4).
Assumptions (not in the report)
    * the territory is centred on the Vicon origin ``center = (0, 0)``, where the vehicle
      hovers when the test starts (App. A.4.2, step 5), and the platform starts at the
      centre with a heading drawn uniformly from ``[-pi, pi)``;
    * the platform is a point (its Vicon position) that drives in straight lines at the
      constant `speed` (always the maximum speed);
    * on reaching the boundary it stops at once (it bumps into the wall: no deceleration
      phase) and turns on the spot, the shorter way, at ``turn_rate`` rad/s to a new heading
      drawn uniformly from the headings that point into the territory by at least
      ``min_angle`` from the wall (within ``+-(pi/2 - min_angle)`` of the inward normal;
      in a corner, of the diagonal, ``+-(pi/4 - min_angle)``); then drives on at `speed`.
      The default ``turn_rate = pi/2`` rad/s is an assumption too (the Create's wheels
      allow about 3.8 rad/s on the spot: 0.5 m/s wheel speed, 0.26 m track).

The samples are exact: the motion is computed event by event (each wall contact at its
exact time), then sampled at ``t_k = k T``. Randomness comes only from
``numpy.random.default_rng(seed)``: one draw for the first heading, one per wall contact.

Eq. 12.1 compensates the lag of a position loop behind a moving reference by leading the
reference by the platform's velocity,

    [x_ref_c, y_ref_c] = [x_ref_o, y_ref_o] + lambda [v_1, v_2]          (eq. 12.1)

with ``x_ref_o, y_ref_o`` the platform position, ``v_1, v_2`` its x and y velocity and the
hand-tuned constant ``lambda`` (the report "found that the best results occurs with lambda
around 1"). Dimensionally ``lambda`` is a time [s]: the reference is where the platform
will be ``lambda`` seconds later if it keeps its velocity. `tracking_reference` builds that
reference for `quadmodel.simulation.simulate.simulate`. This module is the path model only:
the closed-loop flights over it, Table 14.4's residuals and the report's hand tuning of
lambda as a sweep are in `quadmodel.simulation.scenarios` (`fly_sweep`, `tracking_errors`,
`best_lambda`) and Test 8 in `quadmodel.studies.campaign`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from quadmodel.errors import QuadmodelError
from quadmodel.control.frames import wrap_angle
from quadmodel.model.parameters import Parameters, finite_number

__all__ = ["AREA", "SPEED", "TURN_RATE", "MIN_ANGLE", "Z_REF", "YAW_FROM_TEST8",
           "DURATION_TEST8", "PlatformError", "PlatformPath", "random_path",
           "TrackingReference", "tracking_reference"]

#: App. A.4.2: the territory is 2 x 2 m and the platform moves at up to ~0.3 m/s.
AREA = 2.0
SPEED = 0.3
#: Assumed: the turn rate on the spot at a wall [rad/s] and the smallest angle between
#: a new heading and the wall [rad].
TURN_RATE = math.pi / 2
MIN_ANGLE = math.radians(15.0)
#: App. A.4.2, steps 6-8: z reference -1 m, yaw reference 0, platform yaw tracked from
#: ~135 s, flight ends after ~180 s.
Z_REF = -1.0
YAW_FROM_TEST8 = 135.0
DURATION_TEST8 = 180.0


class PlatformError(QuadmodelError):
    """Arguments the platform model or the tracking reference cannot use."""


def _number(value, name: str, *, positive: bool = False, nonnegative: bool = False) -> float:
    return finite_number(value, name, PlatformError, positive=positive, nonnegative=nonnegative)


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class PlatformPath:
    """A sampled platform trajectory in the Vicon frame (x, y horizontal, ch. 2.1).

    `t` ``(K,)`` [s] at ``k T``; position `x`, `y` [m]; velocity `vx`, `vy` [m/s] (zero while
    the platform turns on the spot); `heading` [rad] in ``[-pi, pi)``, the direction of
    travel measured like the yaw angle (from +x towards +y, z down). `contacts` holds the
    times [s] at which the platform reached the boundary. The territory is
    ``center +- area/2`` in x and y. Arrays are read-only.
    """

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    vx: np.ndarray
    vy: np.ndarray
    heading: np.ndarray
    contacts: np.ndarray
    seed: int | None
    T: float
    speed: float
    area: float
    center: tuple[float, float]
    turn_rate: float

    @property
    def duration(self) -> float:
        return float(self.t[-1])

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the territory [m]."""
        h = self.area / 2
        return (self.center[0] - h, self.center[0] + h, self.center[1] - h, self.center[1] + h)

    def to_frame(self) -> pd.DataFrame:
        """Tidy table with columns ``t, x, y, vx, vy, heading``."""
        return pd.DataFrame({n: np.array(getattr(self, n)) for n in
                             ("t", "x", "y", "vx", "vy", "heading")})


def _sample_count(duration: float, T: float) -> int:
    N = int(round(duration / T))
    if N < 1 or abs(N * T - duration) > 1e-9:
        raise PlatformError(f"duration = {duration} s must be a positive multiple of "
                            f"T = {T} s (the samples are k T)")
    return N


def random_path(duration: float, seed: int, T: float | None = None, speed: float = SPEED,
                *, area: float = AREA, center: Sequence[float] = (0.0, 0.0),
                start: Sequence[float] | None = None, heading0: float | None = None,
                turn_rate: float = TURN_RATE, min_angle: float = MIN_ANGLE) -> PlatformPath:
    """A random trajectory of the iRobot Create of App. A.4.2, sampled at ``k T``.

    The model is the module docstring's: straight lines at the constant `speed` [m/s]
    inside the square ``center +- area/2`` [m]; at the boundary a stop and a turn on the spot
    at `turn_rate` [rad/s] to a uniformly drawn inward heading (at least `min_angle` [rad]
    from the wall). `start` (default `center`) must lie strictly inside; `heading0` [rad]
    (default: drawn uniformly from ``[-pi, pi)``). ``numpy.random.default_rng(seed)``
    supplies every draw, so a seed gives the same path on every call. `T` [s]: the sample
    time, default ``Parameters().T``; with other parameters pass their ``T``.
    """
    if T is None:
        T = Parameters().T
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise PlatformError(f"seed must be a non-negative int, got {seed!r}")
    duration = _number(duration, "duration", positive=True)
    T = _number(T, "T", positive=True)
    speed = _number(speed, "speed", positive=True)
    area = _number(area, "area", positive=True)
    turn_rate = _number(turn_rate, "turn_rate", positive=True)
    min_angle = _number(min_angle, "min_angle", nonnegative=True)
    if not min_angle < math.pi / 4:
        raise PlatformError(f"min_angle must be below pi/4 (a corner leaves +-(pi/4 - "
                            f"min_angle) of headings), got {min_angle}")
    try:
        cx, cy = (float(c) for c in center)
    except (TypeError, ValueError):
        raise PlatformError(f"center must be a pair of numbers, got {center!r}") from None
    if not (math.isfinite(cx) and math.isfinite(cy)):
        raise PlatformError(f"center must be finite, got {center!r}")
    N = _sample_count(duration, T)
    h = area / 2
    lo = np.array([cx - h, cy - h])
    hi = np.array([cx + h, cy + h])
    if start is None:
        p = np.array([cx, cy])
    else:
        try:
            p = np.array([float(s) for s in start])
        except (TypeError, ValueError):
            raise PlatformError(f"start must be a pair of numbers, got {start!r}") from None
        if p.shape != (2,) or not np.all(np.isfinite(p)):
            raise PlatformError(f"start must be a finite pair, got {start!r}")
        if np.any(p <= lo) or np.any(p >= hi):
            raise PlatformError(f"start {tuple(p)} must lie strictly inside the territory "
                                f"x in ({lo[0]}, {hi[0]}), y in ({lo[1]}, {hi[1]})")
    rng = np.random.default_rng(int(seed))
    heading = (float(rng.uniform(-math.pi, math.pi)) if heading0 is None
               else _number(heading0, "heading0"))

    # Pieces of motion: (t0, t1, position at t0, heading at t0, kind, turn sign).
    pieces: list[tuple[float, float, np.ndarray, float, str, float]] = []
    contacts: list[float] = []
    t0 = 0.0
    t_end = N * T
    while t0 < t_end:
        d = np.array([math.cos(heading), math.sin(heading)])
        times = np.full(2, np.inf)
        for i in range(2):
            if d[i] > 1e-12:
                times[i] = (hi[i] - p[i]) / (speed * d[i])
            elif d[i] < -1e-12:
                times[i] = (lo[i] - p[i]) / (speed * d[i])
        dt = float(max(times.min(), 0.0))
        pieces.append((t0, t0 + dt, p.copy(), heading, "drive", 0.0))
        t0 += dt
        if t0 >= t_end:
            break
        contacts.append(t0)
        p = np.clip(p + speed * dt * d, lo, hi)
        # Walls touched (a corner touches two): inward normals.
        normals = []
        for i in range(2):
            if p[i] - lo[i] <= 1e-9:
                normals.append(np.eye(2)[i])
            elif hi[i] - p[i] <= 1e-9:
                normals.append(-np.eye(2)[i])
        n = np.sum(normals, axis=0)
        half = (math.pi / 2 if len(normals) == 1 else math.pi / 4) - min_angle
        new = math.atan2(n[1], n[0]) + float(rng.uniform(-half, half))
        turn = float(wrap_angle(new - heading))
        t_turn = abs(turn) / turn_rate
        pieces.append((t0, t0 + t_turn, p.copy(), heading, "turn", math.copysign(1.0, turn)))
        t0 += t_turn
        heading = heading + turn

    t = np.arange(N + 1) * T
    x, y, vx, vy, hd = (np.empty(N + 1) for _ in range(5))
    starts = np.array([pc[0] for pc in pieces])
    # Sample k belongs to the last piece starting at or before t_k (a zero-length piece is
    # skipped because the next one starts at the same time).
    idx = np.searchsorted(starts, t, side="right") - 1
    for j in np.unique(idx):
        a, _, p0, h0, kind, sign = pieces[j]
        sel = idx == j
        tau = t[sel] - a
        if kind == "drive":
            c, s = math.cos(h0), math.sin(h0)
            x[sel] = np.clip(p0[0] + speed * c * tau, lo[0], hi[0])
            y[sel] = np.clip(p0[1] + speed * s * tau, lo[1], hi[1])
            vx[sel], vy[sel], hd[sel] = speed * c, speed * s, h0
        else:
            x[sel], y[sel], vx[sel], vy[sel] = p0[0], p0[1], 0.0, 0.0
            hd[sel] = h0 + sign * turn_rate * tau
    return PlatformPath(_frozen(t), _frozen(x), _frozen(y), _frozen(vx), _frozen(vy),
                        _frozen(wrap_angle(hd)), _frozen(contacts), int(seed), T, speed, area,
                        (cx, cy), turn_rate)


def _paths(path) -> tuple[PlatformPath, ...]:
    if isinstance(path, PlatformPath):
        return (path,)
    try:
        paths = tuple(path)
    except TypeError:
        raise PlatformError(f"path must be a PlatformPath or a sequence of them, got "
                            f"{path!r}") from None
    if not paths or not all(isinstance(q, PlatformPath) for q in paths):
        raise PlatformError("path must be a PlatformPath or a non-empty sequence of them")
    return paths


@dataclass(frozen=True)
class TrackingReference:
    """The reference ``r(t) = [x_ref_c, y_ref_c, z, psi_ref]`` of eq. 12.1 for `simulate`.

    ``x_ref_c = x_o(t) + lam v_1(t)``, ``y_ref_c = y_o(t) + lam v_2(t)`` with the platform's
    position and velocity (`PlatformPath`, exact at the samples ``k T``, linearly
    interpolated between them); ``z`` [m] constant; ``psi_ref = psi`` [rad] before
    `yaw_from` [s] and the platform heading from then on (App. A.4.2, step 7);
    ``yaw_from=None``: never. With one path and one `lam` a call returns ``(4,)``; with B
    paths and/or B values of `lam` (broadcast against each other) it returns ``(B, 4)``,
    one row per run. Build it with `tracking_reference`; `paths` holds each run's path
    (B entries; a path shared by runs is the same object).
    """

    paths: tuple[PlatformPath, ...]
    lam: np.ndarray
    z: float
    psi: float
    yaw_from: float | None
    batched: bool
    #: ``(P, 5, K)``: x, y, v_1, v_2 and the unwrapped heading of each distinct path, and
    #: ``(B,)``: the path of each run (a batch over lambda keeps one copy of its path).
    samples: np.ndarray
    path_index: np.ndarray
    T: float

    @property
    def n_runs(self) -> int:
        return int(self.lam.shape[0])

    @property
    def duration(self) -> float:
        """The shortest path's duration [s]: the reference is defined up to it."""
        return (self.samples.shape[-1] - 1) * self.T

    def platform(self, t: float) -> np.ndarray:
        """Platform ``[x, y, v_1, v_2, heading]`` at `t` [s] for each run, shape ``(B, 5)``."""
        t = _number(t, "t")
        if t < -1e-9 or t > self.duration + 1e-9:
            raise PlatformError(f"t = {t:g} s is outside the platform path [0, "
                                f"{self.duration:g}] s: make the path at least as long as "
                                "the simulation")
        K = self.samples.shape[-1]
        k = t / self.T
        kr = round(k)
        if abs(k - kr) < 1e-6:
            out = self.samples[:, :, min(max(int(kr), 0), K - 1)][self.path_index]
        else:
            j = min(int(k), K - 2)
            w = k - j
            out = ((1 - w) * self.samples[:, :, j] + w * self.samples[:, :, j + 1]
                   )[self.path_index]
        out[:, 4] = wrap_angle(out[:, 4])
        return out

    def __call__(self, t: float) -> np.ndarray:
        s = self.platform(t)
        r = np.empty((self.n_runs, 4))
        r[:, 0] = s[:, 0] + self.lam * s[:, 2]            # eq. 12.1
        r[:, 1] = s[:, 1] + self.lam * s[:, 3]
        r[:, 2] = self.z
        yaw_on = self.yaw_from is not None and t >= self.yaw_from - 1e-9
        r[:, 3] = s[:, 4] if yaw_on else self.psi
        return r if self.batched else r[0]


def tracking_reference(path: PlatformPath | Sequence[PlatformPath], lam=1.0, z: float = Z_REF,
                       psi: float = 0.0, *, yaw_from: float | None = None
                       ) -> TrackingReference:
    """Reference callable for `quadmodel.simulation.simulate.simulate` with eq. 12.1's compensation.

    `lam` [s]: the weight of the platform velocity (eq. 12.1; 0 is the uncompensated
    reference of Fig. 12.1, 1 the report's choice); a scalar or a 1-D array, one per run.
    `path`: one `PlatformPath` or one per run. `z` [m] and `psi` [rad]: the constant height
    and yaw references (App. A.4.2: -1 and 0). `yaw_from` [s]: from then on the yaw
    reference is the platform heading (Test 8: ~135 s); None keeps `psi`.
    """
    paths = _paths(path)
    try:
        lam_a = np.array(lam, dtype=float)
    except (TypeError, ValueError):
        raise PlatformError(f"lam must be a number or a 1-D array of numbers, got "
                            f"{lam!r}") from None
    if lam_a.ndim > 1 or lam_a.size == 0 or not np.all(np.isfinite(lam_a)):
        raise PlatformError(f"lam must be a finite number or a non-empty 1-D array, got {lam!r}")
    batched = lam_a.ndim == 1 or not isinstance(path, PlatformPath)
    B = max(lam_a.size, len(paths))
    if lam_a.ndim == 1 and lam_a.size not in (1, B) or len(paths) not in (1, B):
        raise PlatformError(f"{lam_a.size} values of lam and {len(paths)} paths do not "
                            "broadcast: give one of each, or equal numbers")
    if len({q.T for q in paths}) != 1:
        raise PlatformError("all paths must share one sample time T")
    z = _number(z, "z")
    psi = _number(psi, "psi")
    if yaw_from is not None:
        yaw_from = _number(yaw_from, "yaw_from", nonnegative=True)
    lam_b = _frozen(np.broadcast_to(lam_a, (B,)))
    K = min(q.t.size for q in paths)
    # One copy of the samples per distinct path object, in order of first appearance.
    distinct: dict[int, PlatformPath] = {}
    for q in paths:
        distinct.setdefault(id(q), q)
    order = {key: j for j, key in enumerate(distinct)}
    index = np.array(np.broadcast_to([order[id(q)] for q in paths], (B,)), dtype=int)
    index.setflags(write=False)
    samples = _frozen(np.stack([
        np.stack([q.x[:K], q.y[:K], q.vx[:K], q.vy[:K], np.unwrap(q.heading[:K])])
        for q in distinct.values()]))
    runs = paths if len(paths) == B else paths * B
    return TrackingReference(tuple(runs), lam_b, z, psi, yaw_from, batched, samples, index,
                             paths[0].T)
