"""Keyframed sports moves and their realization as smooth per-frame channel curves.

A `Move` is a sequence of sub-motion `Segment`s (take-off, somersault-tuck, entry, ...); each segment holds
`Key`s: a time inside the segment (seconds) and the anatomical channels it sets (degrees; pelvis position
px/py/pz in metres, see `poses`). Each channel is interpolated on its own keys with a monotone cubic
(PCHIP: C1, never overshoots a key, so a knee keyed 0 never hyper-extends), which gives smooth motion
without pops. Airborne stretches are ballistic: the pelvis follows a parabola under gravity between the
take-off key and the next position key (the entry or landing anchor), whatever the tempo makes the flight
time. Per-athlete variation (tempo, amplitude, style) is applied here, by `realize_move`.

Variation is coherent, as in real athletes: most of it moves whole anatomical synergies (both legs flex
together, the arms reach together, the trunk curls with the neck; `SYNERGIES`) and only a share
(`Variation.independent`, of the std) is independent per channel. Per-channel independent noise on every
channel would be a high-dimensional, athlete-specific floor that no low-dimensional pose space can model.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np
from scipy.interpolate import PchipInterpolator

from simulate.poses import CHANNELS, JOINT_CHANNELS, NEUTRAL, expand_sides

__all__ = ["Key", "Segment", "Move", "Variation", "Clip", "realize_move", "smooth_noise", "GRAVITY", "SYNERGIES",
           "synergy_matrix", "coherent_normal"]

GRAVITY = 9.81  # m/s^2

# Groups of channels that vary together (unsided names: both sides share the mode, loading 1 each).
SYNERGIES: dict[str, tuple[str, ...]] = {
    "leg_flexion": ("hip_flex", "knee", "ankle"),
    "leg_abduction": ("hip_abd", "hip_rot"),
    "arm_reach": ("arm_elev", "arm_fwd", "elbow"),
    "arm_roll": ("arm_twist", "wrist", "collar"),
    "trunk_flexion": ("spine_flex", "neck_flex"),
    "trunk_axial": ("spine_bend", "spine_twist", "neck_twist"),
}


def synergy_matrix() -> np.ndarray:
    """(C, G) 0/1 loadings of JOINT_CHANNELS on the SYNERGIES modes; every joint channel is in exactly one."""
    M = np.zeros((len(JOINT_CHANNELS), len(SYNERGIES)))
    for g, names in enumerate(SYNERGIES.values()):
        for c in expand_sides({n: 0.0 for n in names}):
            M[JOINT_CHANNELS.index(c), g] = 1.0
    return M


_SYNERGY = synergy_matrix()


def coherent_normal(rng: np.random.Generator, std: float, independent: float = 1.0, rows: int | None = None) -> np.ndarray:
    """Normal draws over JOINT_CHANNELS, (C,) or (rows, C), std `std` per channel: a share `independent` of the
    std per channel, the rest shared by the channel's synergy (its mode value, same on both sides)."""
    shape = () if rows is None else (rows,)
    if independent >= 1.0:
        return rng.normal(0.0, std, size=shape + (len(JOINT_CHANNELS),))
    z = rng.normal(0.0, std * np.sqrt(1.0 - independent ** 2), size=shape + (_SYNERGY.shape[1],))
    return z @ _SYNERGY.T + rng.normal(0.0, std * independent, size=shape + (len(JOINT_CHANNELS),))


@dataclass(frozen=True)
class Key:
    """Channel values at time `t` seconds after the start of its segment (tempo-scaled with it)."""

    t: float
    values: Mapping[str, float]

    @staticmethod
    def at(t: float, **values: float) -> "Key":
        """`Key.at(0.2, knee=40, hip_flex_l=30)`: unsided names set both sides."""
        return Key(float(t), expand_sides(values))


@dataclass(frozen=True)
class Segment:
    """One sub-motion. `contact`: the body's lowest point rests on the floor at `floor_y` metres (feet,
    or hands in a handspring); `airborne`: ballistic flight. Neither: free (e.g. diving entry continues
    the flight)."""

    label: str
    duration: float
    keys: tuple[Key, ...]
    contact: bool = True
    airborne: bool = False
    floor_y: float = 0.0
    variant: str = ""          # e.g. "tuck" / "pike" for a somersault: recorded in the ground truth


@dataclass(frozen=True)
class Move:
    """A whole move (one trial's worth or one part of it): its segments in order."""

    name: str
    sport: str
    segments: tuple[Segment, ...]

    @property
    def duration(self) -> float:
        return float(sum(s.duration for s in self.segments))

    def then(self, other: "Move", name: str | None = None) -> "Move":
        """Concatenate two moves (boxing combinations, a run into a handspring)."""
        return Move(name or f"{self.name}+{other.name}", self.sport, self.segments + other.segments)


