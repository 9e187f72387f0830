"""`FitConfig`: every knob of the fitter in one frozen dataclass; its dict is part of a fit's identity."""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from body.markers.layouts import DEFAULT_OFFSET_M
from core.errors import UserInputError

__all__ = ["FitConfig", "SOLVERS", "parse_changes"]

SOLVERS = ("compiled", "numpy")
# Keys older fit configs carried that no longer change anything: dropped when such a config is read back.
_RETIRED = ("device",)  # the numpy fitter's always-refused --device cuda


@dataclass(frozen=True)
class FitConfig:
    """Weights are relative to a marker residual of `data_sigma_m`; angles in radians, lengths in metres."""

    # stage 1: subject calibration
    num_betas: int = 10                 # shape coefficients fitted (capped at the model's count)
    calib_frames: int = 24              # frames spread over the subject's trials
    anneal: tuple[float, ...] = (1.0, 0.5, 0.25, 0.125)   # prior weight multipliers, one solve each (MoSh++)
    calib_iters: int = 6                # Gauss-Newton iterations per anneal step
    skin_distance_m: float = DEFAULT_OFFSET_M    # marker centre above the skin when the layout gives none
    drift_sigma_m: float = 0.01         # marker slide on the surface costs 1 at this distance from its layout vertex
    skin_sigma_m: float = 0.01          # fitted height above the skin costs 1 at this change from the layout's
    betas_weight: float = 1.0           # weight of |betas|^2 (unit-variance shape space)
    placement_refits: int = 1           # then: track the trials as stage 2 does, re-solve each marker's point
    refit_frames: int = 6000            # ... from at most this many frames in all (evenly spaced windows beyond)
    # both stages
    data_sigma_m: float = 0.01          # a marker residual of this size costs 1
    robust_sigma_m: float = 0.03        # Geman-McClure scale: residuals well above it are down-weighted
    outlier_mm: float = 40.0            # residual over this flags the marker in that frame
    pose_prior_weight: float = 1.0
    prior_stiff_max: float = 3.0        # stage 2: the pose prior stiffens x (markers / visible) up to this; hidden
                                        # joints are held by the temporal term, so the pull to the mean stays mild
    limit_weight: float = 10.0
    # stage 2: motion
    key_stride: int = 8                 # frames between the sequentially tracked key frames
    segment_keys: int = 32              # keys per independently started segment (segments run side by side)
    lost_mm: float = 20.0               # a key whose robust RMS residual exceeds this is re-initialized cold
    restart_out_of_range: bool = True   # a key with a joint far past its limits is re-solved from the last pose
    chain_iters: int = 5                # iterations per key frame (warm start, constant velocity)
    level_iters: int = 2                # iterations per in-between frame (warm start, interpolation)
    cold_iters: int = 25                # iterations for the first frame of a trial (rigid init)
    interp_tol_mm: float = 0.3          # an in-between frame keeps its interpolated pose if that fits within this
    interp_max_gap: int = 4             # ... of its neighbours' robust RMS residual (gaps up to this; < 0 tol: never)
    refine_iters: int = 0               # final batched sweeps with both neighbours fixed
    temporal_rot_rad_s: float = 4.0     # typical joint speed: temporal term costs 1 at this speed x gap
    temporal_trans_m_s: float = 2.0
    temporal_hidden_gain: float = 3.0   # a joint whose markers are all hidden: temporal sigma / (1 + this)
    hidden_velocity_tau_s: float = 0.1  # ... and its last measured velocity fades with this time constant
    min_markers: int = 3                # fewer usable markers: the frame is left NaN and flagged
    chunk_frames: int = 1200            # frames per resumable chunk on disk
    solver: str = "compiled"            # "compiled" (numba, fit.compiled) or "numpy" (fit.solver, the reference)

    def __post_init__(self) -> None:
        for name in ("num_betas", "calib_frames", "key_stride", "chunk_frames", "min_markers", "refit_frames"):
            if getattr(self, name) < 1:
                raise UserInputError(f"fit config: {name} must be >= 1, got {getattr(self, name)}")
        if self.placement_refits < 0:
            raise UserInputError(f"fit config: placement_refits must be >= 0, got {self.placement_refits}")
        if self.solver not in SOLVERS:
            raise UserInputError(f"fit config: solver must be one of {', '.join(SOLVERS)}, got {self.solver!r}")

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["anneal"] = list(self.anneal)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "FitConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        d = {k: v for k, v in d.items() if k not in _RETIRED}
        unknown = set(d) - known
        if unknown:
            raise UserInputError(f"fit config: unknown keys {sorted(unknown)}")
        if "anneal" in d:
            d["anneal"] = tuple(float(a) for a in d["anneal"])
        return cls(**d)

    def identity(self) -> dict[str, Any]:
        """The part of the config that changes results. The solver does not: the compiled one and the numpy
        reference agree to 1e-6 rad (tests/fit/test_compiled_solver.py), so a fit stored by one is the same
        fit for the other and is not recomputed."""
        d = self.to_dict()
        d.pop("solver")
        return d


def parse_changes(text: str) -> dict[str, Any]:
    """"calib_iters=12,robust_sigma_m=0.05" -> {"calib_iters": 12, "robust_sigma_m": 0.05}: FitConfig changes
    typed as the fields they set (anneal: "1/0.5/0.25"); a bad pair, an unknown key or a value of the wrong
    type is a UserInputError naming it."""
    fields = {f.name: f for f in dataclasses.fields(FitConfig)}
    defaults = FitConfig()
    out: dict[str, Any] = {}
    for kv in (x.strip() for x in text.split(",") if x.strip()):
        key, sep, value = (y.strip() for y in kv.partition("="))
        if not sep or not key:
            raise UserInputError(f"fit config change {kv!r}: expected KEY=VALUE")
        if key not in fields:
            raise UserInputError(f"fit config change {kv!r}: unknown key {key!r}")
        kind = type(getattr(defaults, key))
        try:
            if kind is tuple:
                out[key] = tuple(float(a) for a in value.split("/"))
            elif kind is bool:
                out[key] = {"true": True, "false": False}[value.lower()]
            else:
                out[key] = kind(value)
        except (KeyError, ValueError):
            want = {tuple: "numbers separated by '/'", bool: "true or false", int: "a whole number",
                    float: "a number"}.get(kind, "text")
            raise UserInputError(f"fit config change {kv!r}: {key} must be {want}") from None
    return out
