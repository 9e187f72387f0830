"""C3D ingest into the lab store: C3D (+ annotations) -> validated `Trial` in one lab frame per session.

The fitter is the next stage (`fit`), the simulator its own package (`simulate`). Names are imported lazily
(PEP 562): the safe C3D parser's worker process imports this package, and it must start fast and small,
without torch. Add a line to `_EXPORTS` for a new name.
"""
from __future__ import annotations

from core.lazy import lazy_getattr

_EXPORTS: dict[str, str] = {
    # the contract
    "Trial": "mocap_ingest.trial",
    "Event": "mocap_ingest.trial",
    # reading and writing C3D
    "read_trial": "mocap_ingest.c3d_read",
    "read_trials": "mocap_ingest.c3d_read",
    "write_c3d": "mocap_ingest.c3d_write",
    "SafeReader": "mocap_ingest.safe_read",
    "C3DFormatError": "mocap_ingest.errors",
    "ManifestError": "mocap_ingest.errors",
    "StoreError": "mocap_ingest.errors",
    # sessions and the lab store
    "SessionManifest": "mocap_ingest.manifest",
    "ManifestTrial": "mocap_ingest.manifest",
    "read_manifest": "mocap_ingest.manifest",
    "write_manifest": "mocap_ingest.manifest",
    "Store": "mocap_ingest.store",
    "TrialRecord": "mocap_ingest.store",
    "FitRecord": "mocap_ingest.store",
    "ingest_paths": "mocap_ingest.ingest",
}

__all__ = sorted(_EXPORTS)


__getattr__ = lazy_getattr(__name__, _EXPORTS)


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