@dataclass(frozen=True)
class Variation:
    """How one athlete (and one trial) departs from the keyed move.

    tempo:        segment durations are multiplied by tempo * segment_jitter (one factor per segment).
    gains:        channel -> amplitude factor about the channel's neutral value (joint channels only).
    bias_deg:     channel -> constant style offset, degrees.
    key_jitter_deg: std of independent per-key noise on joint channels, degrees.
    noise_deg:    amplitude of smooth (0.3-2 Hz) style noise added to every joint channel, degrees.
    independent:  share (of the std) of key jitter and style noise drawn per channel; the rest moves the
                  channel's synergy (see `SYNERGIES`). 1.0 = every channel on its own.
    """

    tempo: float = 1.0
    segment_jitter: tuple[float, ...] = ()
    gains: Mapping[str, float] = field(default_factory=dict)
    bias_deg: Mapping[str, float] = field(default_factory=dict)
    key_jitter_deg: float = 0.0
    noise_deg: float = 0.0
    independent: float = 1.0


@dataclass(frozen=True, eq=False)
class Clip:
    """A realized move sampled at `rate_hz`. T frames.

    channels: name -> (T,) float64 (degrees; px/py/pz metres, heading frame).
    phases:   (label, start_frame, end_frame) per segment, end exclusive, covering 0..T.
    contact:  (T,) bool, floor_y (T,) metres: frames whose lowest body point is on the floor at floor_y.
    airborne: (T,) bool.
    """

    name: str
    sport: str
    rate_hz: float
    channels: dict[str, np.ndarray]
    phases: tuple[tuple[str, int, int], ...]
    contact: np.ndarray
    floor_y: np.ndarray
    airborne: np.ndarray

    @property
    def num_frames(self) -> int:
        return int(self.contact.shape[0])


def smooth_noise(num_frames: int, rate_hz: float, num_channels: int, rng: np.random.Generator,
                 amplitude: float, f_lo: float = 0.3, f_hi: float = 2.0, terms: int = 3) -> np.ndarray:
    """(T, C) smooth random curves: sums of `terms` sinusoids with random frequency (Hz) and phase.

    Each column has RMS about `amplitude / sqrt(2)` (the peak of a single term would be `amplitude`).
    """
    t = np.arange(num_frames) / rate_hz
    freq = rng.uniform(f_lo, f_hi, size=(terms, num_channels))
    phase = rng.uniform(0, 2 * np.pi, size=(terms, num_channels))
    w = rng.uniform(0.5, 1.0, size=(terms, num_channels))
    w /= np.sqrt((w ** 2).sum(axis=0, keepdims=True))
    return amplitude * np.einsum("kc,tkc->tc", w, np.sin(2 * np.pi * freq[None] * t[:, None, None] + phase[None]))


def _segment_times(move: Move, var: Variation) -> np.ndarray:
    jit = np.ones(len(move.segments)) if not var.segment_jitter else np.asarray(var.segment_jitter, float)
    if jit.shape != (len(move.segments),):
        raise ValueError(f"segment_jitter has {jit.size} factors for {len(move.segments)} segments")
    scales = var.tempo * jit
    durations = np.array([s.duration for s in move.segments]) * scales
    return np.concatenate([[0.0], np.cumsum(durations)]), scales


def _channel_keys(move: Move, starts: np.ndarray, scales: np.ndarray, var: Variation,
                  rng: np.random.Generator) -> dict[str, list[tuple[float, float]]]:
    keys: dict[str, list[tuple[float, float]]] = {c: [] for c in CHANNELS}
    col = {c: i for i, c in enumerate(JOINT_CHANNELS)}
    for seg, t0, sc in zip(move.segments, starts[:-1], scales):
        for key in seg.keys:
            t = t0 + min(key.t, seg.duration) * sc
            # one draw per key: a keyed pose varies as a whole (a tighter tuck flexes hips, knees and ankles)
            jit = coherent_normal(rng, var.key_jitter_deg, var.independent) \
                if var.key_jitter_deg and var.independent < 1.0 else None
            for c, v in key.values.items():
                if c in JOINT_CHANNELS:
                    n = NEUTRAL[c]
                    v = n + var.gains.get(c, 1.0) * (v - n) + var.bias_deg.get(c, 0.0)
                    if jit is not None:
                        v += jit[col[c]]
                    elif var.key_jitter_deg:
                        v += rng.normal(0.0, var.key_jitter_deg)
                keys[c].append((t, float(v)))
    for c in JOINT_CHANNELS:  # a channel no key mentions still carries the athlete's style offset
        if not keys[c] and var.bias_deg.get(c, 0.0):
            keys[c].append((0.0, NEUTRAL[c] + var.bias_deg[c]))
    return keys


