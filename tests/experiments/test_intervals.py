"""Bootstrap intervals over seeds (``experiments/intervals.py``): means, paired gains, recovery
fractions, and each curve's peak and end."""

from __future__ import annotations

import numpy as np
import pytest

from experiments import intervals


def test_a_mean_interval_holds_the_mean_and_narrows_with_more_seeds():
    rng = np.random.default_rng(1)
    few, many = rng.normal(0.5, 0.1, 5), rng.normal(0.5, 0.1, 50)
    a, b = intervals.mean_interval(few), intervals.mean_interval(many)
    assert a.low < a.mean < a.high and b.low < b.mean < b.high
    assert b.high - b.low < a.high - a.low
    assert a.mean == pytest.approx(few.mean())
    one = intervals.mean_interval([0.3])
    assert (one.mean, one.low, one.high, one.n) == (0.3, 0.3, 0.3, 1)
    assert not one.excludes_zero() and str(one) == "0.300 (one seed)", "one seed separates nothing"
    with pytest.raises(ValueError, match="finite"):
        intervals.mean_interval([0.1, float("nan")])


def test_gains_pair_the_agents_by_seed():
    scores = {"zero-shot": {0: 0.2, 1: 0.3, 2: 0.1}, "privileged": {0: 0.8, 1: 0.9, 3: 0.7}}
    gain = intervals.gain_interval(scores, "privileged")
    assert gain.n == 2 and gain.mean == pytest.approx(0.6)  # seeds 0 and 1 only
    assert gain.excludes_zero()


def test_recovery_is_a_fraction_of_the_privileged_gain_and_undefined_without_one():
    zero = {s: 0.2 + 0.01 * s for s in range(5)}
    scores = {"zero-shot": zero, "privileged": {s: v + 0.4 for s, v in zero.items()},
              "reward-free": {s: v + 0.2 + 0.02 * (s - 2) for s, v in zero.items()}}
    fraction = intervals.recovery_interval(scores, "reward-free")
    assert fraction.mean == pytest.approx(0.5) and fraction.low < 0.5 < fraction.high
    noisy = dict(scores, privileged={s: v + (0.3 if s % 2 else -0.3) for s, v in zero.items()})
    assert not intervals.recovery_interval(noisy, "reward-free").defined
    assert str(intervals.UNDEFINED) == "undefined"


def test_intervals_that_overlap_cannot_be_told_apart():
    a = intervals.Interval(0.5, 0.4, 0.6, 5)
    assert a.overlaps(intervals.Interval(0.65, 0.55, 0.75, 5))
    assert not a.overlaps(intervals.Interval(0.8, 0.7, 0.9, 5))


def test_peak_and_final_of_a_curve_that_decays():
    late = intervals.peak_and_final([0, 10, 20, 30], [0.2, 0.7, 0.7, 0.4])
    assert (late.peak, late.peak_minutes, late.final) == (0.7, 10.0, 0.4)
    assert late.decay == pytest.approx(0.3)
    with pytest.raises(ValueError, match="match"):
        intervals.peak_and_final([0, 1], [0.1])


def test_a_band_over_seeds_at_every_point():
    curves = np.array([[0.1, 0.5], [0.3, 0.7], [0.2, 0.6]])
    mean, low, high = intervals.band(curves)
    np.testing.assert_allclose(mean, [0.2, 0.6])
    assert (low <= mean).all() and (mean <= high).all()
