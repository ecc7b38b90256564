"""Reference methods for plantbench (3D Gaussian splatting and friends).

They depend on plantbench's public API only and are found through the method registry.
"""
