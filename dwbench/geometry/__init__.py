"""Geometry: cameras, epipolar relations, triangulation. Pure batched functions."""

from .camera import (Camera, apply_affine, camera_to_world, crop_affine, distort, invert_affine,
                     load_h36m_cameras, project, undistort_points, world_to_camera)

__all__ = ["Camera", "apply_affine", "camera_to_world", "crop_affine", "distort", "invert_affine",
           "load_h36m_cameras", "project", "undistort_points", "world_to_camera"]
