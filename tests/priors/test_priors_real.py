"""The paper's claim on real fits: five tennis serves of one athlete (../shared), phases from an annotation file.

`data/priors/kinematics_tennis_serve.labels.json` holds the phase intervals that `bench/priors_real_tennis.py`
derives from the markers (trial frames). Each serve becomes its own trial; one serve is held out at a time.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

ANNOTATION = Path(__file__).resolve().parents[1] / "data" / "priors" / "kinematics_tennis_serve.labels.json"


def test_phase_spaces_need_fewer_components_on_real_serves(c3d_dir):
    from body import load_body_arrays
    from mocap_ingest.c3d_read import read_trial
    from fit import fit_trials
    from priors.build import BuildConfig, build_prior
    from priors.sources import sequence_from_fit
    from mocap_ingest.annotation import Interval, load_annotation
    from priors.taxonomy import load_taxonomy

    trial = read_trial(c3d_dir / "kineticstoolkit" / "kinematics_tennis_serve.c3d")
    model = load_body_arrays("default")
    (fit,) = fit_trials(model, [trial])
    assert fit.frame_valid.all() and np.nanmedian(fit.marker_residual_mm) < 10.0
    intervals = load_annotation(ANNOTATION).intervals
    tax = load_taxonomy("tennis")
    assert [iv.label for iv in intervals[:4]] == list(tax.submotions)
    seqs = []
    for i in range(0, len(intervals), 4):  # stance, toss, swing, follow-through per serve
        serve = intervals[i:i + 4]
        first, last = serve[0].start, serve[-1].end
        seqs.append(sequence_from_fit(fit, athlete="Derrick", trial_id=f"serve{i // 4 + 1}",
                                      frames=slice(first, last + 1),
                                      intervals=tuple(Interval(v.start - first, v.end - first, v.label) for v in serve)))
    assert len(seqs) == 5
    fewer, equal_k_better = 0, 0
    for s in seqs:
        ev = build_prior(seqs, tax, BuildConfig("tennis", "0.0.1", split_by="trial", held_out=(s.trial_id,)),
                         model).artifact.evaluation
        assert ev["held_out"] == [s.trial_id]
        for m, sm in ev["summary"].items():
            fewer += sm["k_bin_for_same_error"] is not None and sm["k_bin_for_same_error"] < sm["k_general"]
            i3 = ev["k"].index(3)
            equal_k_better += ev["per_bin_vs_general"][m]["bin"][i3] < ev["per_bin_vs_general"][m]["general"][i3]
    # measured 19 of 20 (serve 1's toss ties); at K = 3 the own space wins in every case
    assert fewer >= 17 and equal_k_better >= 18
