"""Body models in SMPL format (loaders, linear blend skinning, the built-in default) and marker layouts."""

__all__: list[str] = []
