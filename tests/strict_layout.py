"""A strict stand-in for ``bpy.types.UILayout`` that checks every call against Blender's RNA.

Blender only gives out real layouts while it draws a region, which never happens in the
bpy module in background mode, so panel tests draw into a stand-in. :class:`StrictLayout`
looks each call up in ``bpy.types.UILayout.bl_rna`` at run time (no hand-written lists):

* the function must be one of ``bl_rna.functions`` (or a Python-level method of UILayout);
* optional parameters must be keywords and each keyword must be one of its parameters,
  required ones must be given, each value must have the parameter's RNA type and an enum
  value (``icon=``, ``type=``, ...) must be one of the parameter's items;
* ``data``/``property`` pairs (``prop``, ``prop_search``, ``template_list``, ...) must name
  real RNA properties of real bpy data, ``operator=`` a registered operator, ``menu=`` /
  ``panel=`` / ``listtype_name=`` registered classes;
* assignments (``use_property_split``, ``scale_y``, ...) must be writable properties of
  ``bl_rna.properties`` with a value of their type; the properties object ``operator()``
  returns accepts only the operator's own properties.

Container functions return another :class:`StrictLayout` of the same tree; every call is
recorded as a :class:`Call` so tests can assert on what was drawn. A mistake raises
:class:`AssertionError` naming the call, the bad name or value and some valid choices.
"""

from __future__ import annotations

import difflib
import inspect
import numbers
import types
from dataclasses import dataclass, field
from typing import Any

import bpy

UILAYOUT = bpy.types.UILayout
_RNA = UILAYOUT.bl_rna
# Python-level methods of the UILayout class that are not RNA functions (e.g. introspect).
_PY_METHODS = frozenset(
    name
    for name, value in vars(UILAYOUT).items()
    if not name.startswith("_") and callable(value) and name not in _RNA.functions
)
_PY_RESULTS: dict[str, Any] = {"introspect": []}


def _choices(valid: list[str], bad: str, shown: int = 8) -> str:
    """``did you mean ...`` for close names, then the first few valid ones."""
    close = difflib.get_close_matches(bad, valid, n=3, cutoff=0.6)
    hint = f"did you mean {', '.join(repr(c) for c in close)}? " if close else ""
    more = f", ... ({len(valid)} in all)" if len(valid) > shown else ""
    return f"{hint}valid: {', '.join(valid[:shown])}{more}"


def _struct_name(value: Any) -> str:
    rna = getattr(value, "bl_rna", None)
    return rna.identifier if rna is not None else type(value).__name__


def _is_struct_of(value: Any, fixed: Any) -> bool:
    """Whether bpy ``value`` is of RNA struct ``fixed`` (``AnyType``: any struct)."""
    if fixed is None or fixed.identifier == "AnyType":
        return True
    rna = value.bl_rna
    while rna is not None:
        if rna.identifier == fixed.identifier:
            return True
        rna = rna.base
    return False


def check_value(where: str, prop: Any, value: Any) -> None:
    """Raise AssertionError unless ``value`` suits RNA property/parameter ``prop``."""
    name, kind = prop.identifier, prop.type
    length = getattr(prop, "array_length", 0)
    if length and kind in ("BOOLEAN", "INT", "FLOAT"):
        try:
            items = list(value)
        except TypeError:
            raise AssertionError(
                f"{where}: {name!r} takes a sequence of {length} ({kind}), got {value!r}"
            ) from None
        if len(items) != length:
            raise AssertionError(f"{where}: {name!r} takes {length} values, got {len(items)}")
        for item in items:
            _check_scalar(where, name, kind, prop, item)
        return
    _check_scalar(where, name, kind, prop, value)


