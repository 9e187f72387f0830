"""Parsed trial arrays in HDF5: one self-describing file per trial revision (spec: docs/store-format.md).

Root attributes `encoding-type = "sportscap.trial"` and `encoding-version = "1"`; a reader refuses other
types and newer versions (`StoreVersionError`, with an upgrade hint). Datasets keep the `Trial` shapes
and units (metres, Y up, time first); strings are UTF-8 variable-length (text that is not valid Unicode
is stored in its display form, `trial.display_text`); dicts are JSON attributes.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from core.atomic import atomic_path
from core.h5format import H5Format, check_stamp, write_stamp
from mocap_ingest.errors import StoreError, StoreVersionError
from mocap_ingest.trial import Event, Trial, display_text

__all__ = ["TRIAL_ENCODING", "TRIAL_VERSION", "write_trial_h5", "read_trial_h5", "read_trial_attrs"]

TRIAL_ENCODING = "sportscap.trial"
TRIAL_VERSION = 1
TRIAL_FORMAT = H5Format(TRIAL_ENCODING, str(TRIAL_VERSION), "sportscap trial file",
                        readable=tuple(range(1, TRIAL_VERSION + 1)))


def _strings(group, name: str, values) -> None:
    import h5py

    group.create_dataset(name, data=np.array([display_text(str(v)) for v in values], dtype=object),
                         dtype=h5py.string_dtype("utf-8"))


def _read_strings(group, name: str) -> tuple[str, ...]:
    if name not in group:
        return ()
    return tuple(v.decode("utf-8") if isinstance(v, bytes) else str(v) for v in group[name][()])


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    return str(obj)


def write_trial_h5(path: str | Path, trial: Trial, *, attrs: dict[str, Any] | None = None) -> Path:
    """Write `trial` to `path` atomically (temp + fsync + rename). `attrs` adds store facts (sha256, ids)."""
    import h5py

    path = Path(path)
    comp = {"compression": "gzip", "compression_opts": 4, "shuffle": True}
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            write_stamp(f.attrs, TRIAL_FORMAT)
            f.attrs["units"] = "m"
            f.attrs["up_axis"] = "+Y"
            # text is decoded at the reader (UTF-8, else Latin-1); display_text is the backstop for a
            # string that is still not Unicode (a path given by the caller): stored, never a crash
            f.attrs["source"] = display_text(trial.source)
            f.attrs["subject"] = display_text(trial.subject or "")
            f.attrs["has_subject"] = trial.subject is not None
            f.attrs["rate_hz"] = float(trial.rate_hz)
            f.attrs["first_frame"] = int(trial.first_frame)
            f.attrs["units_found"] = display_text(trial.units_found)
            f.attrs["up_axis_found"] = trial.up_axis_found
            f.attrs["conversions"] = json.dumps(list(trial.conversions))  # json escapes any surrogate
            f.attrs["unknown_labels"] = json.dumps(list(trial.unknown_labels))
            f.attrs["warnings"] = json.dumps(list(trial.warnings))
            f.attrs["meta"] = json.dumps(trial.meta, default=_json_default)
            for k, v in (attrs or {}).items():
                f.attrs[f"store.{k}"] = json.dumps(v, default=_json_default)
            kw = comp if trial.markers.size else {}
            f.create_dataset("markers", data=trial.markers.astype(np.float64), **kw)
            f.create_dataset("missing", data=trial.missing.astype(bool), **kw)
            f.create_dataset("residuals", data=trial.residuals.astype(np.float64), **kw)
            f.create_dataset("unlabeled", data=trial.unlabeled.astype(np.float64),
                             **(comp if trial.unlabeled.size else {}))
            _strings(f, "labels", trial.labels)
            _strings(f, "raw_labels", trial.raw_labels)
            _strings(f, "unlabeled_labels", trial.unlabeled_labels)
            ev = f.create_group("events")
            _strings(ev, "label", [e.label for e in trial.events])
            _strings(ev, "context", [e.context for e in trial.events])
            ev.create_dataset("frame", data=np.array([e.frame for e in trial.events], dtype=np.int64))
            ev.create_dataset("time_s", data=np.array([e.time_s for e in trial.events], dtype=np.float64))
            names = list(trial.model_outputs)
            T = trial.markers.shape[0]
            mo = np.stack([np.asarray(trial.model_outputs[n], dtype=np.float64) for n in names], axis=1) \
                if names else np.zeros((T, 0, 3))
            f.create_dataset("model_outputs", data=mo, **(comp if mo.size else {}))
            _strings(f, "model_output_names", names)
    return path


def _open_checked(path: Path):
    import h5py

    try:
        f = h5py.File(path, "r")
    except (OSError, FileNotFoundError) as exc:
        raise StoreError(f"cannot open trial arrays ({' '.join(str(exc).split())})", path=path) from None
    try:
        check_stamp(f.attrs, TRIAL_FORMAT, path=path, format_error=StoreError, version_error=StoreVersionError)
    except BaseException:
        f.close()
        raise
    return f


def read_trial_attrs(path: str | Path) -> dict[str, Any]:
    """The root attributes of a trial file (after the version check)."""
    with _open_checked(Path(path)) as f:
        return {k: (v.item() if isinstance(v, np.generic) else v) for k, v in f.attrs.items()}


def read_trial_h5(path: str | Path) -> Trial:
    """Read a trial file written by `write_trial_h5` (any supported version) back into a `Trial`."""
    with _open_checked(Path(path)) as f:
        a = f.attrs
        ev = f["events"]
        labels_ev = _read_strings(ev, "label")
        contexts = _read_strings(ev, "context")
        frames = ev["frame"][()]
        times = ev["time_s"][()]
        events = tuple(Event(label=labels_ev[i], context=contexts[i], frame=int(frames[i]), time_s=float(times[i]))
                       for i in range(len(labels_ev)))
        names = _read_strings(f, "model_output_names")
        mo = f["model_outputs"][()]
        return Trial(
            source=str(a["source"]),
            subject=str(a["subject"]) if bool(a["has_subject"]) else None,
            rate_hz=float(a["rate_hz"]),
            first_frame=int(a["first_frame"]),
            labels=_read_strings(f, "labels"),
            raw_labels=_read_strings(f, "raw_labels"),
            markers=f["markers"][()],
            missing=f["missing"][()].astype(bool),
            residuals=f["residuals"][()],
            unlabeled=f["unlabeled"][()],
            unlabeled_labels=_read_strings(f, "unlabeled_labels"),
            events=events,
            model_outputs={n: mo[:, i].copy() for i, n in enumerate(names)},
            units_found=str(a["units_found"]),
            up_axis_found=str(a["up_axis_found"]),
            conversions=tuple(json.loads(a["conversions"])),
            unknown_labels=tuple(json.loads(a["unknown_labels"])),
            warnings=tuple(json.loads(a["warnings"])),
            meta=json.loads(a["meta"]),
        )
