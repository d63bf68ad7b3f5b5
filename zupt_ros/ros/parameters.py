"""ROS parameters of zupt_node from the one schema (`zupt_ros.core.config.parameter_schema`).

Every key is declared with its type, description (with unit and when it applies), range
(FloatingPointRange / IntegerRange) and read-only flag; a bad value at start-up is one
`ConfigError` line naming the key, the value and what is allowed. Start-up values are checked by
the core's rules (`zupt_ros.core.config.coerce_value`, the same as for `NavConfig.from_yaml`): an
integer is accepted for a float parameter, a whole float (``1e2``) for an integer one, an unknown
key is refused.
"""

from __future__ import annotations

import math
import sys

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

from zupt_ros.core.config import (
    ROS_NODE_PARAMETER_PREFIXES,
    ROS_NODE_PARAMETERS,
    ConfigError,
    coerce_value,
)

_PARAM_TYPES = {bool: ParameterType.PARAMETER_BOOL, int: ParameterType.PARAMETER_INTEGER,
                float: ParameterType.PARAMETER_DOUBLE, str: ParameterType.PARAMETER_STRING}
_TYPE_WORDS = {bool: 'true or false', int: 'an integer', float: 'a number', str: 'a string'}


def parameter_descriptor(key: str, meta: dict) -> ParameterDescriptor:
    """The ROS descriptor of one schema entry: type, description with unit, range, read-only."""
    default = meta['default']
    kind = type(default)
    text = meta['description']
    if meta.get('unit'):
        text += f" [{meta['unit']}]"
    constraints = ''
    choices = meta.get('choices')
    if choices is not None:
        constraints = 'one of: ' + ', '.join(str(c) for c in choices)
    section = key.partition('.')[0]
    if not meta.get('read_only'):
        text += ('; applies at once' if section == 'node'
                 else '; applies at the next ~/reset (at once before the first alignment)')
    d = ParameterDescriptor(name=key, type=_PARAM_TYPES[kind], description=text,
                            read_only=bool(meta.get('read_only')),
                            additional_constraints=constraints)
    lo, hi = meta.get('min'), meta.get('max')
    if kind is float and (lo is not None or hi is not None):
        d.floating_point_range = [FloatingPointRange(
            from_value=float(-sys.float_info.max if lo is None else lo),
            to_value=float(sys.float_info.max if hi is None else hi), step=0.0)]
    elif kind is int and (lo is not None or hi is not None):
        lo_i = int(-(2**63) if lo is None else lo)
        step = 1
        if choices is not None and len(choices) > 1:
            step = math.gcd(*(int(c) - lo_i for c in choices if int(c) != lo_i))
        d.integer_range = [IntegerRange(from_value=lo_i,
                                        to_value=int(2**63 - 1 if hi is None else hi), step=step)]
    return d


def declare_parameters(node, schema: dict) -> dict:
    """Declare every key of ``schema`` (`parameter_schema`) on ``node`` with its descriptor;
    returns {key: value}. ConfigError (one line) for an unknown key, a value out of range or of
    the wrong type.

    The node must be built with ``automatically_declare_parameters_from_overrides``: every
    override (params file, ``-p``, ``parameter_overrides``) is then a parameter already, found
    through the public API and checked against the schema by `coerce_value`; each schema key is
    re-declared with its descriptor and the typed value (``ignore_override``), which ROS checks
    again against the descriptor's type and range."""
    given = node.get_parameters_by_prefix('')
    unknown = sorted(k for k in given if k not in schema and k not in ROS_NODE_PARAMETERS
                     and not k.startswith(ROS_NODE_PARAMETER_PREFIXES))
    if unknown:
        raise ConfigError(f'unknown parameter {unknown[0]!r} (see config/zupt.yaml for the '
                          'known keys)')
    values = {}
    for key, meta in schema.items():
        value = meta['default']
        if key in given:
            value = coerce_value(key, given[key].value)
            node.undeclare_parameter(key)
        try:
            param = node.declare_parameter(key, value, parameter_descriptor(key, meta),
                                           ignore_override=True)
        except InvalidParameterValueException:
            unit = f" {meta['unit']}" if meta.get('unit') else ''
            if meta.get('choices') is not None and type(meta['default']) is int:
                allowed = 'one of ' + ', '.join(str(c) for c in meta['choices'])
            else:
                allowed = f"within [{meta.get('min')}, {meta.get('max')}]{unit}"
            raise ConfigError(f'parameter {key} = {value!r}{unit} is out of range: must be '
                              f'{allowed}') from None
        except InvalidParameterTypeException:
            raise ConfigError(f'parameter {key} = {value!r} has the wrong type: must be '
                              f"{_TYPE_WORDS[type(meta['default'])]}") from None
        values[key] = param.value
    return values
