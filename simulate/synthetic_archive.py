"""A simulated lab archive for the distributed-fit tests and bench/fit_archive.py: sessions of athletes, each
athlete one body (the same betas and marker placement in all of their trials), ingested into a store."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from body.arrays import SMPLArrays
from simulate.synthetic_trial import make_synthetic_trial, plausible_layout

__all__ = ["Archive", "write_synthetic_archive"]


@dataclass(frozen=True)
class Archive:
    store: Path
    layout: Path            # the layout file all trials were made with
    sessions: tuple[str, ...]
    trials: int
    frames: int             # in all


def write_synthetic_archive(root: str | Path, model: SMPLArrays, *, sessions: int = 1, athletes: int = 2,
                            trials_per_athlete: int = 2, frames: int = 90, noise_m: float = 0.001,
                            seed: int = 0) -> Archive:
    """C3D files under root/c3d/<session>/ ingested into root/store (one session per folder); the layout in
    root/layout.json. `model` must be one that `body.loaders.load_body_arrays` reads back from root/model.npz
    (written here), so the layout names it."""
    from body.loaders import load_body_arrays
    from body.markers import MarkerLayout, save_layout
    from mocap_ingest.c3d_write import write_c3d

    root = Path(root)
    root.mkdir(parents=True, exist_ok=True)
    npz = root / "model.npz"
    np.savez(npz, v_template=model.v_template, shapedirs=model.shapedirs, J_regressor=model.J_regressor,
             weights=model.weights, kintree_table=np.stack([model.parents, np.arange(len(model.parents))]),
             f=model.faces)
    arrays = load_body_arrays(str(npz))
    ids = plausible_layout(model, seed)
    labels = tuple(f"M{k:02d}" for k in range(len(ids)))
    layout = save_layout(MarkerLayout("archive", labels, np.asarray(ids, np.int64), np.full(len(ids), 0.0095),
                                      ("",) * len(ids), arrays.model_id, arrays.digest), root / "layout.json")
    rng = np.random.default_rng(seed)
    folders, n = [], 0
    for s in range(sessions):
        folder = root / "c3d" / f"day{s + 1:03d}"
        folder.mkdir(parents=True, exist_ok=True)
        for a in range(athletes):
            betas = rng.normal(0, 0.7, size=model.shapedirs.shape[-1])
            for t in range(trials_per_athlete):
                st = make_synthetic_trial(model, frames=frames, noise_m=noise_m, vertex_ids=ids, labels=labels,
                                          betas=betas, seed=int(rng.integers(1 << 31)))
                write_c3d(folder / f"A{a + 1:02d}_t{t + 1:02d}.c3d", st.trial.markers, list(labels),
                          st.trial.rate_hz, subject=f"Athlete{s + 1:03d}{a + 1:02d}")
                n += 1
        folders.append(folder)
    from mocap_ingest.ingest import ingest_paths
    from mocap_ingest.store import Store

    store = root / "store"
    with Store.open(store, create=True) as st:
        rep = ingest_paths(folders, st)
        stored = st.trials()
        sids = tuple(s.session_id for s in st.sessions())
    if len(stored) != n:
        raise RuntimeError(f"ingest of the simulated archive in {root} stored {len(stored)} of {n} trials: {rep}")
    return Archive(store, layout, sids, n, n * frames)
