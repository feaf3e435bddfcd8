"""Ch. 16.3 measured: the LQ loop at hover with Algorithm 2's observer against the
steady-state Kalman filter (`quadmodel.control.lq.design` with ``observer="kalman"``).

At hover (reference and start at `scenarios.HOVER`, yaw 0) each observer is flown on the
nonlinear plant with seeded Vicon noise of a given variance, the controller designed for
that same variance (the Kalman filter's ``RN``). Measured after a `TRANSIENT`:

* stick noise: RMS of each stick about its run mean [stick units], and over all four;
* the fraction of samples with any stick at its +-100 limit (Table 1.1);
* the hover error: RMS and max of the true position's distance from the hover point [m];

and, from `quadmodel.control.closedloop.Loop.robustness_table`, the linear loop's margins
at each plant input (the plant additions' delay is not in that linear loop).
"""

from __future__ import annotations

import numpy as np
import pandas as pd

from quadmodel.control import lq
from quadmodel.control.closedloop import Loop
from quadmodel.control.lq_controller import LQ_STICKS, LQController
from quadmodel.errors import QuadmodelError
from quadmodel.model.parameters import Parameters, finite_number
from quadmodel.simulation.scenarios import HOVER
from quadmodel.simulation.simulate import simulate

__all__ = ["TRANSIENT", "DURATION", "LQGError", "hover_noise", "hover_table",
           "margins_table"]

#: Seconds left out at the start of each hover (the observer settling from its reset).
TRANSIENT = 5.0
#: Default hover duration [s]: 25 s measured after the transient, 2,500 samples per run.
DURATION = 30.0


class LQGError(QuadmodelError):
    """Durations, run counts, variances or observers the ch. 16.3 hover cannot use."""


def _checked(duration, runs, transient) -> tuple[float, int, float]:
    duration = finite_number(duration, "duration [s]", LQGError, positive=True)
    transient = finite_number(transient, "transient [s]", LQGError, nonnegative=True)
    if not transient < duration:
        raise LQGError(f"transient ({transient:g} s) must be shorter than the duration "
                       f"({duration:g} s): nothing would be measured")
    if isinstance(runs, bool) or not isinstance(runs, (int, np.integer)) or runs < 1:
        raise LQGError(f"runs must be a whole number >= 1, got {runs!r}")
    return duration, int(runs), transient


def hover_noise(p: Parameters, observer: str = "algorithm-2", *, duration: float = DURATION,
                runs: int = 4, seed: int = 0, transient: float = TRANSIENT) -> dict:
    """Fly the LQ loop designed for `p` with `observer` at hover on plant `p` (its
    ``vicon_variance`` is both the simulated noise and the filter's) for `duration` s,
    `runs` seeded runs; the metrics of the module docstring as one dict."""
    if not isinstance(p, Parameters):
        raise LQGError(f"p must be a Parameters, got {type(p)!r}")
    duration, runs, transient = _checked(duration, runs, transient)
    d = lq.design(p, observer=observer)
    hover = np.array(HOVER + (0.0,))
    res = simulate(LQController(p, d), hover, duration, params=p, position=HOVER,
                   runs=runs, seed=seed)
    keep = res.t >= transient - 1e-9
    u = res.u[:, keep][:, :-1]                 # the last sample was not applied
    dev = u - u.mean(axis=1, keepdims=True)
    rms = np.sqrt(np.mean(dev ** 2, axis=(0, 1)))
    dist = np.linalg.norm(res.x[:, keep, :3] - hover[:3], axis=-1)
    out = {"observer": observer, "vicon_variance": p.vicon_variance}
    out.update({f"rms_{s}": float(v) for s, v in zip(LQ_STICKS, rms)})
    out.update(stick_rms=float(np.sqrt(np.mean(rms ** 2))),
               saturated=float(np.mean(np.any(np.abs(u) >= 100.0 - 1e-9, axis=-1))),
               hover_rms=float(np.sqrt(np.mean(dist ** 2))), hover_max=float(dist.max()),
               observer_radius=float(np.max(np.abs(d.observer_poles))))
    return out


def _variances(variances) -> list[float]:
    out = [finite_number(v, "Vicon variance [m^2]", LQGError, positive=True)
           for v in variances]
    if not out:
        raise LQGError("give at least one Vicon variance (ch. 5.2: 0.002)")
    return out


def hover_table(base: Parameters, variances, observers=lq.OBSERVERS, **kwargs
                ) -> pd.DataFrame:
    """`hover_noise` for each variance (> 0, m^2 and rad^2) and observer on plant `base`;
    one row each, with ``noise_ratio``: Algorithm 2's ``stick_rms`` over the row's at the
    same variance (NaN where Algorithm 2 is not among `observers`)."""
    rows = [hover_noise(base.replace(vicon_variance=v), o, **kwargs)
            for v in _variances(variances) for o in observers]
    table = pd.DataFrame(rows)
    ref = table[table.observer == "algorithm-2"].set_index("vicon_variance")["stick_rms"]
    table["noise_ratio"] = table.vicon_variance.map(ref) / table.stick_rms
    return table


def margins_table(base: Parameters, variances, observers=lq.OBSERVERS) -> pd.DataFrame:
    """`Loop.robustness_table` at the plant inputs for each variance and observer (the
    design's; the plant is `base`): gain margins [dB], phase margins [deg], disk margins."""
    frames = []
    for v in _variances(variances):
        p = base.replace(vicon_variance=v)
        for o in observers:
            t = Loop(p, lq.design(p, observer=o)).robustness_table()
            t.insert(0, "observer", o)
            t.insert(1, "vicon_variance", v)
            frames.append(t)
    return pd.concat(frames, ignore_index=True)
