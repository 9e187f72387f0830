"""Marker layouts (label -> vertex on the model and skin distance) and the label vocabulary."""
from body.markers.labels import ALIASES, canonical_label, is_unlabeled, normalize_label, split_subject

__all__ = ["ALIASES", "canonical_label", "is_unlabeled", "normalize_label", "split_subject"]
