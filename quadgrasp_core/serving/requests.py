"""
The ROS-free request and outcome of one plan (``msg_adapters.services`` converts the messages).

A request carries the scene inputs besides the object (support plane, obstacles) as
``scene`` values; the service builds the ``scene.Scene`` once the object is prepared.

``Outcome`` numbers equal the RESULT_* constants of ``PlanGrasps.srv`` (a test checks it).
"""

import dataclasses
import enum
import traceback

import numpy as np
from quadgrasp_core.errors import CloudError, GripperError, MeshError, ParameterError
from quadgrasp_core.errors import PlanningTimeout


class Outcome(enum.IntEnum):
    """Result code of a plan request (the RESULT_* constants of ``PlanGrasps.srv``)."""

    SUCCESS = 0
    INVALID_MESH = 1
    NO_MESH = 2
    MESH_TOO_LARGE = 3
    INVALID_REQUEST = 4
    NO_SUITABLE_SURFACE = 5
    NO_FEASIBLE_GRASP = 6
    TIMED_OUT = 7
    # The planner's queue is full (a burst of expensive requests): nothing was planned; the
    # message says when to call again. Cheap requests (cached object and plan) never get it.
    BUSY = 8
    # The point cloud is unusable (malformed, no support plane, nothing on it).
    INVALID_CLOUD = 9
    INTERNAL_ERROR = 99


@dataclasses.dataclass(frozen=True)
class PlanRequest:
    """
    One plan request, in SI units; the zero/empty values mean "use the node's setting".

    Attributes
    ----------
    object_id : str
        Cache key of the object; '' to key it by its content hash.
    vertices : (n, 3) float64, metres, or None
        Inline mesh (None: the mesh cached under ``object_id``, else the last topic mesh).
    faces : (m, 3) int64 or None
        Triangles of the inline mesh.
    translation : (3,) float64, metres
        Origin of the mesh frame in the request's frame (``mesh_pose``).
    rotation : (3, 3) float64
        Orientation of the mesh frame in the request's frame.
    max_grasps : int
        Most grasps returned; 0: the settings' ``max_grasps``.
    min_quality : float or None
        Smallest quality; None: the settings'.
    surface_types : frozenset of int or None
        SurfaceType values to plan on; None: all graspable types.
    gripper_overrides : dict of str to float
        Gripper fields to replace (values <= 0 keep the settings' gripper value).
    timeout : float or None, seconds
        Time budget; None: the settings' ``default_timeout``. It counts from ``received``.
    received : float or None, ``time.monotonic()`` seconds
        When the request arrived (the node's callback sets it before converting the message);
        None: when ``GraspService.plan`` is called.
    n_faces, n_vertices : int
        Size of the inline mesh as the message announced it (checked against the limits before
        the arrays are converted).
    support_plane : scene.SupportPlane or None
        The support plane of the request's scene, in the request's frame (the service brings
        it into the mesh frame: ``serving.context``); None: the settings'.
    approach_direction : (3,) float tuple or None
        In the request's frame; None: the settings'.
    max_approach_angle : float, radians, or None
        None: the settings'.
    mass : float, kg, or None
        None: volume x density.
    center_of_mass : (3,) float tuple or None
        Mesh frame, metres; None: the volume centroid.
    gravity : (3,) float tuple or None
        In the request's frame; None: against the support plane's normal, else the settings'.
    metric : str or None
        Ranking metric; None: the settings'.
    obstacles : tuple of scene.Obstacle
        The obstacles of the request's scene: geometry the gripper must not touch at the grasp,
        along its approach or in the robustness samples, in the MESH frame (the adapter moves
        them there: ``msg_adapters.moveit.obstacle_meshes``); ().
    cancel : threading.Event or None
        Set by the caller to give up on the request: the plan stops at its next check (about
        10 ms; a decomposition in flight finishes on its worker and stays cached) and the
        outcome is ``TIMED_OUT`` with a message saying it was cancelled.
    on_candidates : callable or None
        ``on_candidates(evaluated, gripper)``, called once the candidates are evaluated and
        before the selection (``evaluated``: the ``evaluate.evaluate_candidates`` result in the
        mesh frame, ``candidates`` best epsilon first, not yet checked against the request's
        support plane, approach cone, weight and obstacles); for progress feedback. What it
        raises is ignored.

    """

    object_id: str = ''
    vertices: object = None
    faces: object = None
    translation: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    rotation: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(3))
    max_grasps: int = 0
    min_quality: object = None
    surface_types: object = None
    gripper_overrides: dict = dataclasses.field(default_factory=dict)
    timeout: object = None
    received: object = dataclasses.field(default=None, compare=False)
    n_faces: int = 0
    n_vertices: int = 0
    support_plane: object = None
    approach_direction: object = None
    max_approach_angle: object = None
    mass: object = None
    center_of_mass: object = None
    gravity: object = None
    metric: object = None
    obstacles: tuple = ()
    cancel: object = dataclasses.field(default=None, compare=False)
    on_candidates: object = dataclasses.field(default=None, compare=False)


