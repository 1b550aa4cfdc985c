"""
The segment JSON of ``quadgrasp segment`` (see the README); the plan document is ``records``.

The plan document and its grasps (``quadgrasp plan --json``, the batch database's records) are
written and read in ``quadgrasp_core.serving.records``.
"""

import numpy as np

#: Version of the JSON documents written by ``segment`` (and ``simulate``).
JSON_VERSION = 1


def input_face_labels(decomposition, input_faces):
    """Return the region id of every input face (-1 where intake dropped the face)."""
    labels = np.full(input_faces, -1, dtype=np.int64)
    source = np.asarray(decomposition.mesh.source_faces, dtype=np.int64)
    labels[source] = np.asarray(decomposition.face_labels, dtype=np.int64)
    return labels
