"""Geometry: cameras, epipolar relations, triangulation. Pure batched functions."""

from .camera import (Camera, apply_affine, camera_to_world, crop_affine, distort, invert_affine,
                     load_h36m_cameras, project, undistort_points, world_to_camera)
from .epipolar import (epipolar_lines, epipoles, fundamental_from_cameras, fundamental_from_projections,
                       sampson_distance, symmetric_epipolar_distance)
from .triangulation import reprojection_error, triangulate_cameras, triangulate_dlt

__all__ = ["Camera", "apply_affine", "camera_to_world", "crop_affine", "distort", "invert_affine",
           "load_h36m_cameras", "project", "undistort_points", "world_to_camera",
           "epipolar_lines", "epipoles", "fundamental_from_cameras", "fundamental_from_projections",
           "sampson_distance", "symmetric_epipolar_distance",
           "reprojection_error", "triangulate_cameras", "triangulate_dlt"]
