"""Acquisition of a capture session: sync/trigger box, reference cameras, calibration, paired export."""

__all__: list[str] = []
