"""Compare two priors space by space: principal angles between subspaces, variance and size changes."""
from __future__ import annotations

import math

import numpy as np

from priors.space import EmbeddingSpace


def principal_angles_deg(components_a: np.ndarray, components_b: np.ndarray) -> list[float]:
    """(Ka, D), (Kb, D) orthonormal rows -> min(Ka, Kb) principal angles in degrees, ascending."""
    s = np.linalg.svd(components_a @ components_b.T, compute_uv=False)
    return [float(np.degrees(np.arccos(np.clip(v, -1.0, 1.0)))) for v in s]


def diff_spaces(a: EmbeddingSpace, b: EmbeddingSpace) -> dict:
    """JSON-able comparison of priors `a` and `b` (same representation expected; otherwise says so)."""
    out: dict = {"a": f"{a.name}@{a.version}", "b": f"{b.name}@{b.version}", "a_digest": a.digest,
                 "b_digest": b.digest, "same_content": a.digest == b.digest,
                 "representation": [a.representation, b.representation], "spaces": {},
                 "only_in_a": [m for m in a.spaces if m not in b.spaces],
                 "only_in_b": [m for m in b.spaces if m not in a.spaces]}
    if a.dim != b.dim:
        out["error"] = f"dimensions differ ({a.dim} vs {b.dim}); subspaces cannot be compared"
        return out
    for m in a.spaces:
        if m not in b.spaces:
            continue
        sa, sb = a.space(m), b.space(m)
        angles = principal_angles_deg(sa.components, sb.components)
        k = min(sa.num_components, sb.num_components)
        out["spaces"][m] = {
            "k": [sa.num_components, sb.num_components],
            "principal_angles_deg": angles,
            "max_angle_deg": max(angles) if angles else 0.0,
            "eigenvalue_kind": [sa.eigenvalue_kind, sb.eigenvalue_kind],
            "eigenvalue_ratio_b_over_a": (sb.eigenvalues[:k] / np.maximum(sa.eigenvalues[:k], 1e-300)).tolist(),
            "total_variance": [_num(sa.total_variance), _num(sb.total_variance)],
            "n_frames": [sa.n_frames, sb.n_frames],
            "mean_shift": float(np.linalg.norm(sa.mean - sb.mean)),
        }
    return out


def _num(v: float):
    return None if v is None or (isinstance(v, float) and math.isnan(v)) else float(v)


def format_diff(d: dict) -> str:
    lines = [f"{d['a']} -> {d['b']}" + ("  (identical content)" if d["same_content"] else "")]
    if "error" in d:
        return "\n".join(lines + [d["error"]])
    for m, s in d["spaces"].items():
        ang = ", ".join(f"{x:.1f}" for x in s["principal_angles_deg"][:6])
        tv = s["total_variance"]
        tv_txt = f"{tv[0]:.4g} -> {tv[1]:.4g}" if None not in tv else "unknown"
        lines.append(f"{m:>12}: K {s['k'][0]} -> {s['k'][1]}, principal angles (deg) [{ang}"
                     f"{', ...' if len(s['principal_angles_deg']) > 6 else ''}], total variance {tv_txt}, "
                     f"frames {s['n_frames'][0]} -> {s['n_frames'][1]}, mean shift {s['mean_shift']:.4g}")
    for side in ("only_in_a", "only_in_b"):
        if d[side]:
            lines.append(f"{side.replace('_', ' ')}: {', '.join(d[side])}")
    return "\n".join(lines)


__all__ = ["principal_angles_deg", "diff_spaces", "format_diff"]
