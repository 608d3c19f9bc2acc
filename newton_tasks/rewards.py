"""Reward term shapes of the Space Robotics Bench, as Warp functions for reward kernels.

Each returns one weighted, bounded term; a task's reward is the sum of its terms divided by the
task's normaliser (TASKS.md, "Common to all three").
"""

from __future__ import annotations

import warp as wp


@wp.func
def logcosh(x: float):
    """``log(cosh(x))``, stable for large ``|x|``."""
    a = wp.abs(x)
    return a + wp.log(1.0 + wp.exp(-2.0 * a)) - wp.log(2.0)


@wp.func
def linear(value: float, weight: float, limit: float):
    """Linear: ``clamp(|value| * weight, -limit, limit)``."""
    return wp.clamp(wp.abs(value) * weight, -limit, limit)


@wp.func
def scaled(value: float, weight: float, limit: float):
    """Scaled: ``clamp(value * weight, -limit, limit)``."""
    return wp.clamp(value * weight, -limit, limit)


@wp.func
def log_cosh(value: float, weight: float, limit: float):
    """LogCosh: ``clamp(logcosh(|value|) * weight, -limit, limit)``."""
    return wp.clamp(logcosh(value) * weight, -limit, limit)


@wp.func
def hyperbolic(error: float, weight: float, scale: float):
    """Hyperbolic: ``(1 - tanh(|error| / scale)) * weight``."""
    return (1.0 - wp.tanh(wp.abs(error) / scale)) * weight


@wp.func
def gaussian_tracking(value: float, target: float, scale: float, weight: float):
    """GaussianTracking: ``exp(-(value - target)^2 / (2 scale^2)) * weight``."""
    e = value - target
    return wp.exp(-e * e / (2.0 * scale * scale)) * weight


@wp.func
def threshold_above(value: float, threshold: float, weight: float):
    """Threshold: ``1[value > threshold] * weight``."""
    return wp.where(value > threshold, weight, 0.0)


@wp.func
def soft_threshold(value: float, threshold: float, steepness: float, weight: float):
    """SoftThreshold: ``sigmoid((value - threshold) * steepness) * weight``."""
    return weight / (1.0 + wp.exp(-(value - threshold) * steepness))