def _check_scalar(where: str, name: str, kind: str, prop: Any, value: Any) -> None:
    bad = f"{where}: {name!r} expects {kind}"
    if kind == "STRING":
        assert isinstance(value, str), f"{bad} (a str), got {value!r}"
    elif kind == "BOOLEAN":
        numpy_bool = getattr(getattr(value, "dtype", None), "kind", "") == "b"
        ok = isinstance(value, bool) or numpy_bool
        ok = ok or (isinstance(value, numbers.Integral) and value in (0, 1))
        assert ok, f"{bad} (True/False or 0/1), got {value!r}"
    elif kind == "INT":
        assert isinstance(value, numbers.Integral), f"{bad} (an int), got {value!r}"
    elif kind == "FLOAT":
        assert isinstance(value, numbers.Real), f"{bad} (a number), got {value!r}"
    elif kind == "ENUM":
        _check_enum(where, prop, value)
    elif kind == "POINTER":
        if value is None:
            assert not prop.is_never_none, f"{bad}: None is not allowed"
            return
        assert isinstance(
            value, bpy.types.bpy_struct
        ), f"{bad} (bpy data), got {type(value).__name__} {value!r}"
        fixed = getattr(prop, "fixed_type", None)
        assert _is_struct_of(
            value, fixed
        ), f"{bad} of type {fixed.identifier}, got {_struct_name(value)}"


def _check_enum(where: str, prop: Any, value: Any) -> None:
    items = prop.enum_items.keys()
    values = set(value) if prop.is_enum_flag and isinstance(value, set | frozenset) else {value}
    for item in values:
        assert isinstance(item, str), f"{where}: {prop.identifier!r} expects a str, got {item!r}"
        if items:  # dynamic enums (an items callback) list none here
            assert (
                item in items
            ), f"{where}: {item!r} is not an item of {prop.identifier!r}; {_choices(items, item)}"


def _data_property(where: str, data: Any, name: str, kinds: tuple[str, ...] = ()) -> Any:
    """The RNA property ``name`` of bpy struct ``data`` (``'["key"]'``: an ID property)."""
    assert isinstance(
        data, bpy.types.bpy_struct
    ), f"{where}: data must be bpy data, got {type(data).__name__}"
    if name.startswith('["') and name.endswith('"]'):
        keys = list(data.keys()) if hasattr(data, "keys") else []
        assert name[2:-2] in keys, f"{where}: {_struct_name(data)} has no ID property {name}"
        return None
    props = data.bl_rna.properties
    assert (
        name in props
    ), f"{where}: {_struct_name(data)} has no property {name!r}; {_choices(props.keys(), name)}"
    prop = props[name]
    assert (
        not kinds or prop.type in kinds
    ), f"{where}: {_struct_name(data)}.{name} is {prop.type}, expected {' or '.join(kinds)}"
    return prop


def operator_rna(where: str, idname: str) -> Any:
    """The RNA struct of operator ``idname`` ("fpc.cancel_job"); AssertionError if unknown."""
    module, dot, name = idname.partition(".")
    assert dot and module and name, f"{where}: {idname!r} is not an operator idname (mod.name)"
    try:
        return getattr(getattr(bpy.ops, module), name).get_rna_type()
    except (AttributeError, KeyError):
        known = [op for op in dir(getattr(bpy.ops, module, None) or bpy.ops) if op[0] != "_"]
        raise AssertionError(
            f"{where}: no operator {idname!r} is registered; {_choices(known, name)}"
        ) from None


def _registered_class(where: str, idname: str, base: type) -> None:
    cls = getattr(bpy.types, idname, None)
    ok = isinstance(cls, type) and issubclass(cls, base)
    assert ok, f"{where}: no {base.__name__} {idname!r} is registered"


class OperatorProps:
    """Stands in for the OperatorProperties ``UILayout.operator()`` returns."""

    def __init__(self, idname: str, rna: Any):
        object.__setattr__(self, "idname", idname)
        object.__setattr__(self, "_rna", rna)
        object.__setattr__(self, "values", {})

    def _prop(self, name: str) -> Any:
        props = self._rna.properties
        valid = [k for k in props.keys() if k != "rna_type"]
        assert (
            name in valid
        ), f"operator {self.idname!r} has no property {name!r}; {_choices(valid, name)}"
        return props[name]

    def __setattr__(self, name: str, value: Any) -> None:
        prop = self._prop(name)
        where = f"{self.idname}.{name} = {value!r}"
        assert not prop.is_readonly, f"{where}: the property is read-only"
        assert prop.type != "COLLECTION", f"{where}: a collection cannot be assigned"
        check_value(where, prop, value)
        self.values[name] = value

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        if name in self.values:
            return self.values[name]
        prop = self._prop(name)
        if getattr(prop, "array_length", 0):
            return tuple(prop.default_array)
        return getattr(prop, "default", None)

    def __repr__(self) -> str:
        return f"OperatorProps({self.idname!r}, {self.values})"


