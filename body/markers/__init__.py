"""Marker layouts (label -> vertex on the model and skin distance), their anatomical rules and the label vocabulary."""
from body.markers.labels import ALIASES, canonical_label, is_unlabeled, normalize_label, split_subject
from body.markers.layouts import (
    DEFAULT_OFFSET_M,
    LayoutFormatError,
    LayoutMismatchError,
    MarkerLayout,
    available_layouts,
    best_layout_for,
    check_marker_set,
    derive_layout,
    known_labels,
    load_layout,
    resolve_layout,
    save_layout,
    write_derived_layout,
)
from body.markers.rules import MARKER_SETS, MarkerRule, RuleError

__all__ = [
    "ALIASES", "DEFAULT_OFFSET_M", "MARKER_SETS", "LayoutFormatError", "LayoutMismatchError", "MarkerLayout",
    "MarkerRule", "RuleError", "available_layouts", "best_layout_for", "canonical_label", "check_marker_set",
    "derive_layout", "is_unlabeled", "known_labels", "load_layout", "normalize_label", "resolve_layout", "save_layout",
    "split_subject", "write_derived_layout",
]
