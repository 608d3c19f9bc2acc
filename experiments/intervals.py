"""Means with 95% bootstrap intervals over seeds, for the comparison's tables and bands.

Seeds are the unit: each agent's score per seed is one number (the mean over its evaluation
episodes), and an interval resamples seeds with replacement. Gains and recovery fractions pair
the agents by seed (the same pre-trained agent, failure and evaluation worlds), so they resample
the seeds the agents share. Two agents are *separable* only where their intervals do not overlap.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

#: Bootstrap resamples per interval.
RESAMPLES = 10_000
LEVEL = 0.95


@dataclass(frozen=True)
class Interval:
    """A mean over seeds with its bootstrap interval (``low``, ``high``); ``n`` seeds."""

    mean: float
    low: float
    high: float
    n: int

    @property
    def defined(self) -> bool:
        return bool(np.isfinite(self.mean))

    def excludes_zero(self) -> bool:
        """Whether the interval lies off zero; never for one seed, which has no spread to judge by."""
        return self.defined and self.n >= 2 and (self.low > 0.0 or self.high < 0.0)

    def overlaps(self, other: Interval) -> bool:
        return self.low <= other.high and other.low <= self.high

    def __str__(self) -> str:
        if not self.defined:
            return "undefined"
        if self.n == 1:
            return f"{self.mean:.3f} (one seed)"
        return f"{self.mean:.3f} [{self.low:.3f}, {self.high:.3f}]"


UNDEFINED = Interval(float("nan"), float("nan"), float("nan"), 0)


def _resample(n: int, seed: int) -> np.ndarray:
    """``RESAMPLES`` rows of ``n`` seed indices drawn with replacement."""
    return np.random.default_rng(seed).integers(0, n, size=(RESAMPLES, n))


def _interval(mean: float, resampled: np.ndarray, n: int) -> Interval:
    tail = (1.0 - LEVEL) / 2.0 * 100.0
    finite = resampled[np.isfinite(resampled)]
    if n == 1 or finite.size == 0:
        return Interval(mean, mean, mean, n)  # one seed: no spread to resample
    low, high = np.percentile(finite, [tail, 100.0 - tail])
    return Interval(float(mean), float(low), float(high), n)


def mean_interval(values: np.ndarray | list[float], seed: int = 0) -> Interval:
    """The mean of per-seed ``values`` with its percentile bootstrap interval."""
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 1 or values.size == 0 or not np.isfinite(values).all():
        raise ValueError(f"need a non-empty 1-D array of finite per-seed values, got {values!r}")
    return _interval(values.mean(), values[_resample(values.size, seed)].mean(axis=1), values.size)


def paired(scores: Mapping[str, Mapping[int, float]], *agents: str) -> tuple[list[int], np.ndarray]:
    """The seeds every one of ``agents`` finished, and their scores as an (agents, seeds) array."""
    seeds = sorted(set.intersection(*(set(scores[a]) for a in agents)))
    return seeds, np.array([[scores[a][s] for s in seeds] for a in agents], dtype=np.float64)


def gain_interval(scores: Mapping[str, Mapping[int, float]], agent: str, baseline: str = "zero-shot",
                  seed: int = 0) -> Interval:
    """``agent``'s mean gain over ``baseline`` on the seeds both finished, with its interval."""
    seeds, (a, b) = paired(scores, agent, baseline)
    return mean_interval(a - b, seed) if seeds else UNDEFINED


def recovery_interval(scores: Mapping[str, Mapping[int, float]], method: str, seed: int = 0) -> Interval:
    """The recovery fraction ``(method - zero-shot) / (privileged - zero-shot)`` of the seed means,
    with a paired bootstrap interval over the seeds all three finished; undefined where the
    privileged gain's own interval includes zero (then there is nothing to be a fraction of)."""
    seeds, (m, z, p) = paired(scores, method, "zero-shot", "privileged")
    if not seeds or not mean_interval(p - z, seed).excludes_zero() or (p - z).mean() <= 0.0:
        return UNDEFINED
    rows = _resample(len(seeds), seed)
    with np.errstate(divide="ignore", invalid="ignore"):
        resampled = (m[rows] - z[rows]).mean(axis=1) / (p[rows] - z[rows]).mean(axis=1)
    resampled[~np.isfinite(resampled)] = np.nan
    return _interval((m - z).mean() / (p - z).mean(), resampled, len(seeds))


def band(curves: np.ndarray, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean and bootstrap interval over seeds at every point of (seeds, points) ``curves``."""
    intervals = [mean_interval(curves[:, i], seed) for i in range(curves.shape[1])]
    return tuple(np.array([getattr(iv, k) for iv in intervals]) for k in ("mean", "low", "high"))


@dataclass(frozen=True)
class PeakAndFinal:
    """Where one seed's evaluation curve peaks and where it ends."""

    peak: float
    peak_minutes: float
    final: float

    @property
    def decay(self) -> float:
        """How far the curve fell from its peak by the end (0: it ended at its peak)."""
        return self.peak - self.final


def peak_and_final(minutes: np.ndarray, progress: np.ndarray) -> PeakAndFinal:
    """The peak (the first, if several points tie), its time and the final point of one curve."""
    minutes, progress = np.asarray(minutes, np.float64), np.asarray(progress, np.float64)
    if minutes.shape != progress.shape or minutes.ndim != 1 or minutes.size == 0:
        raise ValueError(f"need one curve: minutes {minutes.shape} and progress {progress.shape} must match")
    top = int(np.argmax(progress))
    return PeakAndFinal(float(progress[top]), float(minutes[top]), float(progress[-1]))
