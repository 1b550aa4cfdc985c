"""
Exception types raised by quadgrasp_core.

Every error that bad input can cause is one of these, with a message that says what was wrong
and what to change. They subclass ``ValueError`` where the cause is a bad value, so callers that
only know the standard library can still catch them.
"""


class QuadgraspError(Exception):
    """Base class of every error raised on purpose by quadgrasp_core."""


class MeshError(QuadgraspError, ValueError):
    """The mesh is unusable: empty, non-finite, indices out of range, or too degenerate."""


class GripperError(QuadgraspError, ValueError):
    """A gripper description is invalid: unknown preset, missing or out-of-range value."""


class ParameterError(QuadgraspError, ValueError):
    """A planning or decomposition parameter is out of its documented range."""


class PlanningTimeout(QuadgraspError):
    """The time budget of a planning request ran out."""