@dataclass
class Call:
    """One recorded UILayout call: ``params`` maps parameter names to the given values."""

    name: str
    args: tuple
    kwargs: dict
    params: dict
    layout: StrictLayout
    result: Any = None

    def get(self, param: str, default: Any = None) -> Any:
        """The value given for ``param``, else ``default``."""
        return self.params.get(param, default)

    def __repr__(self) -> str:
        given = ", ".join(f"{k}={v!r}" for k, v in self.params.items())
        return f"{self.name}({given})"


@dataclass
class _Tree:
    calls: list[Call] = field(default_factory=list)


class StrictLayout:
    """A UILayout stand-in that checks every call and assignment against UILayout's RNA."""

    def __init__(self, _tree: _Tree | None = None):
        object.__setattr__(self, "_tree", _tree or _Tree())
        object.__setattr__(self, "_values", {})

    # Recorded calls -------------------------------------------------------------------

    @property
    def calls(self) -> list[Call]:
        """Every call made on this layout's tree (the root and all its sub-layouts)."""
        return self._tree.calls

    def find(self, name: str) -> list[Call]:
        """The recorded calls of UILayout function ``name``."""
        return [c for c in self.calls if c.name == name]

    def drew(self, name: str, **params: Any) -> bool:
        """Whether some call of ``name`` was given (at least) these parameter values."""
        return any(all(c.params.get(k) == v for k, v in params.items()) for c in self.find(name))

    def labels(self) -> list[str]:
        """The ``text`` of every ``label()``."""
        return [c.get("text", "") for c in self.find("label")]

    def operators(self) -> list[str]:
        """The idnames of every ``operator()``."""
        return [c.get("operator") for c in self.find("operator")]

    def props(self) -> list[str]:
        """The property names of every ``prop()``."""
        return [c.get("property") for c in self.find("prop")]

    # UILayout ---------------------------------------------------------------------------

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        if name in _RNA.functions:
            return lambda *args, **kwargs: self._call(name, args, kwargs)
        if name in _PY_METHODS:
            return lambda *args, **kwargs: self._record_py(name, args, kwargs)
        if name in _RNA.properties:
            if name in self._values:
                return self._values[name]
            return _RNA if name == "rna_type" else _RNA.properties[name].default
        valid = sorted([*_RNA.functions.keys(), *_PY_METHODS, *_RNA.properties.keys()])
        raise AssertionError(f"UILayout has no attribute {name!r}; {_choices(valid, name)}")

    def __setattr__(self, name: str, value: Any) -> None:
        props = _RNA.properties
        where = f"UILayout.{name} = {value!r}"
        valid = [k for k in props.keys() if not props[k].is_readonly]
        assert name in props, f"{where}: UILayout has no property {name!r}; {_choices(valid, name)}"
        assert not props[name].is_readonly, f"{where}: the property is read-only"
        check_value(where, props[name], value)
        self._values[name] = value

    def __repr__(self) -> str:
        return f"StrictLayout({len(self.calls)} calls)"

    def _record_py(self, name: str, args: tuple, kwargs: dict) -> Any:
        result = _PY_RESULTS.get(name)
        self.calls.append(Call(name, args, kwargs, dict(kwargs), self, result))
        return result

    def _call(self, name: str, args: tuple, kwargs: dict) -> Any:
        func = _RNA.functions[name]
        inputs = [p for p in func.parameters if not p.is_output]
        names = [p.identifier for p in inputs]
        sig = f"UILayout.{name}()"
        required = [p for p in inputs if p.is_required]
        assert len(args) <= len(required), (
            f"{sig}: {len(args)} positional argument(s) but only the required "
            f"({', '.join(p.identifier for p in required) or 'none'}) may be positional; "
            "optional parameters must be keywords"
        )
        params = {p.identifier: value for p, value in zip(required, args, strict=False)}
        for key, value in kwargs.items():
            assert key in names, f"{sig}: unknown keyword {key!r}; {_choices(names, key)}"
            assert key not in params, f"{sig}: {key!r} given twice"
            params[key] = value
        for p in required:
            assert p.identifier in params, (
                f"{sig}: required parameter {p.identifier!r} not given "
                f"(parameters: {', '.join(names)})"
            )
        shown = ", ".join(f"{k}={v!r}" for k, v in params.items())
        where = f"UILayout.{name}({shown})"
        for p in inputs:
            if p.identifier in params:
                check_value(where, p, params[p.identifier])
        self._check_meaning(where, func, params)
        outputs = [self._output(p, params) for p in func.parameters if p.is_output]
        result = None if not outputs else outputs[0] if len(outputs) == 1 else tuple(outputs)
        self.calls.append(Call(name, args, kwargs, params, self, result))
        return result

    def _check_meaning(self, where: str, func: Any, params: dict) -> None:
        """The checks the RNA types alone do not make: names of data, operators, classes."""

        def get(name: str) -> Any:  # a given string parameter (not an enum of that name)
            param = func.parameters.get(name)
            return params.get(name) if param is not None and param.type == "STRING" else None

        if get("operator") is not None:
            rna = operator_rna(where, get("operator"))
            if get("property") is not None and "data" not in params:  # operator_enum
                props = rna.properties
                assert get("property") in props, (
                    f"{where}: operator {get('operator')!r} has no property "
                    f"{get('property')!r}; {_choices(props.keys(), get('property'))}"
                )
        data = params.get("data")
        if "data" in params and get("property") is not None:
            prop = _data_property(where, data, get("property"))
            if get("value") is not None and prop is not None and prop.type == "ENUM":
                _check_enum(where, prop, get("value"))  # prop_enum
        if "search_data" in params:
            search = params["search_data"]
            _data_property(where, search, get("search_property"), ("COLLECTION",))
            if "data" in params:
                _data_property(where, data, get("property"), ("POINTER", "STRING"))
        if "dataptr" in params:  # template_list
            _data_property(where, params["dataptr"], get("propname"), ("COLLECTION",))
            active = params["active_dataptr"]
            _data_property(where, active, get("active_propname"), ("INT",))
            _registered_class(where, get("listtype_name"), bpy.types.UIList)
        if get("menu") is not None:
            _registered_class(where, get("menu"), bpy.types.Menu)
        if get("panel") is not None:
            _registered_class(where, get("panel"), bpy.types.Panel)

    def _output(self, param: Any, params: dict) -> Any:
        fixed = getattr(param, "fixed_type", None)
        if param.type == "POINTER" and fixed is not None:
            if fixed.identifier == "UILayout":
                return StrictLayout(self._tree)
            if fixed.identifier == "OperatorProperties":
                idname = params["operator"]
                return OperatorProps(idname, operator_rna(idname, idname))
        return {"INT": 0, "FLOAT": 0.0, "STRING": "", "BOOLEAN": False}.get(param.type)


