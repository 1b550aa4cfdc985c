"""
Hostile input (issue 13): typed intake, overflow, and property-based tests of the entry points.

The oracle of every property: a result or a documented error (``MeshError``,
``ParameterError``, ``GripperError``, ``PlanningTimeout``), within the deadline, no other
exception. Profiles: ``ci`` (seeded, the default here, well under 2 minutes for the whole
file) and ``long`` (``bench/bench_fuzz.py``, 10,000+ cases).
"""

import dataclasses
import math
import time

from hypothesis import given
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st
from msg_adapters.meshes import mesh_arrays_from_cdr, mesh_cdr
from msg_adapters.services import core_request, plan_request, with_mesh
import numpy as np
import pytest
from quadgrasp_core.errors import GripperError, MeshError, ParameterError, PlanningTimeout
from quadgrasp_core.grasping.params import PlanParams
from quadgrasp_core.grasping.planner import plan_grasps
from quadgrasp_core.gripper import DEFAULT_GRIPPER, GRIPPER_FIELDS, load_gripper
from quadgrasp_core.objects import GraspableObject
from quadgrasp_core.presentation import shapes
from quadgrasp_core.serving.parameters import parameter_specs, settings_from_values
from quadgrasp_core.serving.requests import Outcome
from quadgrasp_core.serving.service import GraspService
from timing import served_heap

settings.register_profile(
    'ci', max_examples=120, derandomize=True, deadline=None, print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.register_profile(
    'long', max_examples=2500, derandomize=False, deadline=None, print_blob=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
settings.load_profile('ci')

#: The errors bad input may raise (documented in quadgrasp_core.errors).
DOCUMENTED = (MeshError, ParameterError, GripperError, PlanningTimeout)
# A deadline may be overrun by this fraction plus SLACK seconds (issue 13).
OVERRUN = 0.10
SLACK = 0.05

GRIPPER = load_gripper(DEFAULT_GRIPPER)

# ---- strategies -------------------------------------------------------------------------------

HOSTILE_FLOATS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True, width=64),
    st.sampled_from([0.0, -0.0, 1e-320, -1e-300, 1e-30, 1e30, 1e77, 1e100, 1e154, 1e200,
                     -1e308, math.nan, math.inf, -math.inf, 0.05, -0.05]))


@st.composite
def hostile_meshes(draw):
    """Return ``(vertices, faces)``: a small real object mangled, or random arrays."""
    kind = draw(st.sampled_from(['scaled', 'mangled', 'random', 'dtype', 'shape']))
    vertices, faces = draw(st.sampled_from([
        shapes.sphere(radius=0.03, subdivisions=1), shapes.box(resolution=2),
        shapes.elliptic_cylinder(segments=12)]))
    vertices, faces = vertices.copy(), faces.copy()
    if kind == 'scaled':
        scale = 10.0 ** draw(st.integers(-320, 308))
        with np.errstate(over='ignore', under='ignore'):
            vertices = vertices * scale + draw(HOSTILE_FLOATS) * (draw(st.booleans()))
    elif kind == 'mangled':
        for _ in range(draw(st.integers(1, 4))):
            row = draw(st.integers(0, len(vertices) - 1))
            vertices[row, draw(st.integers(0, 2))] = draw(HOSTILE_FLOATS)
        if draw(st.booleans()):
            faces[draw(st.integers(0, len(faces) - 1)), draw(st.integers(0, 2))] = draw(
                st.integers(-2 ** 40, 2 ** 40))
        if draw(st.booleans()):
            faces = faces[:draw(st.integers(0, len(faces)))]
    elif kind == 'random':
        n = draw(st.integers(0, 40))
        m = draw(st.integers(0, 40))
        vertices = np.array(draw(st.lists(HOSTILE_FLOATS, min_size=3 * n, max_size=3 * n)),
                            dtype=np.float64).reshape(n, 3)
        faces = np.array(draw(st.lists(st.integers(-1, n + 1), min_size=3 * m,
                                       max_size=3 * m)), dtype=np.int64).reshape(m, 3)
    elif kind == 'dtype':
        vertices = vertices.astype(draw(st.sampled_from(
            [np.complex128, np.str_, object, np.bool_, np.float16, np.float32, np.int32,
             np.uint8, np.bytes_])))
        faces = faces.astype(draw(st.sampled_from(
            [np.int8, np.uint16, np.float64, np.float32, np.bool_, np.str_, object,
             np.complex64])))
        if faces.dtype.kind == 'f' and draw(st.booleans()):
            faces = faces + 0.5
    else:
        shape = draw(st.sampled_from([(0,), (3,), (5, 2), (4, 3, 1), (0, 3), (2, 4)]))
        vertices = np.zeros(shape) if draw(st.booleans()) else vertices
        faces = np.zeros(shape, dtype=np.int64) if draw(st.booleans()) else faces[:, :2]
    return vertices, faces


