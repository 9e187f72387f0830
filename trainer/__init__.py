"""The monocular motion embedding network: data, model, losses, training and inference."""

__all__: list[str] = []
