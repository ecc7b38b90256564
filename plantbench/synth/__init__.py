"""Synthetic moving-plant scenes rendered with Mitsuba 3, with canonical ground truth.

Modules: ``config`` (frozen dataclasses from TOML), ``plants`` (procedural crops and leaf
textures), ``markers`` (ArUco boards), ``wind`` (gusts + UAV downwash -> per-leaf motion),
``flight`` (the paper's four-circle capture pattern), ``variant`` (Mitsuba variant probe),
``render`` (Mitsuba scene with per-frame parameter updates), ``scene`` (the scene writer),
``suites`` (suite files under ``datasets/synth``), ``groundtruth`` (reading ``gt/`` back).

Importing this package is cheap: numpy is imported by the submodules, Mitsuba, OpenCV and
open3d only inside the functions that need them.
"""
