"""
Scores of a point-cloud segmentation against the ground truth of a synthetic scene.

Pure functions for the benchmarks of the cloud planner (no files, no printing):

- ``segment_of_points(truth_count, segments)``: per-object index arrays into the unorganised
  cloud (``SyntheticScene.cloud()``) -> the segment of every cloud point;
- ``segments_near_points(cloud, point_sets, radius)``: per-object point arrays (e.g. after a
  voxel grid, so not cloud points) -> index arrays, every cloud point given to the segment of
  its nearest segment point within ``radius``;
- ``score_segmentation(truth, segment, names)``: per ground-truth object its visible points,
  the segments holding >= ``SHARE`` of them, and whether it is found, split or merged;
- ``summary(scores, min_points)``: the numbers the issue asks for.

Definitions (object i with ``visible`` points; ``count(i, s)`` of them in segment s):
found: one segment holds >= ``FOUND`` of its points and is mostly (> ``FOUND``) its own;
split: >= 2 segments hold >= ``SHARE`` of its points each; merged: one segment holds >=
``SHARE`` of its points and >= ``SHARE`` of another object's.
"""

import dataclasses

import numpy as np
from scipy.spatial import cKDTree

# Fraction of an object's points (and of its segment) that make it found.
FOUND = 0.5
# Fraction of an object's points that count a segment as holding a part of it.
SHARE = 0.2


@dataclasses.dataclass(frozen=True)
class ObjectScore:
    """
    How one ground-truth object came out of the segmentation.

    Attributes
    ----------
    label : int
        The object's label in the scene (1..k).
    name : str
    visible : int
        Its points in the cloud.
    segments : tuple of int
        The segments holding >= SHARE of its points, the largest share first.
    best : int
        The segment holding most of its points (-1: none holds any).
    best_fraction : float
        The fraction of its points in ``best``.
    purity : float
        The fraction of ``best`` 's points that are the object's.
    found, split, merged : bool
        See the module docstring.

    """

    label: int
    name: str
    visible: int
    segments: tuple
    best: int
    best_fraction: float
    purity: float
    found: bool
    split: bool
    merged: bool


def segment_of_points(point_count, segments):
    """
    Return the segment index of every cloud point, (point_count,) int64, -1 for none.

    ``segments`` is a sequence of index arrays into the cloud; ``ValueError`` when an index is
    out of range or a point is in two segments.
    """
    segment = np.full(point_count, -1, dtype=np.int64)
    for s, indices in enumerate(segments):
        indices = np.asarray(indices, dtype=np.int64).reshape(-1)
        if len(indices) and (indices.min() < 0 or indices.max() >= point_count):
            raise ValueError(f'segment {s} has indices outside the cloud of {point_count} points')
        if np.any(segment[indices] >= 0) or len(np.unique(indices)) != len(indices):
            raise ValueError(f'segment {s} shares points with an earlier segment or repeats one')
        segment[indices] = s
    return segment


def segments_near_points(cloud, point_sets, radius=0.01):
    """
    Return per-segment index arrays into ``cloud`` for segments given as point arrays.

    Every cloud point (``cloud`` (N, 3) m) goes to the segment of its nearest point among all
    ``point_sets`` ((n_s, 3) m each) when that point is within ``radius`` m, else to none. A
    downsampled segment thus claims the cloud points it stands for.
    """
    cloud = np.asarray(cloud, dtype=np.float64).reshape(-1, 3)
    sets = [np.asarray(p, dtype=np.float64).reshape(-1, 3) for p in point_sets]
    if not any(len(p) for p in sets):
        return [np.zeros(0, dtype=np.int64) for _ in sets]
    owner = np.concatenate([np.full(len(p), s) for s, p in enumerate(sets)])
    distance, nearest = cKDTree(np.concatenate(sets)).query(cloud, distance_upper_bound=radius)
    near = np.isfinite(distance)
    chosen = np.full(len(cloud), -1)
    chosen[near] = owner[nearest[near]]
    return [np.flatnonzero(chosen == s) for s in range(len(sets))]


def score_segmentation(truth, segment, names=None):
    """
    Return the ``ObjectScore`` of every ground-truth object, in label order.

    Parameters
    ----------
    truth : (N,) int
        Ground-truth label of every cloud point (0 the table, 1..k objects, -1 ignored).
    segment : (N,) int
        The segment of every point (``segment_of_points``), -1 for none.
    names : sequence of str, optional
        Object names by label - 1 (default ``object<label>``); its length sets k (default:
        the largest label in ``truth``).

    """
    truth = np.asarray(truth, dtype=np.int64).reshape(-1)
    segment = np.asarray(segment, dtype=np.int64).reshape(-1)
    if truth.shape != segment.shape:
        raise ValueError(f'truth and segment differ in length: {len(truth)} vs {len(segment)}')
    count = len(names) if names is not None else int(max(truth.max(initial=0), 0))
    segments = int(segment.max(initial=-1)) + 1
    kept = (truth >= 0) & (segment >= 0)
    table = np.zeros((count + 1, max(segments, 1)), dtype=np.int64)
    np.add.at(table, (truth[kept], segment[kept]), 1)
    sizes = np.bincount(segment[segment >= 0], minlength=max(segments, 1))
    visible = np.bincount(truth[truth >= 0], minlength=count + 1)
    holds = table[1:] >= SHARE * np.maximum(visible[1:, None], 1)
    holds &= table[1:] > 0
    scores = []
    for i in range(1, count + 1):
        row = table[i]
        order = [int(s) for s in np.argsort(-row, kind='stable') if holds[i - 1, s]]
        best = int(np.argmax(row)) if row.max(initial=0) > 0 else -1
        fraction = row[best] / visible[i] if best >= 0 else 0.0
        purity = row[best] / sizes[best] if best >= 0 else 0.0
        merged = any(np.count_nonzero(holds[:, s]) >= 2 for s in order)
        scores.append(ObjectScore(
            label=i, name=names[i - 1] if names is not None else f'object{i}',
            visible=int(visible[i]), segments=tuple(order), best=best,
            best_fraction=float(fraction), purity=float(purity),
            found=bool(fraction >= FOUND and purity > FOUND), split=len(order) >= 2,
            merged=bool(merged)))
    return scores


def score_scene(scene, segments):
    """Return ``score_segmentation`` of a ``SyntheticScene`` for index arrays into its cloud."""
    _, truth = scene.cloud()
    return score_segmentation(truth, segment_of_points(len(truth), segments),
                              [o.name for o in scene.objects])


def summary(scores, min_points=500):
    """
    Return the issue's numbers for a list of ``ObjectScore`` (one scene or many).

    A dict: ``objects`` with >= ``min_points`` visible points, how many of them are ``found``,
    ``found_fraction`` (1.0 when there are none), and ``split`` / ``merged`` counts over those
    objects.
    """
    counted = [s for s in scores if s.visible >= min_points]
    found = sum(s.found for s in counted)
    return {'objects': len(counted), 'found': found,
            'found_fraction': found / len(counted) if counted else 1.0,
            'split': sum(s.split for s in counted), 'merged': sum(s.merged for s in counted)}
