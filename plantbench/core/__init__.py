"""Core data model: cameras, rigid transforms, scenes. numpy only (no torch)."""

from plantbench.core.camera import CAMERA_MODELS, Camera
from plantbench.core.geometry import Pose
from plantbench.core.scene import Points3D, Scene, View

__all__ = ["CAMERA_MODELS", "Camera", "Pose", "Points3D", "Scene", "View"]
