"""Clock offset and drift between the sync box and the host: a robust line through (host, device) times.

The model is `device_s = device_ref_s + slope * (host_s - host_ref_s)`; `drift_ppm = (slope - 1) * 1e6` is
how much faster the box's crystal runs than the host clock. Two kinds of samples feed it:

- PING round trips: host send/receive times bracket the device time in the reply; the midpoint is unbiased
  when the link is symmetric, with an error of at most half the round trip.
- PULSE events: the host receive time lags the pulse by the (positive, jittery) link latency, so they fix
  the slope well but their intercept is late by the mean latency.

The slope is fitted (Huber IRLS, scale from the MAD) through the upper envelope of the pulses: the least
delayed sample of each stretch of time, so scheduling hiccups of a loaded host (one-sided, ms-sized) do
not tilt the line. The offset comes from the fastest pings when there are pings, else from the pulse
envelope (then `offset_from` says "pulse"): also when even the fastest ping took over 2 ms.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from capture.errors import AlignmentError

KINDS = ("ping", "pulse")


@dataclass(frozen=True)
class ClockFit:
    """device_s = device_ref_s + slope * (host_s - host_ref_s). Times in seconds (host: monotonic clock)."""

    host_ref_s: float
    device_ref_s: float
    slope: float
    offset_from: str          # "ping" or "pulse" (pulse: device time includes the mean link latency)
    n_samples: int
    n_outliers: int           # envelope samples given < 0.5 weight by the robust fit
    residual_rms_us: float    # RMS of the inlier envelope residuals, microseconds
    span_s: float             # host-time span of the samples: drift is only as good as this is long

    @property
    def drift_ppm(self) -> float:
        return (self.slope - 1.0) * 1e6

    def host_to_device(self, host_s: np.ndarray | float) -> np.ndarray:
        """Device time (s) at host monotonic time `host_s` (any shape)."""
        return self.device_ref_s + self.slope * (np.asarray(host_s, dtype=np.float64) - self.host_ref_s)

    def device_to_host(self, device_s: np.ndarray | float) -> np.ndarray:
        """Host monotonic time (s) at device time `device_s` (any shape)."""
        return self.host_ref_s + (np.asarray(device_s, dtype=np.float64) - self.device_ref_s) / self.slope

    def to_dict(self) -> dict:
        return {
            "host_ref_s": self.host_ref_s, "device_ref_s": self.device_ref_s, "slope": self.slope,
            "drift_ppm": self.drift_ppm, "offset_from": self.offset_from, "n_samples": self.n_samples,
            "n_outliers": self.n_outliers, "residual_rms_us": self.residual_rms_us, "span_s": self.span_s,
        }


def _huber_line(x: np.ndarray, y: np.ndarray, huber_k: float = 1.5, iterations: int = 30) -> tuple[float, float, np.ndarray]:
    """Huber IRLS fit y = c0 + c1 x; returns (c0, c1, weights). Scale from the MAD of the residuals."""
    A = np.stack([np.ones_like(x), x], axis=1)
    w = np.ones_like(x)
    coef = np.zeros(2)
    for _ in range(iterations):
        sw = np.sqrt(w)
        new, *_ = np.linalg.lstsq(A * sw[:, None], y * sw, rcond=None)
        r = y - A @ new
        scale = 1.4826 * np.median(np.abs(r - np.median(r))) + 1e-9
        u = np.abs(r) / (huber_k * scale)
        w = np.where(u <= 1.0, 1.0, 1.0 / np.maximum(u, 1e-12))
        done = np.allclose(new, coef, rtol=0, atol=1e-13)
        coef = new
        if done:
            break
    return float(coef[0]), float(coef[1]), w


def _upper_envelope(x: np.ndarray, y: np.ndarray, n_bins: int) -> np.ndarray:
    """Index of the sample with the largest y - line(x) in each of `n_bins` equal-count bins along x.

    Pulse receive times are late by the link latency (>= 0), so the device-vs-host points lie on or below
    the true line: its upper envelope is the least-delayed sample of each stretch of time.
    """
    idx = np.arange(x.size)
    _, slope, _ = _huber_line(x, y)
    for _ in range(3):
        r = y - slope * x
        picks = np.array([b[np.argmax(r[b])] for b in np.array_split(idx, n_bins) if b.size])
        _, slope, _ = _huber_line(x[picks], y[picks])
    return picks


def fit_clock(host_s: np.ndarray, device_s: np.ndarray, kind: np.ndarray | None = None, *,
              rtt_s: np.ndarray | None = None, max_ping_rtt_s: float = 0.002) -> ClockFit:
    """Robust clock fit.

    host_s:   (N,) float64, host monotonic seconds (ping midpoint or pulse receive time)
    device_s: (N,) float64, device seconds
    kind:     (N,) str, "ping" or "pulse" per sample (default: all "pulse")
    rtt_s:    (N,) float64, round-trip time of each ping (NaN for pulses); pings with the shortest round
              trips (lowest quartile) set the offset, if the fastest took <= `max_ping_rtt_s`.

    The slope comes from the upper envelope of the pulses when there are >= 20 of them (latency-free),
    else from a Huber fit of the pings; the offset from the fastest pings, else from the pulse envelope.
    """
    host = np.asarray(host_s, dtype=np.float64).ravel()
    dev = np.asarray(device_s, dtype=np.float64).ravel()
    kinds = np.full(host.shape, "pulse") if kind is None else np.asarray(kind).ravel()
    rtt = np.full(host.shape, np.nan) if rtt_s is None else np.asarray(rtt_s, dtype=np.float64).ravel()
    if not (host.shape == dev.shape == kinds.shape == rtt.shape):
        raise ValueError(f"host {host.shape}, device {dev.shape}, kind {kinds.shape}, rtt {rtt.shape} must match")
    ok = np.isfinite(host) & np.isfinite(dev)
    host, dev, kinds, rtt = host[ok], dev[ok], kinds[ok], rtt[ok]
    if host.size < 3 or np.ptp(host) <= 0:
        raise AlignmentError(f"need at least 3 timed samples over a non-zero span to fit the box clock, got {host.size}")
    h0, d0 = float(np.median(host)), float(np.median(dev))
    x, y = host - h0, dev - d0 - (host - h0)  # fit slope - 1: keeps the numbers small
    pulse, ping = kinds == "pulse", kinds == "ping"
    if pulse.sum() >= 20:
        picks = np.flatnonzero(pulse)[_upper_envelope(x[pulse], y[pulse], n_bins=max(5, min(50, int(pulse.sum()) // 8)))]
    else:
        picks = np.flatnonzero(ping if ping.sum() >= 3 else pulse | ping)
    c0, c1, w = _huber_line(x[picks], y[picks])
    resid = y[picks] - (c0 + c1 * x[picks])
    inl = w >= 0.5
    src = "pulse"
    pr = rtt[ping]
    fastest = float(np.nanmin(pr)) if np.isfinite(pr).any() else (0.0 if ping.any() else np.inf)
    # A ping bounds the offset by half its round trip; the pulse envelope is late by the minimum link
    # latency (~0.1 ms on a pty, up to ~1 ms on USB). Pings win only when one of them was fast.
    if ping.sum() >= 1 and (fastest <= max_ping_rtt_s or pulse.sum() < 20):
        src = "ping"
        fast = ping & (np.nan_to_num(rtt, nan=np.inf) <= np.nanquantile(pr, 0.25)) if np.isfinite(pr).any() else ping
        c0 = float(np.median(y[fast] - c1 * x[fast]))
    return ClockFit(
        host_ref_s=h0,
        device_ref_s=d0 + c0,
        slope=1.0 + c1,
        offset_from=src,
        n_samples=int(host.size),
        n_outliers=int(np.sum(~inl)),
        residual_rms_us=float(np.sqrt(np.mean(resid[inl] ** 2)) * 1e6) if inl.any() else float("nan"),
        span_s=float(np.ptp(host)),
    )


__all__ = ["ClockFit", "fit_clock"]