class _PanelStandIn:
    """``self`` for a panel's draw(): ``layout`` plus the panel class's attributes."""

    def __init__(self, cls: type, layout: StrictLayout):
        self._cls, self.layout = cls, layout

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._cls, name)
        plain = isinstance(inspect.getattr_static(self._cls, name), types.FunctionType)
        return attr.__get__(self) if plain else attr  # a method: bind to this stand-in


def draw_panel(cls: type, context: Any, layout: StrictLayout | None = None) -> StrictLayout:
    """Run panel class ``cls``'s draw_header() (if any) and draw() into a StrictLayout."""
    layout = layout if layout is not None else StrictLayout()
    panel = _PanelStandIn(cls, layout)
    if "draw_header" in {k for c in cls.__mro__ for k in vars(c)}:
        cls.draw_header(panel, context)
    cls.draw(panel, context)
    return layout


def draw_list_items(
    cls: type, context: Any, data: Any, propname: str, active_propname: str
) -> StrictLayout:
    """Run UIList class ``cls``'s draw_item() for each item, as ``template_list`` would."""
    layout = StrictLayout()
    items = getattr(data, propname)
    for index, item in enumerate(items):
        cls.draw_item(
            _PanelStandIn(cls, layout), context, layout, data, item, 0, data, active_propname, index
        )
    return layout
