"""
Procedural clouds with known geometry for the point-cloud tests (no rendering, no files).

A table plane seen from a viewpoint and convex solids on it, each sampled only where it faces
the viewpoint (exact visibility for a convex solid alone; the table is sampled everywhere
around them, which the segmentation does not mind). Seeded, in metres.
"""

import numpy as np

#: The viewpoint of the scenes: 0.5 m up and 0.5 m back from the table's origin.
VIEWPOINT = np.array([0.0, -0.5, 0.5])


def table_points(rng, half=0.3, spacing=0.004, noise=0.0005):
    """Return (n, 3) points of the table z = 0 on a jittered grid over [-half, half]^2."""
    axis = np.arange(-half, half, spacing)
    x, y = np.meshgrid(axis, axis)
    points = np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)
    points[:, :2] += rng.uniform(-0.4, 0.4, (len(points), 2)) * spacing
    points[:, 2] += rng.normal(0.0, noise, len(points))
    return points


def visible(points, normals, viewpoint=VIEWPOINT):
    """Return the points whose outward normal faces the viewpoint."""
    return points[np.einsum('ij,ij->i', normals, viewpoint - points) > 0.0]


def sphere_points(rng, centre, radius, count=6000):
    """Return the visible points of a sphere (uniform on its surface, then culled)."""
    directions = rng.normal(size=(count, 3))
    directions /= np.linalg.norm(directions, axis=1)[:, None]
    points = np.asarray(centre) + radius * directions
    return visible(points, directions)


def cylinder_points(rng, centre_xy, radius, height, count=8000):
    """Return the visible points of an upright cylinder on z = 0 (side and top)."""
    side = int(count * 0.8)
    angle = rng.uniform(0.0, 2.0 * np.pi, side)
    z = rng.uniform(0.0, height, side)
    normals = np.stack([np.cos(angle), np.sin(angle), np.zeros(side)], axis=1)
    points = np.stack([centre_xy[0] + radius * normals[:, 0],
                       centre_xy[1] + radius * normals[:, 1], z], axis=1)
    top = count - side
    r = radius * np.sqrt(rng.uniform(0.0, 1.0, top))
    t = rng.uniform(0.0, 2.0 * np.pi, top)
    cap = np.stack([centre_xy[0] + r * np.cos(t), centre_xy[1] + r * np.sin(t),
                    np.full(top, height)], axis=1)
    cap_normals = np.tile([0.0, 0.0, 1.0], (top, 1))
    return visible(np.concatenate([points, cap]), np.concatenate([normals, cap_normals]))


def box_points(rng, centre_xy, size, count=8000):
    """Return the visible points of an axis-aligned box standing on z = 0."""
    size = np.asarray(size, dtype=np.float64)
    low = np.array([centre_xy[0] - size[0] / 2, centre_xy[1] - size[1] / 2, 0.0])
    chunks, chunk_normals = [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            points = low + rng.uniform(0.0, 1.0, (count // 6, 3)) * size
            points[:, axis] = low[axis] + (size[axis] if sign > 0 else 0.0)
            normal = np.zeros(3)
            normal[axis] = sign
            chunks.append(points)
            chunk_normals.append(np.tile(normal, (len(points), 1)))
    return visible(np.concatenate(chunks), np.concatenate(chunk_normals))


def two_object_scene(seed=0):
    """Return (points (n, 3) float64 m, truth): a sphere and a box on a table, seen from above."""
    rng = np.random.default_rng(seed)
    sphere = sphere_points(rng, (-0.08, 0.0, 0.035), 0.035)
    box = box_points(rng, (0.08, 0.02), (0.05, 0.04, 0.09))
    table = table_points(rng)
    table = table[(np.hypot(table[:, 0] + 0.08, table[:, 1]) > 0.037)
                  & ~((np.abs(table[:, 0] - 0.08) < 0.026) & (np.abs(table[:, 1] - 0.02) < 0.021))]
    points = np.concatenate([table, sphere, box])
    return points, {'sphere': (np.array([-0.08, 0.0, 0.035]), 0.035),
                    'box': (np.array([0.08, 0.02, 0.045]), np.array([0.05, 0.04, 0.09]))}
