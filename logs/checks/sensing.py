"""Invariants of what the UAVs measured: every sample plausible for its position and the
recorded truth under the channel model, and no UAV's samples biased as a whole. They hold for
any UAV implementation (ours or a program of another language)."""

from __future__ import annotations

import math
from collections import defaultdict

from logs.checks.base import invariant

SIGMAS = 6.0  # a residual this many standard deviations out: one in ~500 million by chance


@invariant("rss_plausible")
def rss_plausible(view, res) -> None:
    """Each sample's RSS within 6 sigma of the channel model at its position and the
    recorded source (the sensors' channel: ``[truth]`` over ``[channel]``); and each UAV's
    mean residual within 6 sigma / sqrt(n) of zero (a bias the noise hides sample by sample
    shows in the mean). Samples on keys the schedule forged samples on are left out unless
    fused (``motion._own_samples``)."""
    from logs.checks.motion import own_samples
    from swarm.kernel.channel import rss_mean

    truth = view.history.truth()
    if truth is None:
        res.cannot_see("no truth recorded: the samples cannot be held against the source")
        return
    ch = view.scenario.sensor_channel
    sigma = ch.sigma_db
    residuals: dict[int, list[tuple[int, float]]] = defaultdict(list)
    own, _ = own_samples(view)
    for (j, k), s in sorted(own.items()):
        mean = float(rss_mean(truth.source, s.position, ch.pt_dbm, ch.pl0_db, ch.d0_m,
                              ch.path_loss_exponent))
        r = s.rss_db - mean
        residuals[j].append((k, r))
        if abs(r) > SIGMAS * sigma:
            res.fail(k, view.keys.rss(j), s.seq,
                     f"uav {j}'s rss at step {k} is {r:+.1f} dB off the channel model at its "
                     f"position (more than {SIGMAS:g} sigma = {SIGMAS * sigma:.1f} dB)")
    for j, rs in sorted(residuals.items()):
        n = len(rs)
        bias = sum(r for _, r in rs) / n
        if n >= 4 and abs(bias) > SIGMAS * sigma / math.sqrt(n):
            res.fail(rs[-1][0], view.keys.rss(j), None,
                     f"uav {j}'s {n} samples are {bias:+.2f} dB off the channel model on "
                     f"average (more than {SIGMAS:g} sigma / sqrt(n) = "
                     f"{SIGMAS * sigma / math.sqrt(n):.2f} dB): a biased sensor")
    res.detail = (f"{sum(len(v) for v in residuals.values())} samples of "
                  f"{len(residuals)} UAVs within {SIGMAS:g} sigma of the channel model")
