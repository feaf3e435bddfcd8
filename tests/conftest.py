import os
from dataclasses import dataclass

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def p():
    """The documented default parameters."""
    from quadmodel.model.parameters import Parameters

    return Parameters()


@pytest.fixture(scope="session")
def design(p):
    """The ch. 11 LQ design for the default parameters."""
    from quadmodel.control import lq

    return lq.design(p)


def _flight_signals(K=300, B=3, seed=11):
    """Measurements ``y (K, B, 6)`` and references ``r (K, B, 4)`` a flight could give,
    ``B <= 3`` vehicles: positions wandering by mm per sample, attitude oscillating by a few
    degrees, a yaw drifting across +-pi in both directions, and reference steps far enough
    to saturate the sticks of both controllers, with yaw references near +-pi."""
    from quadmodel.control import frames

    rng = np.random.default_rng(seed)
    y = np.empty((K, B, 6))
    y[..., :3] = rng.normal(0, 0.2, (B, 3)) + np.cumsum(rng.normal(0, 0.004, (K, B, 3)), 0)
    y[..., 3:5] = 0.05 * np.sin(np.linspace(0, 6, K))[:, None, None] + rng.normal(
        0, 0.005, (K, B, 2))
    drift = np.linspace(0, 1.5, K)[:, None] * np.array([1.0, -1.0, 0.2])[:B]
    y[..., 5] = frames.wrap_angle(np.array([2.5, -2.5, 0.1])[:B] + drift
                                  + rng.normal(0, 0.003, (K, B)))
    r = np.zeros((K, B, 4))
    r[:, :, 2] = -1.0
    r[K // 6:] = [4.0, -3.0, -3.0, 3.1]
    r[K // 2:, 1:] = [-0.5, 0.5, -0.8, -3.1]
    return y, r


@pytest.fixture
def flight_signals():
    """The generator ``(K=300, B=3, seed=11) -> (y, r)`` of controller test inputs."""
    return _flight_signals


@pytest.fixture(params=["compiled", "numpy"])
def path(request, monkeypatch):
    """Run the test with the module's numba step, then with the numpy step that replaces it
    when numba is not installed. The test module names the step it exercises:
    ``COMPILED_STEP = (module, "attribute")``."""
    module, name = request.module.COMPILED_STEP
    if request.param == "compiled" and getattr(module, name) is None:
        pytest.skip("numba is not installed")
    if request.param == "numpy":
        monkeypatch.setattr(module, name, None)
    return request.param


@dataclass(frozen=True)
class Completed:
    """What a command gave, as `subprocess.run` reports it."""

    returncode: int
    stdout: str
    stderr: str


@pytest.fixture
def run_cli(capsys):
    """``python -m quadmodel ARGS`` run in this process (``main([...])``, usage errors
    included): its `Completed` exit code, stdout and stderr. For the tests whose subject is
    the command, not the process boundary (those start ``sys.executable``)."""
    from quadmodel.__main__ import main

    def run(*args) -> Completed:
        capsys.readouterr()
        try:
            code = main([str(a) for a in args])
        except SystemExit as exc:            # argparse's usage errors
            code = exc.code
        out, err = capsys.readouterr()
        return Completed(code, out, err)
    return run