PLAN_FIELD_VALUES = st.one_of(
    HOSTILE_FLOATS, st.integers(-2 ** 63, 2 ** 63), st.booleans(), st.none(), st.text(
        max_size=5), st.lists(st.one_of(st.integers(-3, 12), st.floats(-1, 12)), max_size=4),
    st.sampled_from(['l1', 'linf', 'mesh', 'analytic', 'stress', 'ciocarlie', 'epsilon']))
PLAN_FIELDS = tuple(field.name for field in dataclasses.fields(PlanParams))


@st.composite
def plan_params_kwargs(draw):
    """Return keyword values for PlanParams: a few fields with hostile values."""
    names = draw(st.lists(st.sampled_from(PLAN_FIELDS), max_size=3, unique=True))
    return {name: draw(PLAN_FIELD_VALUES) for name in names}


# ---- regression tests of the intake (issue 13, defects 3 and 4) ---------------------------------


def test_complex_string_object_and_boolean_vertices_are_mesh_errors():
    vertices, faces = shapes.sphere(radius=0.05, subdivisions=1)
    for dtype, words in ((complex, 'complex'), (str, 'strings'), (object, 'objects'),
                         (bool, 'booleans'), (np.bytes_, 'bytes')):
        with pytest.raises(MeshError, match=f'{words}.*send an \\(n, 3\\) array of float'):
            GraspableObject.from_mesh(vertices.astype(dtype), faces)


def test_non_integer_faces_are_mesh_errors_that_say_what_to_send():
    vertices, faces = shapes.sphere(radius=0.05, subdivisions=1)
    for dtype in (bool, str, object, complex):
        with pytest.raises(MeshError, match='send an \\(m, 3\\) integer array'):
            GraspableObject.from_mesh(vertices, faces.astype(dtype))
    with pytest.raises(MeshError, match='non-integral values .*triangle 0'):
        GraspableObject.from_mesh(vertices, faces + 0.5)
    # whole-number floats are still accepted
    GraspableObject.from_mesh(vertices, faces.astype(np.float64))


def test_overflowing_coordinates_are_a_mesh_error_naming_the_scale():
    for radius in (1e77, 1e100, 1e160):
        with pytest.raises(MeshError, match='too large.*scale of the mesh.*metres'):
            GraspableObject.from_mesh(*shapes.sphere(radius=radius, subdivisions=1))
    with pytest.raises(MeshError, match='too small.*metres'):
        GraspableObject.from_mesh(*shapes.sphere(radius=1e-40, subdivisions=1))
    # large and small, but representable: prepared as usual
    for radius in (1e-20, 1e20):
        GraspableObject.from_mesh(*shapes.sphere(radius=radius, subdivisions=1))


def test_the_node_answers_an_overflowing_mesh_invalid_mesh():
    request = plan_request(*shapes.sphere(radius=1.0, subdivisions=1))
    for point in request.mesh.vertices:
        point.x, point.y, point.z = point.x * 1e100, point.y * 1e100, point.z * 1e100
    service = GraspService()
    try:
        values = {spec.name: spec.default for spec in parameter_specs()}
        outcome = service.plan(with_mesh(core_request(request), request, 200000),
                               settings_from_values(values))
        assert outcome.code == Outcome.INVALID_MESH, outcome.message
        assert 'too large' in outcome.message and 'metres' in outcome.message
    finally:
        service.shutdown()


def test_non_integral_surface_types_are_parameter_errors():
    for value in ([1.5], [2.0000001], ['2'], [True], [11], [-1]):
        with pytest.raises(ParameterError, match='surface_types'):
            PlanParams(surface_types=value)
    assert PlanParams(surface_types=[2, 3]).surface_types == frozenset({2, 3})


def test_one_triangle_without_vertices_is_named_so():
    with pytest.raises(MeshError, match='triangles but no vertices'):
        GraspableObject.from_mesh(np.zeros((0, 3)), [[0, 1, 2]])


# ---- properties --------------------------------------------------------------------------------


def _prepared(vertices, faces):
    """Return the object of a mesh, or None after a documented error."""
    try:
        graspable = GraspableObject.from_mesh(vertices, faces)
    except (MeshError, ParameterError):
        return None
    assert isinstance(graspable, GraspableObject)
    return graspable


@given(hostile_meshes())
def test_from_mesh_gives_an_object_or_a_mesh_error(mesh):
    _prepared(*mesh)


_OBJECTS = {}


def _small_object(name):
    """Return a prepared small test object (cached across examples)."""
    if name not in _OBJECTS:
        _OBJECTS[name] = GraspableObject.from_mesh(*{
            'sphere': lambda: shapes.sphere(radius=0.03, subdivisions=2),
            'box': lambda: shapes.box(size=(0.04, 0.05, 0.08), resolution=4),
            'can': lambda: shapes.can(segments=24)}[name]())
    return _OBJECTS[name]


@given(st.sampled_from(['sphere', 'box', 'can']), plan_params_kwargs(),
       st.floats(0.005, 0.3))
