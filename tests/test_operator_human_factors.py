"""Human-factor model: tremor statistics, delayed view, seeded mistakes."""

import numpy as np
import pytest

from teleskill.errors import ConfigError
from teleskill.operator.human_factors import (
    DelayedView,
    HumanFactors,
    Tremor,
    draw_mistake,
    draw_standoff_offset,
)


def test_tremor_has_requested_std_and_is_band_limited():
    rng = np.random.default_rng(0)
    tr = Tremor(sigma=0.01, bandwidth_hz=1.5, dt=1 / 30, dim=3, rng=rng)
    x = np.array([tr.sample() for _ in range(20000)])
    assert x.std(axis=0) == pytest.approx([0.01] * 3, rel=0.15)
    # low-pass: consecutive samples are strongly correlated
    lag1 = np.corrcoef(x[:-1, 0], x[1:, 0])[0, 1]
    assert lag1 > 0.6


def test_tremor_zero_sigma_is_zero():
    tr = Tremor(0.0, 2.0, 0.03, 3, np.random.default_rng(1))
    assert np.all(tr.sample() == 0)


def test_delayed_view_returns_past_value():
    v = DelayedView(0.2)
    for i in range(10):
        v.push(i * 0.1, i)
    assert v.get(0.89) == 6
    assert v.get(0.91) == 7
    assert v.get(0.95) == 7
    v2 = DelayedView(0.5)
    v2.push(0.0, "a")
    assert v2.get(0.1) == "a"


def test_mistakes_follow_rate_and_seed():
    f = HumanFactors(mistake_rate=0.5)
    draws = [draw_mistake(f, np.random.default_rng(s)) for s in range(400)]
    rate = np.mean([d is not None for d in draws])
    assert 0.4 < rate < 0.6
    kinds = {d.kind for d in draws if d is not None}
    assert kinds == {"overshoot", "poor_approach"}
    for d in draws:
        if d is not None and d.kind == "overshoot":
            assert np.linalg.norm(d.offset) == pytest.approx(f.overshoot_m)
            assert d.offset[2] < 0
    again = draw_mistake(f, np.random.default_rng(3))
    first = draws[3]
    assert (again is None) == (first is None)
    assert draw_mistake(HumanFactors(), np.random.default_rng(0)) is None


def test_standoff_jitter_is_bounded_seeded_and_off_by_default():
    f = HumanFactors(standoff_jitter_m=0.02)
    draws = np.array([draw_standoff_offset(f, np.random.default_rng(s)) for s in range(300)])
    assert np.all(np.abs(draws[:, :2]) <= 0.02) and np.all(np.abs(draws[:, 2]) <= 0.01)
    assert draws[:, :2].std(axis=0).min() > 0.008  # spread over the box, not a constant
    np.testing.assert_array_equal(draw_standoff_offset(f, np.random.default_rng(7)), draws[7])
    rng = np.random.default_rng(0)
    np.testing.assert_array_equal(draw_standoff_offset(HumanFactors(), rng), np.zeros(3))
    assert rng.random() == np.random.default_rng(0).random()  # no draw when off: old episodes unchanged


def test_validate_rejects_bad_values():
    with pytest.raises(ConfigError):
        HumanFactors(mistake_rate=1.5)
    with pytest.raises(ConfigError):
        HumanFactors(mistake_kinds=("sneeze",))
    HumanFactors()
