"""PFST-style synthetic scene generator: terrain, handheld camera paths, renders, degradations.

Produces arrays and images only; writing bags is the bag module's job. World frame z up,
metres; camera poses T_world_camera with the OpenCV optical frame (docs/CONVENTIONS.md).
"""

from gm_eval.synth.terrain import Box, TerrainScene, TERRAIN_KINDS, terrain_from_contacts, obstacle_layout
from gm_eval.synth.camera_paths import PATH_KINDS, camera_path, static_camera_path, look_at
from gm_eval.synth.render import SceneTextures, Renderer, RenderResult, build_textures, intrinsics_from_vfov
from gm_eval.synth.degrade import DegradeConfig, Degrader, blur_vector_px

__all__ = [
    "Box", "TerrainScene", "TERRAIN_KINDS", "terrain_from_contacts", "obstacle_layout",
    "PATH_KINDS", "camera_path", "static_camera_path", "look_at",
    "SceneTextures", "Renderer", "RenderResult", "build_textures", "intrinsics_from_vfov",
    "DegradeConfig", "Degrader", "blur_vector_px",
]