def _interp(keys: Sequence[tuple[float, float]], t: np.ndarray, default: float) -> np.ndarray:
    if not keys:
        return np.full(t.shape, default)
    kt, kv = np.array(sorted(keys, key=lambda k: k[0])).T
    kt, idx = np.unique(kt, return_index=True)  # a later duplicate time would make PCHIP fail; first wins
    kv = kv[idx]
    if kt.size == 1:
        return np.full(t.shape, kv[0])
    return PchipInterpolator(kt, kv, extrapolate=False)(np.clip(t, kt[0], kt[-1]))


def _ballistic(keys: dict[str, list[tuple[float, float]]], starts: np.ndarray, move: Move) -> list:
    """Replace the pelvis keys of each airborne run by a parabola through take-off and the next anchor.

    Returns the flights as (t0, t_end, p0 (3,), v0 (3,)), for sampling the parabola exactly."""
    flights = []
    segs = move.segments
    i = 0
    while i < len(segs):
        if not segs[i].airborne:
            i += 1
            continue
        j = i
        while j + 1 < len(segs) and (segs[j + 1].airborne or not segs[j + 1].contact):
            j += 1
        t0, t_end = starts[i], starts[j + 1]
        pos = {c: keys[c] for c in ("px", "py", "pz")}
        p0 = np.array([_interp([k for k in pos[c] if k[0] <= t0 + 1e-9], np.array([t0]), NEUTRAL[c])[0]
                       for c in pos])
        later = sorted(k[0] for k in pos["py"] if k[0] > t0 + 0.05)
        if not later:
            raise ValueError(f"move {move.name!r}: airborne segment {segs[i].label!r} has no landing/entry anchor")
        t1 = later[0]
        p1 = np.array([_interp(pos[c], np.array([t1]), NEUTRAL[c])[0] for c in pos])
        dt = t1 - t0
        v0 = (p1 - p0) / dt
        v0[1] += 0.5 * GRAVITY * dt          # y(t1) = y0 + vy dt - g dt^2 / 2 = y1
        span_end = max(t_end, t1)
        ts = np.linspace(t0, span_end, max(3, int(np.ceil((span_end - t0) * 40)) + 1))
        s = ts - t0
        path = p0[None] + v0[None] * s[:, None]
        path[:, 1] -= 0.5 * GRAVITY * s ** 2
        for axis, c in enumerate(("px", "py", "pz")):
            kept = [k for k in keys[c] if k[0] < t0 - 1e-9 or k[0] > span_end + 1e-9]
            keys[c] = kept + [(float(a), float(b)) for a, b in zip(ts, path[:, axis])]
        flights.append((t0, span_end, p0, v0))
        i = j + 1
    return flights


def realize_move(move: Move, rate_hz: float, var: Variation = Variation(),
                 rng: np.random.Generator | None = None) -> Clip:
    """Sample `move` at `rate_hz` with the athlete/trial `var`; deterministic for a given `rng` state."""
    rng = np.random.default_rng(0) if rng is None else rng
    starts, scales = _segment_times(move, var)
    keys = _channel_keys(move, starts, scales, var, rng)
    flights = _ballistic(keys, starts, move)
    T = max(2, int(round(starts[-1] * rate_hz)))
    t = np.arange(T) / rate_hz
    channels = {c: _interp(keys[c], t, NEUTRAL[c]) for c in CHANNELS}
    for t0, t1, p0, v0 in flights:    # the keys only approximate the parabola; sample it exactly
        inside = (t >= t0) & (t <= t1)
        s = t[inside] - t0
        for axis, c in enumerate(("px", "py", "pz")):
            channels[c][inside] = p0[axis] + v0[axis] * s - (0.5 * GRAVITY * s ** 2 if axis == 1 else 0.0)
    if var.noise_deg:
        r = float(np.clip(var.independent, 0.0, 1.0))
        noise = smooth_noise(T, rate_hz, len(JOINT_CHANNELS), rng, var.noise_deg * r)
        if r < 1.0:  # the coherent share: one smooth curve per synergy, shared by its channels
            noise += smooth_noise(T, rate_hz, _SYNERGY.shape[1], rng, var.noise_deg * np.sqrt(1 - r * r)) @ _SYNERGY.T
        for k, c in enumerate(JOINT_CHANNELS):
            channels[c] = channels[c] + noise[:, k]
    bounds = np.clip(np.round(starts * rate_hz).astype(int), 0, T)
    bounds[-1] = T
    phases = tuple((s.label, int(a), int(b)) for s, a, b in zip(move.segments, bounds[:-1], bounds[1:]))
    contact = np.zeros(T, bool)
    airborne = np.zeros(T, bool)
    floor_y = np.zeros(T)
    for s, (_, a, b) in zip(move.segments, phases):
        contact[a:b] = s.contact and not s.airborne
        airborne[a:b] = s.airborne
        floor_y[a:b] = s.floor_y
    return Clip(move.name, move.sport, float(rate_hz), channels, phases, contact, floor_y, airborne)