def test_plan_grasps_gives_a_result_or_a_documented_error_in_time(name, kwargs, timeout):
    graspable = _small_object(name)
    try:
        params = PlanParams(**kwargs)
    except ParameterError:
        params = None
    with served_heap():
        start = time.perf_counter()
        try:
            result = plan_grasps(graspable, GRIPPER, params, timeout=timeout)
        except PlanningTimeout:
            result = None
        elapsed = time.perf_counter() - start
    assert elapsed <= timeout * (1.0 + OVERRUN) + SLACK
    if result is not None:
        assert all(g.quality > 0.0 for g in result.grasps)


@given(plan_params_kwargs())
def test_plan_params_validate_or_raise_parameter_error(kwargs):
    try:
        PlanParams(**kwargs)
    except ParameterError:
        pass


@given(st.dictionaries(st.sampled_from([f.name for f in GRIPPER_FIELDS if f.name != 'name']),
                       PLAN_FIELD_VALUES, max_size=4))
def test_gripper_overrides_validate_or_raise_gripper_error(values):
    try:
        GRIPPER.with_overrides(**values)
    except GripperError:
        pass


@given(st.one_of(st.binary(max_size=600), st.builds(
    lambda data, cut, flips: _corrupted(data, cut, flips),
    st.sampled_from([mesh_cdr(*shapes.sphere(radius=0.03, subdivisions=1)),
                     mesh_cdr(*shapes.box(resolution=2))]),
    st.integers(0, 4000), st.lists(st.tuples(st.integers(0, 4000), st.integers(0, 255)),
                                   max_size=6))))
def test_mesh_payloads_from_the_topic_give_arrays_or_a_mesh_error(data):
    try:
        vertices, faces = mesh_arrays_from_cdr(data)
    except MeshError:
        return
    assert vertices.dtype == np.float64 and faces.dtype == np.int64


def _corrupted(data, cut, flips):
    """Return CDR bytes truncated at ``cut`` with some bytes replaced."""
    data = bytearray(data[:max(cut, 4)])
    for index, value in flips:
        if index < len(data):
            data[index] = value
    return bytes(data)


REQUEST_FLOATS = st.one_of(HOSTILE_FLOATS, st.floats(-2.0, 2.0))


@st.composite
def hostile_requests(draw):
    """Return a PlanGrasps request with a small mesh and hostile field values."""
    vertices, faces = draw(st.sampled_from([
        shapes.sphere(radius=0.03, subdivisions=1), shapes.box(resolution=2)]))
    request = plan_request(vertices, faces, timeout=draw(st.floats(0.01, 0.3)))
    for name in draw(st.lists(st.sampled_from([
            'min_quality', 'max_opening', 'pad_width', 'pad_length', 'finger_depth',
            'indentation_depth', 'friction_coefficient', 'grip_force', 'max_approach_angle',
            'mass']), max_size=3, unique=True)):
        setattr(request, name, draw(REQUEST_FLOATS))
    for vector in draw(st.lists(st.sampled_from(
            ['approach_direction', 'gravity', 'center_of_mass', 'mesh_pose.position',
             'mesh_pose.orientation']), max_size=2, unique=True)):
        target = request
        for part in vector.split('.'):
            target = getattr(target, part)
        for axis in ('x', 'y', 'z'):
            setattr(target, axis, draw(REQUEST_FLOATS))
    if draw(st.booleans()):
        request.use_center_of_mass = True
    if draw(st.booleans()):
        request.support_plane.coef = [draw(REQUEST_FLOATS) for _ in range(4)]
    if draw(st.booleans()):
        request.surface_types = bytes(draw(st.lists(st.integers(0, 255), max_size=3)))
    if draw(st.booleans()):
        request.metric = draw(st.sampled_from(['', 'l1', 'linf', 'epsilon', 'bogus', ' ']))
    if draw(st.booleans()):
        request.timeout.sec = draw(st.integers(-5, 0))
    return request


_SERVICE = {}


def _service():
    """Return one GraspService and its default settings for the request properties."""
    if not _SERVICE:
        values = {spec.name: spec.default for spec in parameter_specs()}
        _SERVICE['service'] = GraspService()
        _SERVICE['settings'] = settings_from_values(values)
    return _SERVICE['service'], _SERVICE['settings']


@given(hostile_requests())
def test_requests_become_core_requests_or_documented_errors_and_plans_never_fail(request):
    try:
        core = with_mesh(core_request(request), request, 200000)
    except (MeshError, ParameterError, GripperError):
        return
    service, config = _service()
    with served_heap():
        start = time.monotonic()
        outcome = service.plan(core, config)
        elapsed = time.monotonic() - start
    assert outcome.code != Outcome.INTERNAL_ERROR, outcome.message
    assert outcome.code in set(Outcome)
    budget = core.timeout or config.default_timeout
    # the decomposition of a new mesh is not bounded by the request (it stays cached), so
    # only a request whose object was ready is held to its budget
    if outcome.cache_hit:
        assert elapsed <= budget * (1.0 + OVERRUN) + SLACK + 0.05
