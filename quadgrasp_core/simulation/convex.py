"""
Convex pieces of an object mesh for MuJoCo's collision detection, cached on disk.

MuJoCo collides a mesh geom as its convex hull, so a non-convex object is represented by a set
of convex pieces from CoACD (approximate convex decomposition, ``coacd.run_coacd``). The
default settings (``CoacdParams``) trade detail for time: concavity threshold 0.08 (the largest
allowed concavity as a fraction of the mesh's bounding-box diagonal), lowered so that it is at
most 5 mm (``max_concavity``: the protocol's pre-grasp clearance, so that the pieces do not
fill a cavity the fingers enter; docs/physics_failures.md), at most 32 pieces, 300
samples for the concavity metric, a shallow search (8 nodes, 20 iterations, depth 2), pieces
decimated to at most 64 vertices, and the manifold pre-processing (resolution 30) only for a
mesh that is not watertight. With them the 16k-face YCB scans decompose in about 1-5 s on one
core of this 2-core machine (docs/simulation.md has the measurements).

Shortcuts: a closed mesh whose volume is at least ``CONVEX_VOLUME_RATIO`` of its hull's, and a
mesh smaller than ``TINY_DIAGONAL`` (bounding-box diagonal), are used as their convex hull
directly, without CoACD.

The pieces are cached in ``.npz`` files named by a sha256 over the vertex bytes (float64), the
face bytes (int64), the CoACD parameters and the coacd version, in the directory
``cache_dir`` (default ``$XDG_CACHE_HOME/quadgrasp/coacd``, else
``~/.cache/quadgrasp/coacd``). Writes are atomic (temporary file, then rename), so parallel
runs never read half a file; an unreadable cache file is recomputed.
"""

import dataclasses
import hashlib
import json
import os
import pathlib
import tempfile
import time

import numpy as np
from quadgrasp_core.errors import MeshError
from quadgrasp_core.errors import ParameterError
import trimesh

#: A closed mesh with at least this fraction of its convex hull's volume is used as its hull.
CONVEX_VOLUME_RATIO = 0.97
#: A mesh whose bounding-box diagonal is below this (metres) is used as its convex hull.
TINY_DIAGONAL = 0.01
#: Version of the cache file layout (part of the key).
CACHE_VERSION = 1


