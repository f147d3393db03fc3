import math

import numpy as np
import pytest

from teleskill.evaluation.stats import auroc, median_ratio, wilson_interval


def test_wilson_known_values():
    # 9/10 successes: the Wilson 95 % interval is (0.5958, 0.9821)
    lo, hi = wilson_interval(9, 10)
    assert lo == pytest.approx(0.5958, abs=1e-4)
    assert hi == pytest.approx(0.9821, abs=1e-4)
    lo, hi = wilson_interval(0, 30)
    assert lo == 0.0 and hi == pytest.approx(0.1135, abs=1e-4)
    assert wilson_interval(0, 0) == (0.0, 1.0)
    with pytest.raises(ValueError):
        wilson_interval(5, 3)


def test_wilson_contains_p_and_shrinks():
    for n in (10, 50, 200):
        lo, hi = wilson_interval(n // 2, n)
        assert lo < 0.5 < hi
    assert (wilson_interval(100, 200)[1] - wilson_interval(100, 200)[0]) < (
        wilson_interval(5, 10)[1] - wilson_interval(5, 10)[0]
    )


def test_auroc_matches_pairwise_definition():
    rng = np.random.default_rng(0)
    s = rng.normal(size=200).round(1)  # ties on purpose
    y = rng.random(200) < 0.3
    pos, neg = s[y], s[~y]
    direct = np.mean([(p > n) + 0.5 * (p == n) for p in pos for n in neg])
    assert auroc(s, y) == pytest.approx(direct)
    assert auroc(np.array([0.1, 0.9]), np.array([0, 1])) == 1.0
    assert math.isnan(auroc(np.array([1.0, 2.0]), np.array([1, 1])))


def test_median_ratio():
    v = np.array([1.0, 1.0, 0.6, 0.6])
    assert median_ratio(v, np.array([0, 0, 1, 1])) == pytest.approx(0.6)
    assert math.isnan(median_ratio(v, np.zeros(4)))


def test_wilson_bounds_are_exact_at_zero_and_all_successes():
    # floating point once put the k = 0 lower bound 1e-17 above 0, which made the success-bar error negative
    for n in range(1, 201):
        assert wilson_interval(0, n)[0] == 0.0
        assert wilson_interval(n, n)[1] == 1.0


def test_success_bars_with_zero_and_full_success(tmp_path):
    from teleskill.evaluation.figures import success_bars

    rows = [{"label": f"n={n}", "successes": k, "trials": n, "paper": 0.9} for n in (3, 50) for k in (0, n)]
    path = success_bars(rows, tmp_path / "bars.png")
    assert path.stat().st_size > 1000
