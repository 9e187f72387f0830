"""C3D ingest into the lab store, simulated capture sessions and the MoSh-like SMPL fitter."""

__all__: list[str] = []
