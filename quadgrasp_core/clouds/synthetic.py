"""
Synthetic table scenes: depth images of objects in resting poses, with their ground truth.

``render_scene(objects, seed)`` lays 1 to 5 objects (``(name, vertices, faces)`` in metres) on
a rectangular table top (the plane ``z = 0`` of a world frame, centred on its origin), each in
a stable resting pose with a random yaw and position (``clouds.layout``); puts a pinhole
depth camera (``DepthCamera``) at a random distance, elevation and azimuth looking at the
objects; and casts one ray per pixel (``render``: the objects through
``geometry.rays.RayScene``, the finite table rectangle analytically). Depth noise and
dropouts follow ``DepthCamera``. The result (``SyntheticScene``) is in the camera's optical
frame (x right, y down, z forward; the sensor at the origin) and keeps what a test needs: the
full meshes as placed, the labels of every pixel, the support plane. All randomness comes from
one ``numpy.random.default_rng(seed)``: the same arguments give the same arrays bit for bit.
Conventions and the noise model: ``docs/clouds.md``.
"""

import dataclasses
import math
import pathlib

import numpy as np
from quadgrasp_core.arrays import scalar
from quadgrasp_core.clouds.layout import checked_objects, checked_ranks, DEFAULT_AREA
from quadgrasp_core.clouds.layout import DEFAULT_CLEARANCE, extent2, place_objects
from quadgrasp_core.decomposition.meshes import validated_mesh_arrays
from quadgrasp_core.errors import MeshError, ParameterError
from quadgrasp_core.geometry.rays import RayScene
from quadgrasp_core.primitives import check_count
import trimesh

__all__ = ['DepthCamera', 'PlacedObject', 'SyntheticScene', 'camera_from_world_pose',
           'depth_sigma', 'load_mesh', 'render', 'render_scene']

# Table top (x, y) in metres (the placement area and clearance: ``clouds.layout``).
DEFAULT_TABLE_SIZE = (1.0, 0.8)
# Ranges of the random camera: distance to the scene centre (m), elevation above the table and
# azimuth about the world z axis (degrees).
DISTANCE_RANGE = (0.5, 1.0)
ELEVATION_RANGE = (30.0, 70.0)
AZIMUTH_RANGE = (0.0, 360.0)
# Axial depth noise sigma(z) = a + b (z - c)^2 m (Nguyen, Izadi and Lovell 2012, Kinect).
NOISE_A, NOISE_B, NOISE_C = 0.0012, 0.0019, 0.4


def depth_sigma(depth):
    """
    Return the axial standard deviation of the depth noise, m (same shape as ``depth``).

    ``sigma(z) = 0.0012 + 0.0019 (z - 0.4)^2`` with ``z`` the depth in metres: the Kinect model
    of Nguyen, Izadi and Lovell (2012), valid for about 0.4 to 3 m and incidence below 60-70
    degrees.
    """
    depth = np.asarray(depth, dtype=np.float64)
    return NOISE_A + NOISE_B * (depth - NOISE_C) ** 2


