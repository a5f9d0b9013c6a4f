"""Node parameters described once, next to their defaults: specs, validation, params-file checks.

A `Param` is one ROS 2 parameter: name, default, description, unit, inclusive range, choices, and
whether a change at run time is allowed (`runtime=True`; everything else is read-only: limits,
topics, model/key files, rates, anything a node builds its state from). Each node lists its
parameters in ONE `ParamTable`. A default is written exactly once: literally in the table when
the node owns it, or read from the core (`Param.of(Config, "field", ...)`: a config dataclass's
field or a callable's keyword argument), so the table never restates a core default:

    PARAMS = ParamTable([
        Param.of(AdapterConfig, "iterations_per_cycle", description="PI^BB iterations per heel strike",
                 low=1, high=1000),
        Param("model_file", "", "ProMP model file (required)"),
    ])

Types follow the default: bool, int, float (an int value is accepted and converted), str, or a
non-empty list/tuple of str ('str_list', a ROS string array: every entry a non-empty string; the
default is kept as a tuple, values are lists; an empty default is refused because ROS could not
tell its type). A default of None takes `none_value=` (the ROS value that means None, e.g.
body_weight 0.0 = calibrate); `to_config` maps it back. ROS-free: `ros_parameters.declare_parameters`
declares the table on a node.
"""
from __future__ import annotations

import dataclasses
import inspect
import math
from typing import Any, Callable, Iterable, Mapping, Optional

_NO_NONE = object()


class ParameterError(ValueError):
    """A parameter value that is refused; the message names the parameter and the reason."""


@dataclasses.dataclass(frozen=True)
class Param:
    """One parameter. `low`/`high` inclusive (numbers only); `choices` for strings; `runtime` False
    = read-only (declared read_only, every set refused); `field` = the config dataclass field it
    fills (default: the name); `none_value` = the ROS value standing for None in the config."""

    name: str
    default: Any
    description: str
    unit: str = ""
    low: Any = None
    high: Any = None
    choices: tuple = ()
    runtime: bool = False
    field: Optional[str] = None
    none_value: Any = _NO_NONE

    def __post_init__(self):
        if isinstance(self.default, (list, tuple)):
            if not self.default or not all(isinstance(v, str) for v in self.default):
                raise TypeError(f"parameter {self.name}: unsupported default {self.default!r} (a list "
                                "default is a non-empty list of strings: ROS cannot type an empty one)")
            object.__setattr__(self, "default", tuple(self.default))     # frozen: no shared mutable default
        elif isinstance(self.default, dict) or self.default is None:
            raise TypeError(f"parameter {self.name}: unsupported default {self.default!r} "
                            "(bool, int, float, str or a list of str; a None default needs none_value=)")
        if self.kind in ("str", "str_list") and (self.low is not None or self.high is not None):
            raise TypeError(f"parameter {self.name}: a range needs a number")
        if self.choices and self.kind != "str":
            raise TypeError(f"parameter {self.name}: choices need a string parameter")
        if self.low is not None and self.high is not None and self.low > self.high:
            raise ValueError(f"parameter {self.name}: range [{self.low}, {self.high}] is empty")
        problem = self.problem(self.default)
        if problem:
            raise ValueError(f"default of {problem}")

    # ---------------------------------------------------------------- construction
    @classmethod
    def of(cls, owner, attr: str, *, description: str, name: Optional[str] = None,
           none_value: Any = _NO_NONE, **spec) -> "Param":
        """The parameter `name` (default `attr`) whose default is `owner.attr`'s: `owner` is a
        dataclass (field `attr`) or a callable (keyword argument `attr` of its signature, e.g. a
        core class's __init__). `spec`: unit, low, high, choices, runtime. Raises TypeError when
        `attr` has no default there, or it is None without `none_value`."""
        if dataclasses.is_dataclass(owner):
            fields = {f.name: f for f in dataclasses.fields(owner)}
            if attr not in fields:
                raise TypeError(f"{owner.__name__} has no field {attr!r}")
            f = fields[attr]
            if f.default is not dataclasses.MISSING:
                default = f.default
            elif f.default_factory is not dataclasses.MISSING:
                default = f.default_factory()
            else:
                raise TypeError(f"{owner.__name__}.{attr} has no default")
        else:
            sig = inspect.signature(owner)
            if attr not in sig.parameters or sig.parameters[attr].default is inspect.Parameter.empty:
                raise TypeError(f"{getattr(owner, '__name__', owner)} has no keyword argument {attr!r} with a default")
            default = sig.parameters[attr].default
        if default is None:
            if none_value is _NO_NONE:
                raise TypeError(f"{attr}: a None default needs none_value= (the ROS value meaning None)")
            default = none_value
        return cls(name or attr, default, description, field=attr, none_value=none_value, **spec)

    # ---------------------------------------------------------------- typing and checks
    @property
    def kind(self) -> str:
        """'bool', 'int', 'float', 'str' or 'str_list' (from the default's type)."""
        for t, k in ((bool, "bool"), (int, "int"), (float, "float"), (str, "str"), (tuple, "str_list")):
            if isinstance(self.default, t):
                return k
        raise TypeError(f"parameter {self.name}: unsupported type {type(self.default).__name__}")

    def problem(self, value) -> Optional[str]:
        """None when `value` is acceptable, else '<name>: <reason>' (type, finiteness, range, choice;
        for a str_list: a list or tuple whose entries are all non-empty strings)."""
        k = self.kind
        if k == "str_list":
            if not isinstance(value, (list, tuple)) or not all(isinstance(v, str) for v in value):
                return f"{self.name}: expected a list of strings, got {type(value).__name__} {value!r}"
            empty = [i for i, v in enumerate(value) if not v]
            if empty:
                return f"{self.name}: entry {empty[0]} is an empty string"
            return None
        if k == "bool":
            ok = isinstance(value, bool)
        elif k == "int":
            ok = isinstance(value, int) and not isinstance(value, bool)
        elif k == "float":
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        else:
            ok = isinstance(value, str)
        if not ok:
            return f"{self.name}: expected {'a number' if k == 'float' else 'an integer' if k == 'int' else 'a ' + k}" \
                   f", got {type(value).__name__} {value!r}"
        if k == "float" and not math.isfinite(value):
            return f"{self.name}: must be finite, got {value!r}"
        unit = f" {self.unit}" if self.unit else ""
        if self.low is not None and value < self.low:
            return f"{self.name}: {value!r}{unit} is below the allowed range [{self.low}, {self.high}]{unit}"
        if self.high is not None and value > self.high:
            return f"{self.name}: {value!r}{unit} is above the allowed range [{self.low}, {self.high}]{unit}"
        if self.choices and value not in self.choices:
            return f"{self.name}: {value!r} is not one of {', '.join(map(repr, self.choices))}"
        return None

    def check(self, value):
        """`value` converted to the parameter's type (int -> float for a float, a list for a
        str_list); raises ParameterError naming the parameter otherwise."""
        problem = self.problem(value)
        if problem:
            raise ParameterError(f"parameter {problem}")
        return self.converted(value)

    def converted(self, value):
        """An accepted `value` as the node gets it: a float for a float, a list for a str_list."""
        if self.kind == "float":
            return float(value)
        if self.kind == "str_list":
            return list(value)
        return value

    @property
    def ros_default(self):
        """The default as declared on a ROS node (a str_list as a list, as ROS hands values back)."""
        return list(self.default) if self.kind == "str_list" else self.default

    def shown_default(self) -> str:
        """The default as docs and `--help` show it (a str_list as a list)."""
        return repr(self.ros_default)

    def to_config(self, value):
        """The config dataclass's value of ROS value `value` (none_value -> None)."""
        if self.none_value is not _NO_NONE and value == self.none_value:
            return None
        return value

    @property
    def read_only(self) -> bool:
        return not self.runtime

    def summary(self) -> str:
        """One line for docs and `--help`: name (default unit, range): description."""
        rng = f", [{self.low}, {self.high}]" if self.low is not None or self.high is not None else ""
        ch = f", one of {'|'.join(self.choices)}" if self.choices else ""
        unit = f" {self.unit}" if self.unit else ""
        rw = "" if self.read_only else ", settable at run time"
        return f"{self.name} ({self.shown_default()}{unit}{rng}{ch}{rw}): {self.description}"


