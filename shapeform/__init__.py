"""shapeform: shape-only formation control for UAV teams, run as real distributed processes."""

__all__ = ["__version__"]
__version__ = "0.1.0"
