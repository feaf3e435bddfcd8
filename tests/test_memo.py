"""The package's one memo (quadmodel.memo) and what is memoised with it."""

import control as ct
import numpy as np
import pandas as pd

from quadmodel import memo
from quadmodel.model import linear
from quadmodel.model.parameters import Parameters


def test_a_memo_computes_once_per_argument_and_clear_empties_every_memo():
    calls = []

    @memo.memo(4)
    def square(x):
        calls.append(x)
        return x * x

    assert [square(3), square(3), square(4)] == [9, 9, 16] and calls == [3, 4]
    name = f"{square.__module__}.{square.__qualname__}"
    assert memo.info()[name].hits == 1
    memo.clear()
    assert memo.info()[name].currsize == 0
    square(3)
    assert calls == [3, 4, 3]


def test_a_copying_memo_hands_out_copies():
    @memo.memo(2, copy=True)
    def table(n):
        return pd.DataFrame({"a": np.arange(n)})

    first = table(3)
    first.loc[0, "a"] = 99
    assert table(3)["a"].tolist() == [0, 1, 2]
    assert table(3) is not table(3)


def test_the_discrete_model_is_computed_once_per_parameter_set(monkeypatch):
    p = Parameters().replace(m=0.41234)           # a parameter set no other test uses
    sampled = []
    c2d = ct.c2d
    monkeypatch.setattr(linear.ct, "c2d", lambda *a, **k: sampled.append(a) or c2d(*a, **k))
    a, b = linear.discrete(p), linear.discrete(p)
    assert len(sampled) == 1
    np.testing.assert_array_equal(a.A, b.A)
    a.A[0, 0] = 5.0                               # a copy each: the next caller is unharmed
    assert linear.discrete(p).A[0, 0] == b.A[0, 0] == 1.0
    linear.discrete(p.replace(m=0.5))
    assert len(sampled) == 2
