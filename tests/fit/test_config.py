"""fit.config.parse_changes: the benches' KEY=VALUE overrides, typed as the fields they set."""
from __future__ import annotations

import pytest

from core.errors import UserInputError
from fit.config import FitConfig, parse_changes


def test_changes_take_the_type_of_their_field():
    ch = parse_changes("anneal=1/0.5, calib_iters=12,solver=numpy,restart_out_of_range=false,lost_mm=40")
    assert ch == {"anneal": (1.0, 0.5), "calib_iters": 12, "solver": "numpy", "restart_out_of_range": False,
                  "lost_mm": 40.0}
    assert type(ch["lost_mm"]) is float and type(ch["calib_iters"]) is int
    cfg = FitConfig(**ch)
    assert cfg.anneal == (1.0, 0.5) and cfg.calib_iters == 12 and not cfg.restart_out_of_range
    assert parse_changes("") == {}


@pytest.mark.parametrize("text, says", [
    ("calib_frame=3", "unknown key 'calib_frame'"),
    ("calib_frames=x", "calib_frames must be a whole number"),
    ("calib_frames=2.5", "calib_frames must be a whole number"),
    ("lost_mm=far", "lost_mm must be a number"),
    ("refine_iters", "expected KEY=VALUE"),
    ("restart_out_of_range=maybe", "true or false"),
    ("anneal=1/half", "numbers separated by '/'"),
])
def test_a_bad_change_is_one_clear_error(text, says):
    with pytest.raises(UserInputError, match=says) as exc:
        parse_changes(text)
    assert text.split(",")[0] in str(exc.value)
