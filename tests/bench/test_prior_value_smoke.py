"""Smoke test of bench/prior_value.py at its --tiny size: the whole lab path runs and reports every figure."""
from __future__ import annotations

import importlib.util
import json
import math
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def _bench():
    spec = importlib.util.spec_from_file_location("prior_value", REPO / "bench" / "prior_value.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod   # dataclasses look their module up while the class is made
    spec.loader.exec_module(mod)
    return mod


def test_prior_value_runs_the_lab_path_at_a_tiny_size(tmp_path, capsys):
    out = tmp_path / "figures.json"
    rc = _bench().main(["--tiny", "--sports", "diving", "--n-train", "16", "--n-test", "8", "--curve", "8",
                        "--curve-epochs", "3", "--work", str(tmp_path / "work"), "--json", str(out)])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "built value-diving@1.0.0 from the training athletes only" in printed
    (res,) = json.loads(out.read_text())
    # the prior is built from the training athletes' sessions; the held-out athletes never reach the store
    assert res["store_sessions"] and not set(res["store_sessions"]) & set(res["test_sessions"])
    assert {"take-off", "somersault", "general"} <= set(res["k"])
    assert [r["row"] for r in res["rows"]] == ["w/o L_prior", "semantic"]
    for r in res["rows"]:
        a = r["eval"]["auto"]
        assert 0.0 <= a["pck@0.3"] <= a["pck@0.5"] <= 1.0 and math.isfinite(a["pa_mpjpe_mm"])
        assert r["steps"] == 2 and r["seconds_per_step"] > 0
        assert "2" in r["eval"]["groups"]          # the back dive group, which no training athlete dives
        assert set(r["eval"]["cls"]["single"]) >= {"all", "take-off"}
        assert set(r["eval"]["cls"]["timed"]) == set(r["eval"]["cls"]["single"])   # dive order + durations
    assert 0.0 <= res["baseline"]["pck@0.5"] <= 1.0
    assert {(c["n"], c["row"]) for c in res["curve"]} == {(8, "w/o L_prior"), (8, "semantic")}
    assert {c["steps"] for c in res["curve"]} == {3}        # --curve-epochs 3: 3 epochs of 8 images, batch 8
    assert res["class_weights"] == "balanced"               # the bench's default sub-motion loss
    # the Markdown tables (docs/results.md) come back from the JSON alone
    assert _bench().main(["--report", str(out)]) == 0
    table = capsys.readouterr().out
    assert "| mean-pose baseline |" in table and "| w/o L_prior (L_data, Multi, -) | resnet18 | 1 |" in table


def test_motion_blur_sub_frames_skip_slow_and_invalid_neighbours():
    import numpy as np

    T = 10
    poses = np.zeros((T, 72))
    poses[:, 0] = np.radians(np.arange(T) * 6.0)      # the root turns 6 deg per frame
    poses[:5, 0] = 0.0                                 # still for the first frames
    poses[8] = np.nan                                  # an invalid fit frame (the fitter writes NaN)
    valid = np.isfinite(poses).all(1)
    P, Tr, blur = _bench()._subframes(poses, np.zeros((T, 3)), valid, np.array([2, 6, 7]), 120.0, 1 / 60, 2.0)
    np.testing.assert_array_equal(blur, [False, True, False])   # still; turning; next to the NaN frame
    assert np.isfinite(P).all() and P.shape == (3, 3, 72)
    np.testing.assert_array_equal(P[0, 0], P[0, 1])            # no blur: the middle pose repeated
    assert P[1, 0, 0] < P[1, 1, 0] < P[1, 2, 0]                 # blur: the neighbours in time order
