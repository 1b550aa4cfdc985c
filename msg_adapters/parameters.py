"""Turn the node's ROS-free parameter specs into ``rcl_interfaces/ParameterDescriptor``."""

from rcl_interfaces.msg import FloatingPointRange
from rcl_interfaces.msg import IntegerRange
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.msg import ParameterType

_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
          float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING,
          list: ParameterType.PARAMETER_DOUBLE_ARRAY}


def parameter_descriptor(spec):
    """
    Return the ParameterDescriptor of a ``quadgrasp_core.serving.parameters.ParameterSpec``.

    Floats get a ``floating_point_range`` with ``step = 0.0`` (any value in the range),
    integers an ``integer_range`` with step 1; choices go into ``additional_constraints``.
    """
    descriptor = ParameterDescriptor(
        name=spec.name, type=_TYPES[type(spec.default)], description=spec.description,
        read_only=spec.read_only)
    if spec.choices:
        descriptor.additional_constraints = 'one of: ' + ', '.join(spec.choices)
    if isinstance(spec.default, float) and spec.minimum is not None:
        descriptor.floating_point_range = [FloatingPointRange(
            from_value=float(spec.minimum), to_value=float(spec.maximum), step=0.0)]
    elif isinstance(spec.default, int) and not isinstance(spec.default, bool) and (
            spec.minimum is not None):
        descriptor.integer_range = [IntegerRange(
            from_value=int(spec.minimum), to_value=int(spec.maximum), step=1)]
    return descriptor
