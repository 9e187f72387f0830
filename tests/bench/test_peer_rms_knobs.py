"""bench/peer_rms_knobs.py on the shared tennis serve: a row per set of overrides, then the spread."""
from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def test_rows_for_the_defaults_and_each_override_then_the_spread(c3d_dir, capsys):
    sys.path.insert(0, str(REPO / "bench"))
    spec = importlib.util.spec_from_file_location("peer_rms_knobs", REPO / "bench" / "peer_rms_knobs.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    serve = c3d_dir / "kineticstoolkit" / "kinematics_tennis_serve.c3d"
    assert mod.main([str(serve), "--set", "pose_prior_weight=0.5", "--set", "pose_prior_weight=0.5,limit_weight=3"]) == 0
    rows = [line.split("|")[1:-1] for line in capsys.readouterr().out.splitlines()[2:]]
    assert [r[1].strip() for r in rows] == ["defaults", "pose_prior_weight=0.5", "pose_prior_weight=0.5,limit_weight=3",
                                            "spread"]
    a, b = (float(r[2]) for r in rows[:2])
    assert 1.0 < a < 20.0 and 1.0 < b < 20.0 and a != b          # the override changed the fit
    c = float(rows[2][2])
    assert c != b                                                  # both changes of the last row applied
    assert abs(float(rows[3][2]) - (max(a, b, c) - min(a, b, c))) < 0.011
