"""Clock fit: drift and offset recovered from latency-skewed pulses and pings (naive oracle: the truth)."""
from __future__ import annotations

import numpy as np
import pytest

from capture.clock import fit_clock
from capture.errors import AlignmentError


@pytest.mark.parametrize("drift_ppm", [-250.0, 0.0, 100.0])
def test_drift_from_latency_skewed_pulses(drift_ppm):
    rng = np.random.default_rng(3)
    h_true = 5000.0 + np.arange(1200) / 120.0                     # 10 s of 120 Hz pulses
    dev = 42.0 + (1 + drift_ppm * 1e-6) * (h_true - 5000.0)
    h_recv = h_true + 2e-4 + rng.exponential(4e-4, h_true.size)  # USB latency: positive, jittery
    h_recv[rng.choice(h_true.size, 30, replace=False)] += 0.02     # scheduler hiccups
    fit = fit_clock(h_recv, dev)
    assert abs(fit.drift_ppm - drift_ppm) < 1.0
    # Pulses alone: the offset is late by about the minimum latency, and no more.
    assert 0 <= (fit.host_to_device(5000.0) - 42.0) * -1 < 4e-4


def test_offset_from_fast_pings():
    rng = np.random.default_rng(4)
    h = 100.0 + np.arange(600) / 120.0
    dev = 7.0 + (1 + 50e-6) * (h - 100.0)
    hp = np.linspace(100.0, 105.0, 40)
    rtt = 1e-4 + rng.exponential(1e-3, hp.size)
    mid_err = rng.uniform(-0.5, 0.5, hp.size) * rtt                  # reply time somewhere inside the trip
    fit = fit_clock(np.r_[h + rng.exponential(3e-4, h.size), hp + mid_err],
                    np.r_[dev, 7.0 + (1 + 50e-6) * (hp - 100.0)],
                    np.r_[["pulse"] * h.size, ["ping"] * hp.size], rtt_s=np.r_[np.full(h.size, np.nan), rtt])
    assert fit.offset_from == "ping"
    assert abs(fit.host_to_device(102.0) - (7.0 + (1 + 50e-6) * 2.0)) < 2e-4
    assert np.allclose(fit.device_to_host(fit.host_to_device(np.array([101.0, 104.0]))), [101.0, 104.0])


def test_too_few_samples_is_a_user_error():
    with pytest.raises(AlignmentError, match="at least 3"):
        fit_clock(np.array([1.0, 2.0]), np.array([1.0, 2.0]))
