import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def p():
    """The documented default parameters."""
    from quadmodel.parameters import Parameters

    return Parameters()


@pytest.fixture(scope="session")
def design(p):
    """The ch. 11 LQ design for the default parameters."""
    from quadmodel import lq

    return lq.design(p)