@dataclasses.dataclass
class PlanOutcome:
    """
    What a plan request came to (filled into the response by ``msg_adapters.services``).

    Attributes
    ----------
    code : Outcome
        Result code.
    message : str
        The outcome in words; on failure, what was wrong and what to change.
    result : grasping.results.PlanResult or None
        The plan in the object's frame (None when no plan was made).
    translation : (3,) float64, metres; rotation : (3, 3) float64
        The request's mesh pose, applied to the grasps in the response.
    gripper : gripper.Gripper or None
        The gripper planned with (the settings' with the request's overrides).
    e_n_model : str
        Which e_n the quality used (``'stress'`` or ``'ciocarlie'``).
    label : str
        The object's name in log lines.
    n_faces : int
        Faces of the mesh planned on.
    cache_hit : bool or None
        True: the object was prepared before this request; False: prepared for it; None: no
        object reached.
    plan_cache_hit : bool
        True: the plan itself came from the plan cache (only the pose was applied).
    time_decomposition : float, seconds
        Decomposition time spent for this request (0.0 on a cache hit).
    time_total : float, seconds
        Wall time of the request.
    object_ids : (k,) int64 or None
        A cloud plan: the segmented object of every grasp (None: a mesh plan).
    objects_found : int
        A cloud plan: the objects segmented (0 for a mesh plan).
    cloud_plan : clouds.planning.CloudPlan or None
        A cloud plan: the segmentation and the plans per object (markers draw them).

    """

    code: Outcome
    message: str
    result: object = None
    translation: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    rotation: np.ndarray = dataclasses.field(default_factory=lambda: np.eye(3))
    gripper: object = None
    e_n_model: str = 'stress'
    label: str = '?'
    n_faces: int = 0
    cache_hit: object = None
    plan_cache_hit: bool = False
    time_decomposition: float = 0.0
    time_total: float = 0.0
    object_ids: object = None
    objects_found: int = 0
    cloud_plan: object = None

    @property
    def success(self):
        """Return True when at least one grasp is returned."""
        return self.code == Outcome.SUCCESS


class RequestFailure(Exception):
    """A request that cannot be served, with its ``Outcome`` code and message."""

    def __init__(self, code, message):
        super().__init__(message)
        self.code = Outcome(code)


#: What each kind of bad input becomes: its ``Outcome`` code and the message's first words.
_INPUT_FAILURES = ((MeshError, Outcome.INVALID_MESH, 'invalid mesh'),
                   (CloudError, Outcome.INVALID_CLOUD, 'invalid cloud'),
                   ((GripperError, ParameterError), Outcome.INVALID_REQUEST, 'invalid request'))


def record_failure(outcome, error, timeout_hint):
    """
    Set ``outcome``'s code and message for the exception ``error`` a request raised.

    ``RequestFailure`` keeps its code; bad input (``_INPUT_FAILURES``) says what was wrong;
    ``PlanningTimeout`` adds ``timeout_hint`` (what to change); anything else is an internal
    error with its traceback (call from the ``except`` clause).
    """
    if isinstance(error, RequestFailure):
        outcome.code, outcome.message = error.code, str(error)
        return
    for kinds, code, words in _INPUT_FAILURES:
        if isinstance(error, kinds):
            outcome.code, outcome.message = code, f'{words}: {error}'
            return
    if isinstance(error, PlanningTimeout):
        outcome.code, outcome.message = Outcome.TIMED_OUT, f'timed out: {error}; {timeout_hint}'
        return
    outcome.code = Outcome.INTERNAL_ERROR
    outcome.message = (f'internal error: {type(error).__name__}: {error}\n'
                       f'{traceback.format_exc()}')
