"""Regenerate `toy_diving_v1.h5`, a prior artifact in schema 1 (the layout sportscap 0.0.x wrote).

Kept in the repo and read in CI so the schema-1 reader keeps working. Layout (see
docs/prior-artifact-format.md): root attributes format, schema_version=1, name, version, representation,
body_model_id, body_model_digest, taxonomy ('name@version'), spaces (JSON list), content_digest; one group
per space at the root with mean (D,), basis (D, K) and variances (K,).
Run: python tests/data/priors/make_v1_sample.py
"""
from __future__ import annotations

import json
from pathlib import Path

import h5py
import numpy as np

from priors.artifact import compute_digest

OUT = Path(__file__).with_name("toy_diving_v1.h5")


def main() -> None:
    rng = np.random.default_rng(1)
    spaces = ["somersault", "general"]
    with h5py.File(OUT, "w") as f:
        a = f.attrs
        a["format"] = "sportscap.prior"
        a["schema_version"] = 1
        a["name"] = "toy-diving"
        a["version"] = "0.1.0"
        a["representation"] = "smpl_body"
        a["body_model_id"] = "toy-smpl24"
        a["body_model_digest"] = ""
        a["taxonomy"] = "diving@1.0.0"
        a["spaces"] = json.dumps(spaces)
        for i, m in enumerate(spaces):
            g = f.create_group(m)
            q, _ = np.linalg.qr(rng.normal(size=(69, 3 + i)))
            g.create_dataset("mean", data=rng.normal(0, 0.1, 69), track_times=False)
            g.create_dataset("basis", data=q, track_times=False)
            g.create_dataset("variances", data=np.sort(rng.uniform(0.01, 0.2, 3 + i))[::-1], track_times=False)
        a["content_digest"] = compute_digest(f)


if __name__ == "__main__":
    main()
