"""Declare a node's parameters from a `ParamTable` and guard every runtime change.

    self.params = declare_parameters(self, PARAMS, validate=check_forces, on_change=self.apply)
    cfg = self.params.config(DetectorSettings)          # the core's config dataclass
    rate = self.params["rate"]

What `declare_parameters` does:
* declares every Param with its default and a ParameterDescriptor: description (with the unit),
  FloatingPointRange / IntegerRange where the Param has a range, read_only unless `runtime=True`;
  float parameters are dynamically typed so `-p rate:=2` (an int) is accepted and converted; a
  'str_list' Param is a STRING_ARRAY (`-p topics:="[/a, /b]"`), every entry a non-empty string;
* checks the declared values (overrides from `-p`, a params file or `parameter_overrides`):
  type, finiteness, range, choices, then `validate(values)` for cross-parameter rules; a bad value
  raises ParameterError naming the parameter (the node's main exits 2 with that message);
* registers an on-set-parameters callback for later `set_parameters` calls: a read-only
  parameter (rclpy refuses it first: "Trying to set a read-only parameter: <name>."), a wrong
  type, an out-of-range value or a failed `validate` is refused with the reason (nothing is
  applied); an accepted change updates `NodeParameters.values` and then calls
  `on_change({name: value})`, where the node applies it (a node without `on_change` reads
  `values` at use). Parameters the table does not know (use_sim_time, joint limits declared by
  hexo_common.ros_limits, ...) pass through untouched.
"""
from __future__ import annotations

import sys
from typing import Any, Callable, Optional

from rcl_interfaces.msg import (FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType,
                                SetParametersResult)

from .parameters import Param, ParameterError, ParamTable

_FLOAT_MAX = sys.float_info.max
_INT_MIN, _INT_MAX = -(2 ** 63), 2 ** 63 - 1


def descriptor(p: Param) -> ParameterDescriptor:
    """The ParameterDescriptor of `p`: description (+ unit, + allowed values), range, read_only."""
    text = p.description + (f" ({p.unit})" if p.unit else "")
    if p.choices:
        text += f"; one of {', '.join(p.choices)}"
    d = ParameterDescriptor(name=p.name, description=text, read_only=p.read_only)
    if p.choices:
        d.additional_constraints = "one of: " + ", ".join(p.choices)
    if p.kind == "float":
        d.dynamic_typing = True                      # an int from the command line is a float too
        if p.low is not None or p.high is not None:
            d.floating_point_range = [FloatingPointRange(
                from_value=float(p.low) if p.low is not None else -_FLOAT_MAX,
                to_value=float(p.high) if p.high is not None else _FLOAT_MAX)]
    elif p.kind == "int" and (p.low is not None or p.high is not None):
        d.integer_range = [IntegerRange(from_value=int(p.low) if p.low is not None else _INT_MIN,
                                        to_value=int(p.high) if p.high is not None else _INT_MAX)]
    elif p.kind == "str_list":
        d.type = ParameterType.PARAMETER_STRING_ARRAY   # (rclpy infers the same from the default)
        d.additional_constraints = "a list of non-empty strings"
    return d


class NodeParameters:
    """The declared parameters of one node: current `values` by name, kept up to date by the
    on-set callback. Indexing (`params["rate"]`) reads a value."""

    def __init__(self, node, table: ParamTable, validate: Optional[Callable[[dict], Optional[str]]] = None,
                 on_change: Optional[Callable[[dict], None]] = None):
        self.node, self.table, self.validate, self.on_change = node, table, validate, on_change
        self.values: dict[str, Any] = {}

    def __getitem__(self, name: str):
        return self.values[name]

    def config(self, config_cls, **extra):
        """Dataclass `config_cls` filled from the current values (see ParamTable.to_config)."""
        return self.table.to_config(config_cls, self.values, **extra)

    def _on_set(self, parameters) -> SetParametersResult:
        changes = {}
        for par in parameters:
            spec = self.table.by_name.get(par.name)
            if spec is None:
                continue
            if spec.read_only:          # (rclpy refuses these before the callback; kept for safety)
                return SetParametersResult(successful=False,
                                           reason=f"parameter {par.name} is read-only: a change needs a restart")
            problem = spec.problem(par.value)
            if problem:
                return SetParametersResult(successful=False, reason=f"parameter {problem}")
            changes[par.name] = spec.converted(par.value)
        if not changes:
            return SetParametersResult(successful=True)
        if self.validate is not None:
            reason = self.validate({**self.values, **changes})
            if reason:
                return SetParametersResult(successful=False, reason=reason)
        self.values.update(changes)
        if self.on_change is not None:
            try:
                self.on_change(dict(changes))
            except ParameterError as err:
                return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)


def declare_parameters(node, table, *, validate: Optional[Callable[[dict], Optional[str]]] = None,
                       on_change: Optional[Callable[[dict], None]] = None, prefix: str = "") -> NodeParameters:
    """Declare every Param of `table` (a ParamTable or an iterable of Param) on `node`, check the
    values it starts with, and guard runtime changes (see the module doc). `validate(values)`
    returns None or the reason the combination is refused. Returns the NodeParameters.
    Raises ParameterError naming the parameter for a bad starting value."""
    from rclpy.exceptions import ParameterException

    table = table if isinstance(table, ParamTable) else ParamTable(table)
    out = NodeParameters(node, table, validate, on_change)
    for p in table:
        try:
            value = node.declare_parameter(prefix + p.name, p.ros_default, descriptor(p)).value
        except ParameterException as err:      # wrong type or outside the range, from rclpy
            raise ParameterError(f"parameter {prefix + p.name}: {err}") from None
        out.values[p.name] = p.check(value)
    if validate is not None:
        reason = validate(dict(out.values))
        if reason:
            raise ParameterError(reason)
    node.add_on_set_parameters_callback(out._on_set)
    return out

