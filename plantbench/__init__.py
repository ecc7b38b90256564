"""plantbench: canonical 3D reconstruction of plants from UAV images taken in wind."""

__version__ = "0.1.0"