class ParamTable:
    """The parameters of one node, by name (each declared once; duplicates refused)."""

    def __init__(self, params: Iterable[Param]):
        self.by_name: dict[str, Param] = {}
        for p in params:
            if p.name in self.by_name:
                raise ValueError(f"parameter {p.name} listed twice")
            self.by_name[p.name] = p

    def __iter__(self):
        return iter(self.by_name.values())

    def __contains__(self, name: str) -> bool:
        return name in self.by_name

    def __getitem__(self, name: str) -> Param:
        return self.by_name[name]

    def check_values(self, values: Mapping[str, Any], *, where: str = "") -> list[str]:
        """Every problem of `values` (e.g. a node's section of a params file) against the table:
        unknown names, wrong types, out-of-range values. Empty list = all good."""
        out = []
        for name, value in values.items():
            if name not in self.by_name:
                out.append(f"{where}{name}: not a parameter of this node")
                continue
            problem = self.by_name[name].problem(value)
            if problem:
                out.append(where + problem)
        return out

    def to_config(self, config_cls, values: Mapping[str, Any], **extra):
        """An instance of dataclass `config_cls` from the values of the table's params whose
        `field` (or name) is a field of it, plus `extra` keyword arguments."""
        names = {f.name for f in dataclasses.fields(config_cls) if f.init}
        kwargs = {}
        for n, p in self.by_name.items():
            fld = p.field or n
            if fld in names and n in values:
                kwargs[fld] = p.to_config(values[n])
        kwargs.update(extra)
        return config_cls(**kwargs)


def flatten(mapping: Mapping, prefix: str = "") -> dict:
    """A params-file section as flat dotted names ({'torque': {'reuse': 12}} -> {'torque.reuse': 12})."""
    out = {}
    for k, v in mapping.items():
        if isinstance(v, Mapping):
            out.update(flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


Validator = Callable[[dict], Optional[str]]


def markdown_table(params: Iterable[Param]) -> str:
    """The parameters as a markdown table: name, default, unit, range or choices, settable at run
    time, description (what docs/parameters.md shows for each node)."""
    lines = ["| parameter | default | unit | range | run time | description |", "|---|---|---|---|---|---|"]
    for p in params:
        if p.choices:
            rng = " \\| ".join(p.choices)
        elif p.low is not None or p.high is not None:
            rng = f"[{'' if p.low is None else p.low}, {'' if p.high is None else p.high}]"
        else:
            rng = ""
        default = f"`{p.shown_default()}`" if p.default != "" else "`''`"
        text = p.description.replace("|", "\\|")
        lines.append(f"| `{p.name}` | {default} | {p.unit} | {rng} | {'yes' if p.runtime else ''} | {text} |")
    return "\n".join(lines)
