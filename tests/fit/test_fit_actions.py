"""`fit.actions` from Python: `show` and `export` return frozen dataclasses, the same figures the CLI prints."""
from __future__ import annotations

import dataclasses

import pytest

from test_fit_cli import fast_config, stored  # noqa: F401 (the fixtures: a toy model and one stored trial)


def test_show_and_export_return_dataclasses(stored):
    from fit import fit_store
    from fit.actions import ExportedFit, FitSummary, export, show

    [outcome] = fit_store(stored["store"], stored["trial"], body_model=stored["npz"], layout=stored["layout"])
    s = show(outcome.fit_id, store=stored["store"])
    assert isinstance(s, FitSummary) and s.fit_id == outcome.fit_id and s.trial_id == stored["trial"]
    assert s.layout == "toy" and s.quality["residual_median_mm"] == round(s.quality["residual_median_mm"], 4)
    assert list(s.to_dict())[:6] == ["fit_id", "trial_id", "subject", "body_model", "layout", "code_version"]
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.fit_id = "other"

    amass = export(outcome.fit_id, stored["tmp"] / "a.npz", store=stored["store"], body_model=stored["npz"])
    assert isinstance(amass, ExportedFit) and amass.format == "amass" and amass.frames == 90
    assert amass.pose_width == 156 and amass.markers is None and amass.path == stored["tmp"] / "a.npz"
    assert list(amass.to_dict()) == ["fit_id", "format", "path", "frames", "rate_hz", "pose_width", "betas", "gender",
                                     "surface_model_type"]
    assert export(outcome.fit_id, stored["tmp"] / "b.npz", store=stored["store"], body_model=stored["npz"],
                  pose_width=72).pose_width == 72
    c3d = export(outcome.fit_id, stored["tmp"] / "v.c3d", store=stored["store"], body_model=stored["npz"])
    assert c3d.format == "c3d" and c3d.frames == 90 and c3d.rate_hz == 120.0 and c3d.markers > 0
    assert list(c3d.to_dict()) == ["fit_id", "format", "path", "frames", "rate_hz", "markers"]
