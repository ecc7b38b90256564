"""File formats: COLMAP models (pycolmap), nerfstudio transforms.json, 3DGS PLY."""
