"""Triangle meshes for the MJCF primitives viser has no node for (capsule, cylinder), in the geom's own frame.

MuJoCo's convention: the axis of a capsule or cylinder is the geom's local z; `size = (radius, half_length)`.
Pure numpy (no trimesh) so the explorer needs nothing beyond viser and mujoco.
"""

from __future__ import annotations

import numpy as np


def _ring(radius: float, z: float, segments: int) -> np.ndarray:
    angle = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    return np.stack([radius * np.cos(angle), radius * np.sin(angle), np.full(segments, z)], axis=1)


def _stitch(rings: int, segments: int) -> np.ndarray:
    """Quads (as two triangles, counter-clockwise seen from outside) between consecutive rings of `segments`."""
    faces = []
    for r in range(rings - 1):
        for s in range(segments):
            a, b = r * segments + s, r * segments + (s + 1) % segments
            c, d = a + segments, b + segments
            faces += [(a, b, d), (a, d, c)]
    return np.asarray(faces, dtype=np.int32).reshape(-1, 3)


def _capped(vertices: np.ndarray, side_faces: np.ndarray, segments: int) -> tuple[np.ndarray, np.ndarray]:
    """Close the first ring (bottom, facing -z) and the last ring (top, facing +z) with a centre vertex each."""
    n = len(vertices)
    bottom, top = n, n + 1
    zs = vertices[:, 2]
    vertices = np.vstack([vertices, [0.0, 0.0, zs.min()], [0.0, 0.0, zs.max()]])
    last = n - segments
    caps = []
    for s in range(segments):
        caps.append((bottom, (s + 1) % segments, s))
        caps.append((top, last + s, last + (s + 1) % segments))
    return vertices, np.vstack([side_faces, np.asarray(caps, dtype=np.int32)])


def cylinder_mesh(radius: float, half_length: float, segments: int = 24) -> tuple[np.ndarray, np.ndarray]:
    rings = np.vstack([_ring(radius, -half_length, segments), _ring(radius, half_length, segments)])
    return _capped(rings, _stitch(2, segments), segments)


def capsule_mesh(radius: float, half_length: float, segments: int = 20, cap_rings: int = 6
                 ) -> tuple[np.ndarray, np.ndarray]:
    """A cylinder of the given half length with a hemisphere of `radius` on each end."""
    rings = []
    # Bottom hemisphere from near the pole up to the equator, then the top one from the equator to near the pole.
    for k in range(1, cap_rings + 1):
        phi = -0.5 * np.pi + 0.5 * np.pi * k / cap_rings
        rings.append(_ring(radius * np.cos(phi), -half_length + radius * np.sin(phi), segments))
    for k in range(cap_rings):
        phi = 0.5 * np.pi * k / cap_rings
        rings.append(_ring(radius * np.cos(phi), half_length + radius * np.sin(phi), segments))
    vertices = np.vstack(rings)
    vertices, faces = _capped(vertices, _stitch(len(rings), segments), segments)
    vertices[-2] = (0.0, 0.0, -half_length - radius)  # the poles
    vertices[-1] = (0.0, 0.0, half_length + radius)
    return vertices, faces
