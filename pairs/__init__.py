"""The paired dataset: capture video x mocap fits -> the `sportscap-pairs` files the trainer reads.

Modules: `format` (the sportscap-pairs HDF5 format: `PairedData`, its one reader, writer and validation;
spec: docs/paired-dataset-format.md), `export` (a capture session's video frames with their fit -> pairs.h5,
through `format`'s writer), `actions` (`export_from_store`: the fit and labels from the lab store, what the CLI
calls), `errors`. Names are imported on first use so `import pairs` stays light.
"""
from __future__ import annotations

from core.lazy import lazy_getattr

from pairs.errors import DatasetFormatError

_LAZY = {
    "PairedData": "pairs.format", "read_pairs": "pairs.format", "write_pairs": "pairs.format",
    "dataset_file": "pairs.format", "ENCODING_TYPE": "pairs.format", "ENCODING_VERSION": "pairs.format",
    "FitArrays": "pairs.export", "ExportResult": "pairs.export", "export_pairs": "pairs.export",
    "export_session": "pairs.export", "export_from_store": "pairs.actions",
}

__all__ = ["DatasetFormatError", *_LAZY]


__getattr__ = lazy_getattr(__name__, _LAZY)