@dataclasses.dataclass(frozen=True)
class DepthCamera:
    """
    A pinhole depth camera with the noise and dropouts of a structured-light sensor.

    Attributes
    ----------
    width, height : int
        Image size, pixels.
    fx, fy, cx, cy : float
        Intrinsics, pixels: pixel (row v, column u) looks along ``((u - cx) / fx,
        (v - cy) / fy, 1)`` in the optical frame.
    noise_scale : float
        Multiplies ``depth_sigma`` (0: no noise, 1: the Kinect model).
    dropout_fraction : float
        Fraction in [0, 1) of pixels dropped at random.
    max_incidence : float
        Degrees in (0, 90]: pixels whose ray meets the surface more obliquely (angle between
        the ray and the surface normal) return nothing.
    max_range : float
        Metres: pixels deeper than this return nothing.

    """

    width: int = 640
    height: int = 480
    fx: float = 525.0
    fy: float = 525.0
    cx: float = 319.5
    cy: float = 239.5
    noise_scale: float = 1.0
    dropout_fraction: float = 0.01
    max_incidence: float = 80.0
    max_range: float = 3.0

    def __post_init__(self):
        check_count('width', self.width, 1)
        check_count('height', self.height, 1)
        for name in ('fx', 'fy', 'max_range'):
            scalar(name, getattr(self, name), minimum=1e-12)
        for name in ('cx', 'cy'):
            scalar(name, getattr(self, name), minimum=-math.inf)
        scalar('noise_scale', self.noise_scale)
        scalar('dropout_fraction', self.dropout_fraction, maximum=1.0 - 1e-12)
        scalar('max_incidence', self.max_incidence, minimum=1e-12, maximum=90.0)

    @property
    def matrix(self):
        """Return the (3, 3) float64 intrinsic matrix K, pixels."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def ray_directions(self):
        """Return the unit ray direction of every pixel, (height, width, 3) float64."""
        u = (np.arange(self.width, dtype=np.float64) - self.cx) / self.fx
        v = (np.arange(self.height, dtype=np.float64) - self.cy) / self.fy
        rays = np.stack(np.broadcast_arrays(u[None, :], v[:, None], 1.0), axis=-1)
        return rays / np.linalg.norm(rays, axis=-1, keepdims=True)


def _frozen(array, dtype):
    """Return a read-only copy of ``array`` as ``dtype``."""
    array = np.array(array, dtype=dtype)
    array.setflags(write=False)
    return array


@dataclasses.dataclass(frozen=True, eq=False)
class PlacedObject:
    """
    One object of a synthetic scene, as placed (the ground truth).

    Attributes
    ----------
    name : str
    vertices : (n, 3) float64, m
        The full mesh in the camera's optical frame.
    faces : (m, 3) int64
    world_from_object : (4, 4) float64
        The rigid transform from the mesh's own frame (as given) to the world frame (table top
        ``z = 0``, its centre at the origin).
    rank : int
        The resting pose used, 0 = the most probable (``clouds.resting.stable_poses``).

    """

    name: str
    vertices: np.ndarray
    faces: np.ndarray
    world_from_object: np.ndarray
    rank: int


@dataclasses.dataclass(frozen=True, eq=False)
class SyntheticScene:
    """
    A rendered depth image of a table scene and its ground truth, in the camera optical frame.

    Attributes
    ----------
    points : (H, W, 3) float32, m
        The organised cloud: x right, y down, z forward; NaN where the pixel has no return.
    labels : (H, W) int32
        -1 no return, 0 the table, i (1..k) the i-th object of ``objects``.
    objects : tuple of PlacedObject
        The objects in the order given, meshes in the camera frame.
    support_plane : (4,) float64
        [a, b, c, d] of the table plane ``a x + b y + c z + d = 0`` in the camera frame, (a, b,
        c) a unit normal towards the camera (``d`` > 0, the camera's height above the table).
    camera_from_world : (4, 4) float64
        The rigid transform from the world frame (table top ``z = 0``) to the optical frame.
    intrinsics : (3, 3) float64
        K, pixels (``camera.matrix``).
    viewpoint : (3,) float64, m
        The sensor origin in the camera frame: zeros.
    camera : DepthCamera
        The camera, its noise and dropout settings.
    table_size : (2,) float64, m
        The table top's extent along world x and y.

    """

    points: np.ndarray
    labels: np.ndarray
    objects: tuple
    support_plane: np.ndarray
    camera_from_world: np.ndarray
    intrinsics: np.ndarray
    viewpoint: np.ndarray
    camera: DepthCamera
    table_size: np.ndarray

    def cloud(self):
        """
        Return the unorganised cloud: the pixels with a return, in row-major order.

        Returns
        -------
        points : (N, 3) float32, m
            No NaN; camera frame.
        labels : (N,) int32
            0 the table, i the i-th object (no -1).

        """
        valid = self.labels >= 0
        return self.points[valid], self.labels[valid]


def load_mesh(path, name=None):
    """
    Return ``(name, vertices (n, 3) float64 m, faces (m, 3) int64)`` of a mesh file.

    Read with trimesh as stored (no processing; the file must be in metres); ``name`` defaults
    to the file's stem. ``MeshError`` when the file holds no triangle mesh.
    """
    path = pathlib.Path(path)
    try:
        mesh = trimesh.load(str(path), force='mesh', process=False)
    except (OSError, ValueError) as error:
        raise MeshError(f'cannot read a mesh from {path}: {error}') from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise MeshError(f'{path} holds no triangle mesh')
    vertices, faces = validated_mesh_arrays(mesh.vertices, mesh.faces)
    return (path.stem if name is None else str(name)), vertices, faces


def camera_from_world_pose(distance, elevation, azimuth, target=(0.0, 0.0, 0.0)):
    """
    Return the (4, 4) float64 camera-from-world transform of a camera looking at ``target``.

    The camera sits at ``target + distance (cos e cos a, cos e sin a, sin e)`` (elevation e
    and azimuth a in degrees, world z up) with its optical axis (z) towards ``target``, its x
    axis horizontal (to the right in the image) and its y axis pointing down in the image.
    """
    distance = scalar('distance', distance, minimum=1e-9)
    elevation = scalar('elevation', elevation, minimum=1e-9, maximum=90.0 - 1e-9)
    azimuth = scalar('azimuth', azimuth, minimum=-math.inf)
    target = np.asarray(target, dtype=np.float64).reshape(3)
    e, a = math.radians(elevation), math.radians(azimuth)
    position = target + distance * np.array(
        [math.cos(e) * math.cos(a), math.cos(e) * math.sin(a), math.sin(e)])
    forward = (target - position) / distance
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    rotation = np.array([right, down, forward])  # rows: camera axes in the world frame
    transform = np.eye(4)
    transform[:3, :3] = rotation
    transform[:3, 3] = -rotation @ position
    return transform


def _cast_objects(vertices, faces, directions):
    """
    Return the first face hit by each ray from the origin and the distance to its plane.

    ``vertices`` (n, 3) float64 m and ``faces`` (m, 3) int64 of all objects in the camera
    frame, ``directions`` (r, 3) unit. Returns faces (r,) int64 (-1 miss), distances (r,)
    float64 m (inf for a miss or a degenerate face) and the cosine (r,) of the incidence.
    """
    origins = np.zeros_like(directions)
    hit, _ = RayScene(vertices, faces).first_hits(origins, directions)
    distances = np.full(len(directions), np.inf)
    cosine = np.zeros(len(directions))
    rays = np.flatnonzero(hit >= 0)
    triangles = vertices[faces[hit[rays]]]
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    along = np.einsum('ij,ij->i', directions[rays], normals)
    with np.errstate(divide='ignore', invalid='ignore'):
        t = np.einsum('ij,ij->i', triangles[:, 0], normals) / along
        c = np.abs(along) / np.linalg.norm(normals, axis=1)
    good = np.isfinite(t) & (t > 0.0) & np.isfinite(c)
    distances[rays[good]] = t[good]
    cosine[rays[good]] = c[good]
    return hit, distances, cosine


def _pixel_window(vertices, camera):
    """Return (row0, row1, col0, col1), the pixels the vertices (camera frame) can cover."""
    if np.any(vertices[:, 2] <= 1e-9):
        return 0, camera.height, 0, camera.width
    u = camera.fx * vertices[:, 0] / vertices[:, 2] + camera.cx
    v = camera.fy * vertices[:, 1] / vertices[:, 2] + camera.cy
    col0 = int(np.clip(math.floor(u.min()) - 1, 0, camera.width))
    col1 = int(np.clip(math.ceil(u.max()) + 2, 0, camera.width))
    row0 = int(np.clip(math.floor(v.min()) - 1, 0, camera.height))
    row1 = int(np.clip(math.ceil(v.max()) + 2, 0, camera.height))
    return row0, row1, col0, col1


def render(objects, world_poses, camera_from_world, rng, camera=DepthCamera(),
           table_size=DEFAULT_TABLE_SIZE, ranks=None):
    """
    Render the objects at the given world poses on the table, seen by ``camera``.

    Parameters
    ----------
    objects : sequence of (name, vertices (n, 3) float64 m, faces (m, 3) int)
        The meshes, each in its own frame.
    world_poses : (k, 4, 4) float64
        World from object, one per object (the table top is ``z = 0``, centred on the origin).
    camera_from_world : (4, 4) float64
        The camera's pose (``camera_from_world_pose``); the camera must be above the table.
    rng : numpy.random.Generator or int
        The generator (or a seed for one) that draws the dropouts (``random`` (H, W)), then
        the noise (``standard_normal`` (H, W)), whatever the settings.
    camera : DepthCamera
        Intrinsics, noise and dropout settings.
    table_size : (2,) float, m
        The table rectangle along world x and y.
    ranks : sequence of int, optional
        Recorded in the ``PlacedObject`` s (the resting poses the world poses came from).

    Returns
    -------
    SyntheticScene

    """
    objects = checked_objects(objects)
    ranks = checked_ranks(ranks, len(objects))
    world_poses = np.asarray(world_poses, dtype=np.float64)
    if world_poses.shape != (len(objects), 4, 4) or not np.all(np.isfinite(world_poses)):
        raise ParameterError(f'world_poses must be finite ({len(objects)}, 4, 4), got shape '
                             f'{world_poses.shape}')
    camera_from_world = np.asarray(camera_from_world, dtype=np.float64)
    if camera_from_world.shape != (4, 4) or not np.all(np.isfinite(camera_from_world)):
        raise ParameterError('camera_from_world must be a finite (4, 4) transform')
    table_half = extent2('table_size', table_size) / 2.0
    rotation, translation = camera_from_world[:3, :3], camera_from_world[:3, 3]
    position = -rotation.T @ translation  # the camera in the world frame
    if position[2] <= 0.0:
        raise ParameterError(f'the camera must be above the table (world z > 0), got z = '
                             f'{position[2]:g} m')
    rng = np.random.default_rng(rng)
    shape = (camera.height, camera.width)
    dropped = rng.random(shape) < camera.dropout_fraction
    noise = rng.standard_normal(shape)

    placed, all_vertices, all_faces, owner = [], [], [], []
    offset = 0
    for i, ((name, vertices, faces), pose, rank) in enumerate(zip(objects, world_poses, ranks)):
        transform = camera_from_world @ pose
        in_camera = vertices @ transform[:3, :3].T + transform[:3, 3]
        placed.append(PlacedObject(name, _frozen(in_camera, np.float64),
                                   _frozen(faces, np.int64), _frozen(pose, np.float64),
                                   int(rank)))
        all_vertices.append(in_camera)
        all_faces.append(faces + offset)
        owner.append(np.full(len(faces), i + 1, dtype=np.int32))
        offset += len(vertices)
    all_vertices, all_faces = np.concatenate(all_vertices), np.concatenate(all_faces)
    owner = np.concatenate(owner)

    directions = camera.ray_directions()
    # The table: the ray from the camera position along the world direction meets z = 0.
    world_directions = directions @ rotation  # rows: R^T d
    with np.errstate(divide='ignore', invalid='ignore'):
        t_table = -position[2] / world_directions[..., 2]
    hit_xy = position[:2] + t_table[..., None] * world_directions[..., :2]
    on_table = ((world_directions[..., 2] < 0.0) & np.all(np.abs(hit_xy) <= table_half, axis=-1))
    distance = np.where(on_table, t_table, np.inf)
    cosine = np.abs(world_directions[..., 2])
    labels = np.where(on_table, 0, -1).astype(np.int32)

    row0, row1, col0, col1 = _pixel_window(all_vertices, camera)
    window = directions[row0:row1, col0:col1].reshape(-1, 3)
    hit, t_object, c_object = _cast_objects(all_vertices, all_faces, window)
    block = (slice(row0, row1), slice(col0, col1))
    t_object = t_object.reshape(row1 - row0, col1 - col0)
    nearer = t_object < distance[block]
    hit_owner = np.where(hit >= 0, owner[np.maximum(hit, 0)], -1).reshape(t_object.shape)
    distance[block] = np.where(nearer, t_object, distance[block])
    cosine[block] = np.where(nearer, c_object.reshape(t_object.shape), cosine[block])
    labels[block] = np.where(nearer, hit_owner, labels[block])

    depth = distance * directions[..., 2]
    returned = (np.isfinite(depth) & (depth <= camera.max_range) & ~dropped
                & (cosine >= math.cos(math.radians(camera.max_incidence))))
    labels = np.where(returned, labels, -1).astype(np.int32)
    with np.errstate(invalid='ignore'):
        noisy = depth + camera.noise_scale * depth_sigma(depth) * noise
        points = directions * (noisy / directions[..., 2])[..., None]
    points[~returned] = np.nan

    normal = rotation[:, 2]  # world z in the camera frame: towards the camera
    support = np.append(normal, -normal @ translation)
    return SyntheticScene(
        points=_frozen(points, np.float32), labels=_frozen(labels, np.int32),
        objects=tuple(placed), support_plane=_frozen(support, np.float64),
        camera_from_world=_frozen(camera_from_world, np.float64),
        intrinsics=_frozen(camera.matrix, np.float64), viewpoint=_frozen(np.zeros(3), np.float64),
        camera=camera, table_size=_frozen(2.0 * table_half, np.float64))


def render_scene(objects, seed=0, ranks=None, camera=DepthCamera(),
                 table_size=DEFAULT_TABLE_SIZE, area=DEFAULT_AREA, clearance=DEFAULT_CLEARANCE,
                 distance=None, elevation=None, azimuth=None):
    """
    Lay the objects out on the table, place the camera and render: a whole synthetic scene.

    Parameters
    ----------
    objects : sequence of (name, vertices (n, 3) float64 m, faces (m, 3) int)
        Typically 1 to 5 objects, each a closed mesh in metres.
    seed : int
        Seeds the one ``numpy.random.default_rng`` behind the layout (``place_objects``), the
        camera (distance, elevation, azimuth in that order, each drawn even when given) and
        the dropouts and noise (``render``).
    ranks : sequence of int, optional
        Resting-pose rank per object (default the most probable pose of each).
    camera : DepthCamera
        Intrinsics, noise and dropout settings.
    table_size, area : (2,) float, m
        The table top, and the rectangle (centred on it, inside it) where objects are placed.
    clearance : float, m
        Least distance between two objects' footprints.
    distance, elevation, azimuth : float, optional
        The camera's distance (m) to the scene centre (the centre of the objects' bounding
        box), elevation above the table and azimuth about world z (degrees); each drawn
        uniformly from ``DISTANCE_RANGE``, ``ELEVATION_RANGE``, ``AZIMUTH_RANGE`` when None.

    Returns
    -------
    SyntheticScene

    """
    objects = checked_objects(objects)
    table = extent2('table_size', table_size)
    if np.any(extent2('area', area) > table):
        raise ParameterError(f'the placement area {tuple(area)} m must fit on the table '
                             f'{tuple(table)} m')
    rng = np.random.default_rng(seed)
    poses = place_objects(objects, rng, ranks, area, clearance)
    drawn = [rng.uniform(*DISTANCE_RANGE), rng.uniform(*ELEVATION_RANGE),
             rng.uniform(*AZIMUTH_RANGE)]
    chosen = [d if v is None else v for d, v in zip(drawn, (distance, elevation, azimuth))]
    corners = []
    for (_, vertices, _), pose in zip(objects, poses):
        world = vertices @ pose[:3, :3].T + pose[:3, 3]
        corners.extend([world.min(axis=0), world.max(axis=0)])
    corners = np.array(corners)
    centre = (corners.min(axis=0) + corners.max(axis=0)) / 2.0
    camera_from_world = camera_from_world_pose(*chosen, target=centre)
    return render(objects, poses, camera_from_world, rng, camera, table, ranks)
