"""Sub-motion bins, PCA embedding spaces, versioned prior artifacts and the registry trainers pull from."""

__all__: list[str] = []