@dataclasses.dataclass(frozen=True)
class CoacdParams:
    """
    Settings of ``coacd.run_coacd`` (see the module docstring for the reasoning).

    Attributes
    ----------
    threshold : float
        Concavity threshold, fraction of the bounding-box diagonal (coacd default 0.05).
    max_concavity : float, metres
        The threshold passed to CoACD is ``min(threshold, max_concavity / diagonal)``: the
        allowed concavity in absolute terms does not grow with the object (0.08 of a mug's
        178 mm diagonal let the pieces fill 14 mm of its cavity).
    max_convex_hull : int
        Largest number of pieces (-1: unbounded).
    preprocess_mode : str
        ``'auto'`` (remesh only a mesh that trimesh finds not watertight), ``'on'`` or
        ``'off'``.
    preprocess_resolution : int
        Voxel resolution of the manifold pre-processing.
    resolution : int
        Samples of the concavity metric.
    mcts_nodes, mcts_iterations, mcts_max_depth : int
        Size of the Monte-Carlo tree search for the cutting planes.
    max_ch_vertex : int
        Largest vertex count of a piece (with ``decimate``).
    decimate : bool
        Decimate pieces to ``max_ch_vertex`` vertices.
    seed : int
        Random seed of the search (fixed: the result is reproducible).

    """

    threshold: float = 0.08
    max_concavity: float = 0.005
    max_convex_hull: int = 32
    preprocess_mode: str = 'auto'
    preprocess_resolution: int = 30
    resolution: int = 300
    mcts_nodes: int = 8
    mcts_iterations: int = 20
    mcts_max_depth: int = 2
    max_ch_vertex: int = 64
    decimate: bool = True
    seed: int = 0

    def __post_init__(self):
        """Check the ranges; raise ``ParameterError`` naming the field."""
        if not 0.0 < self.threshold <= 1.0:
            raise ParameterError(f'CoACD threshold must be in (0, 1], got {self.threshold!r}')
        if not (isinstance(self.max_concavity, (int, float)) and self.max_concavity > 0.0
                and np.isfinite(self.max_concavity)):
            raise ParameterError(f'CoACD max_concavity must be a finite length > 0 (metres), '
                                 f'got {self.max_concavity!r}')
        if self.preprocess_mode not in ('auto', 'on', 'off'):
            raise ParameterError(f"CoACD preprocess_mode must be 'auto', 'on' or 'off', got "
                                 f'{self.preprocess_mode!r}')
        for name in ('preprocess_resolution', 'resolution', 'mcts_nodes', 'mcts_iterations',
                     'mcts_max_depth', 'max_ch_vertex'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ParameterError(f'CoACD {name} must be an integer >= 1, got {value!r}')
        if (isinstance(self.max_convex_hull, bool) or not isinstance(self.max_convex_hull, int)
                or self.max_convex_hull == 0 or self.max_convex_hull < -1):
            raise ParameterError(f'CoACD max_convex_hull must be -1 or >= 1, got '
                                 f'{self.max_convex_hull!r}')


@dataclasses.dataclass(frozen=True)
class ConvexPieces:
    """
    Convex pieces of a mesh, in the mesh frame.

    Attributes
    ----------
    vertices : tuple of (k_i, 3) float64 arrays, metres
        The vertices of each piece (MuJoCo takes their convex hull).
    method : str
        ``'coacd'``, ``'convex_hull'`` (convex mesh) or ``'convex_hull_tiny'``.
    seconds : float
        Time spent computing them (0 when read from the cache).
    cached : bool
        Whether they came from the cache.
    cache_file : str
        Cache file used, or '' when caching is off.

    """

    vertices: tuple
    method: str
    seconds: float = 0.0
    cached: bool = False
    cache_file: str = ''


def default_cache_dir():
    """Return ``$XDG_CACHE_HOME/quadgrasp/coacd`` or ``~/.cache/quadgrasp/coacd``."""
    base = os.environ.get('XDG_CACHE_HOME') or os.path.join(os.path.expanduser('~'), '.cache')
    return pathlib.Path(base) / 'quadgrasp' / 'coacd'


def _coacd_version():
    try:
        from importlib import metadata
        return metadata.version('coacd')
    except Exception:  # not installed as a distribution: the key still separates params
        return 'unknown'


def cache_key(vertices, faces, params):
    """
    Return the sha256 hex digest naming the cache file of a mesh and settings.

    Parameters
    ----------
    vertices : (n, 3) float64, metres
        Vertex positions.
    faces : (m, 3) int64
        Triangles.
    params : CoacdParams
        CoACD settings.

    """
    digest = hashlib.sha256()
    digest.update(np.ascontiguousarray(vertices, dtype='<f8').tobytes())
    digest.update(np.ascontiguousarray(faces, dtype='<i8').tobytes())
    settings = dict(dataclasses.asdict(params), cache_version=CACHE_VERSION,
                    coacd=_coacd_version())
    digest.update(json.dumps(settings, sort_keys=True).encode('utf-8'))
    return digest.hexdigest()


def _shortcut(vertices, faces):
    """Return ``(method, hull vertices)`` when the mesh is used as its hull, else None."""
    mesh = trimesh.Trimesh(vertices, faces, process=False)
    diagonal = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    try:
        hull = mesh.convex_hull
    except Exception as error:
        raise MeshError(f'the mesh has no convex hull (flat or degenerate): {error}') from None
    if diagonal < TINY_DIAGONAL:
        return 'convex_hull_tiny', np.asarray(hull.vertices, dtype=np.float64)
    if mesh.is_watertight and hull.volume > 0.0:
        if abs(mesh.volume) >= CONVEX_VOLUME_RATIO * hull.volume:
            return 'convex_hull', np.asarray(hull.vertices, dtype=np.float64)
    return None


def effective_threshold(vertices, params):
    """
    Return the concavity threshold passed to CoACD: ``min(threshold, max_concavity / d)``.

    ``d`` is the bounding-box diagonal of ``vertices`` ((n, 3) float64, metres).
    """
    diagonal = float(np.linalg.norm(np.ptp(np.asarray(vertices, dtype=np.float64), axis=0)))
    return min(params.threshold, params.max_concavity / max(diagonal, 1e-12))


def _valid_piece(points):
    """Return whether a point set spans a volume (MuJoCo rejects flat meshes)."""
    if len(points) < 4:
        return False
    centred = points - points.mean(axis=0)
    singular = np.linalg.svd(centred, compute_uv=False)
    return bool(singular[-1] > 1e-7 * max(singular[0], 1e-12))


def given_pieces(pieces):
    """
    Return the caller's own convex pieces as ``ConvexPieces`` (``method`` ``'given'``).

    ``pieces``: a sequence of (k_i, 3) float64 arrays, metres, mesh frame (MuJoCo collides with
    their convex hulls). Raises ``MeshError`` for an empty sequence, or a piece that is not
    finite, has fewer than 4 points or spans no volume.
    """
    out = []
    for index, piece in enumerate(pieces):
        points = np.asarray(piece, dtype=np.float64)
        if points.ndim != 2 or points.shape[1] != 3 or not np.all(np.isfinite(points)):
            raise MeshError(f'convex piece {index} must be a finite (k, 3) array of points '
                            f'(metres), got shape {points.shape}')
        if not _valid_piece(points):
            raise MeshError(f'convex piece {index} must have at least 4 points spanning a '
                            'volume')
        out.append(points)
    if not out:
        raise MeshError('pieces must hold at least one convex piece')
    return ConvexPieces(vertices=tuple(out), method='given')


def convex_pieces(vertices, faces, params=None, cache_dir=None):
    """
    Return the convex pieces of a mesh (from the cache when present).

    Parameters
    ----------
    vertices : (n, 3) float64, metres
        Vertex positions in the mesh frame.
    faces : (m, 3) int64
        Triangles.
    params : CoacdParams, optional
        CoACD settings; default ``CoacdParams()``.
    cache_dir : str, os.PathLike, False or None
        Cache directory; None: ``default_cache_dir()``; False: no caching.

    Returns
    -------
    ConvexPieces

    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    params = CoacdParams() if params is None else params
    if not isinstance(params, CoacdParams):
        raise ParameterError(f'params must be a CoacdParams, got {type(params).__name__}')
    started = time.perf_counter()
    shortcut = _shortcut(vertices, faces)
    if shortcut is not None:
        return ConvexPieces(vertices=(shortcut[1],), method=shortcut[0],
                            seconds=time.perf_counter() - started)
    path = None
    if cache_dir is not False:
        directory = pathlib.Path(default_cache_dir() if cache_dir is None else cache_dir)
        path = directory / f'{cache_key(vertices, faces, params)}.npz'
        pieces = _read_cache(path)
        if pieces is not None:
            return ConvexPieces(vertices=pieces, method='coacd', cached=True,
                                cache_file=str(path))
    pieces = _run_coacd(vertices, faces, params)
    seconds = time.perf_counter() - started
    if path is not None:
        _write_cache(path, pieces)
    return ConvexPieces(vertices=pieces, method='coacd', seconds=seconds,
                        cache_file=str(path) if path is not None else '')


def _run_coacd(vertices, faces, params):
    try:
        import coacd  # lazy: an optional heavy dependency, needed for non-convex meshes only
    except ImportError as error:
        raise ImportError('the physics check needs coacd for non-convex meshes: pip install '
                          'coacd==1.0.14 (see requirements.txt)') from error
    coacd.set_log_level('error')
    settings = dataclasses.asdict(params)
    settings['threshold'] = effective_threshold(vertices, params)
    del settings['max_concavity']
    if params.preprocess_mode == 'auto':
        # CoACD's own 'auto' check remeshes some closed scans (10 s instead of 2 s for the
        # duck): decide from trimesh's watertightness instead.
        closed = trimesh.Trimesh(vertices, faces, process=False).is_watertight
        settings['preprocess_mode'] = 'off' if closed else 'on'
    parts = coacd.run_coacd(coacd.Mesh(vertices, faces), **settings)
    pieces = tuple(np.asarray(part[0], dtype=np.float64) for part in parts
                   if _valid_piece(np.asarray(part[0], dtype=np.float64)))
    if not pieces:
        hull = trimesh.Trimesh(vertices, faces, process=False).convex_hull
        pieces = (np.asarray(hull.vertices, dtype=np.float64),)
    return pieces


def _read_cache(path):
    try:
        with np.load(path, allow_pickle=False) as data:
            points, offsets = data['points'], data['offsets']
    except (OSError, KeyError, ValueError):
        return None
    if points.ndim != 2 or points.shape[1:] != (3,) or offsets.ndim != 1 or len(offsets) < 2:
        return None
    return tuple(points[offsets[i]:offsets[i + 1]].astype(np.float64)
                 for i in range(len(offsets) - 1))


def _write_cache(path, pieces):
    offsets = np.cumsum([0] + [len(piece) for piece in pieces]).astype(np.int64)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        handle, temporary = tempfile.mkstemp(dir=path.parent, prefix='.tmp-', suffix='.npz')
        with os.fdopen(handle, 'wb') as stream:
            np.savez(stream, points=np.concatenate(pieces), offsets=offsets)
        os.replace(temporary, path)
    except OSError:
        # A read-only or full cache directory only costs the time of the next decomposition.
        try:
            os.unlink(temporary)
        except (OSError, UnboundLocalError):
            pass
