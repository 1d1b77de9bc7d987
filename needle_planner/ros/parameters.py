"""ROS parameters declared from settings dataclasses (needle_planner.model.settings): the
descriptor (description, range, read-only) comes from the field, and a value set while the node
runs is checked against the same spec, so an out-of-range or unknown value is refused with the
reason instead of taking effect."""

from __future__ import annotations

import weakref

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)

from needle_planner.model.settings import SettingError, Spec, check_value, specs


def descriptor(spec: Spec) -> ParameterDescriptor:
    """The ROS descriptor of a setting."""
    text = spec.description
    if spec.choices is not None:
        text += f" (one of: {', '.join(spec.choices)})"
    found = ParameterDescriptor(description=text, read_only=spec.read_only)
    if isinstance(spec.default, bool) or spec.low is None or spec.high is None:
        return found
    if isinstance(spec.default, int):
        found.integer_range = [IntegerRange(from_value=int(spec.low), to_value=int(spec.high),
                                            step=1)]
    else:
        found.floating_point_range = [FloatingPointRange(from_value=float(spec.low),
                                                         to_value=float(spec.high), step=0.0)]
    return found


def declare(node, settings_class, prefix: str = "") -> list[Spec]:
    """Declare a parameter for every setting of `settings_class` (its name after `prefix`) and
    refuse values that do not fit their spec when set later; returns the specs."""
    found = specs(settings_class)
    by_name = {prefix + spec.name: spec for spec in found}
    for name, spec in by_name.items():
        node.declare_parameter(name, spec.default, descriptor(spec))

    def check(parameters) -> SetParametersResult:
        for parameter in parameters:
            spec = by_name.get(parameter.name)
            if spec is None:
                continue
            try:
                check_value(spec, parameter.value)
            except SettingError as error:
                return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(check)
    # A value set, by a service call or the node itself, makes read() build the settings again.
    node.add_post_set_parameters_callback(lambda _: _READ.pop(node, None))
    return found


# The settings read last, per node and settings class: read() runs for every request on the
# planner's answer path, and building them from the parameters each time took 0.15 ms a class.
_READ: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def read(node, settings_class, prefix: str = ""):
    """An instance of `settings_class` from the node's current parameter values (kept until a
    parameter of the node is set)."""
    kept = _READ.setdefault(node, {})
    key = (settings_class, prefix)
    if key not in kept:
        kept[key] = settings_class(**{spec.name: node.get_parameter(prefix + spec.name).value
                                      for spec in specs(settings_class)})
    return kept[key]
