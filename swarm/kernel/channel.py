"""RSS channel model (paper eq. 1-7, 15) and the mission's random draws.

Pure numpy, no I/O: the UAV agent, the fusion service and the in-process simulator all call it.

Every random number of a mission is a pure function of the seed and of what it is for
(``numpy.random.default_rng([seed, stream, ...])``), so a distributed run, where each UAV
draws its own noise in its own process, equals the in-process run bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

LN10 = math.log(10.0)

# Streams of the seeded random draws (the second entry of the seed sequence).
STREAM_SOURCE = 1
STREAM_GUESS = 2
STREAM_NOISE = 3
STREAM_PLANNER = 4


def rss_mean(source, positions, pt_dbm, pl0_db, d0_m, exponent):
    """Noise-free RSS (dB) at ``positions`` for a source at ``source``.

    ``Pr = Pt - PL(d0) - 10 lambda log10(d / d0)`` (eq. 4-5), computed as
    ``5 lambda log10(d^2 / d0^2)`` (no square root: this is the grid filter's inner loop).
    Distances below d0 are clamped to d0: the log-distance law is a far-field model and must
    not blow up at the source.

    source: (2,) or (..., 2); positions: (..., 2). Returns shape broadcast(...).
    """
    s = np.asarray(source, float)
    u = np.asarray(positions, float)
    dx = s[..., 0] - u[..., 0]
    dy = s[..., 1] - u[..., 1]
    d2 = np.maximum(dx * dx + dy * dy, d0_m * d0_m)
    return (pt_dbm - pl0_db) - (5.0 * exponent) * np.log10(d2 / (d0_m * d0_m))


def rss_gradient(sx, sy, px, py, exponent, d0_m):
    """(d/dsx, d/dsy) of ``rss_mean`` from source and position coordinates (broadcast).

    ``-10 lambda / ln 10 * (s - u) / |s - u|^2``; zero inside d0, where the model is clamped.
    """
    dx = sx - px
    dy = sy - py
    d2 = dx * dx + dy * dy
    inside = d2 < d0_m * d0_m
    d2 = np.where(inside, 1.0, d2)
    c = -10.0 * exponent / LN10
    return np.where(inside, 0.0, c * dx / d2), np.where(inside, 0.0, c * dy / d2)


def rss_jacobian(source, positions, exponent, d0_m):
    """d rss_mean / d source, one row per position (eq. 15): shape (..., 2)."""
    s = np.asarray(source, float)
    u = np.asarray(positions, float)
    return np.stack(rss_gradient(s[..., 0], s[..., 1], u[..., 0], u[..., 1], exponent, d0_m),
                    axis=-1)


def noise_series(seed: int, uav_id: int, steps: int, sigma_db: float) -> np.ndarray:
    """Shadowing noise eta of UAV ``uav_id`` at steps 1..``steps``: one seeded stream per
    (seed, UAV), read in step order, so the noise at step k is a pure function of
    (seed, id, k) and a whole mission's noise is one draw."""
    rng = np.random.default_rng([seed, STREAM_NOISE, uav_id])
    return sigma_db * rng.standard_normal(steps)


def noise_db(seed: int, uav_id: int, step: int, sigma_db: float) -> float:
    """Shadowing noise eta of UAV ``uav_id`` at ``step`` (>= 1)."""
    if step < 1:
        raise ValueError(f"steps count from 1, not {step}")
    return float(noise_series(seed, uav_id, step, sigma_db)[step - 1])


def measure(seed: int, uav_id: int, step: int, source, position, channel) -> float:
    """One RSS sample in dB, as the UAV's sensor reports it (eq. 3)."""
    mean = rss_mean(source, position, channel.pt_dbm, channel.pl0_db, channel.d0_m,
                    channel.path_loss_exponent)
    return float(mean) + noise_db(seed, uav_id, step, channel.sigma_db)


def uniform_in_disc(rng: np.random.Generator, center, radius: float) -> np.ndarray:
    """A point uniform in the disc (sqrt of a uniform radius keeps the density flat)."""
    r = radius * math.sqrt(rng.uniform())
    a = rng.uniform(-math.pi, math.pi)
    return np.array([center[0] + r * math.cos(a), center[1] + r * math.sin(a)])


def draw_source(seed: int, area) -> np.ndarray:
    """The true source position of the mission with this seed."""
    return uniform_in_disc(np.random.default_rng([seed, STREAM_SOURCE]), area.center_m,
                           area.radius_m)


def draw_guess(seed: int, area) -> np.ndarray:
    """The EKF's initial estimate (the paper: uniform in the search disc, independent of truth)."""
    return uniform_in_disc(np.random.default_rng([seed, STREAM_GUESS]), area.center_m,
                           area.radius_m)
