"""Path-tracking controllers and the registry that names them.

``resolve_controller(name, params)`` returns a ready controller instance.
``name`` is a registry name (``REGISTRY``) or ``"module:Class"`` naming a
user's own controller class on the import path. Modules are imported only
when their controller is asked for, so a broken or missing module never
stops the others from loading.

A controller class takes one optional argument, its parameters, and exposes
the parameter dataclass as ``Class.Params`` (a ``concic.controllers.base.Params``
subclass, or any dataclass). A class without ``Params`` is built with no
arguments and accepts no parameters. Every refusal is a one-line
``concic.core.errors.InputError`` naming the controller and the field.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Mapping
from typing import Any

from concic.core.errors import InputError

REGISTRY: dict[str, str] = {
    "proportional": "concic.controllers.proportional:ProportionalController",
    "nonlinear": "concic.controllers.nonlinear:NonlinearController",
    "pure_pursuit": "concic.controllers.pure_pursuit:PurePursuitController",
    "stanley": "concic.controllers.stanley:StanleyController",
    "diffdrive": "concic.controllers.diffdrive:DiffDriveController",
    "speed_regulated": "concic.controllers.speed:SpeedRegulatedController",
    "lqr_slow": "concic.controllers.lqr_slow:SlowLqrController",
    "lqr": "concic.controllers.lqr:LqrController",
    "lqr_lag": "concic.controllers.lqr:LagAwareLqrController",
    "lqr_double": "concic.controllers.lqr_double:DoubleSteerLqrController",
    "preview": "concic.controllers.preview:PreviewController",
}
"""Registry name -> ``module:Class``."""

STEERING_CONTROLLERS = (
    "proportional",
    "nonlinear",
    "pure_pursuit",
    "stanley",
    "lqr_slow",
    "lqr",
    "lqr_lag",
    "lqr_double",
    "preview",
)
"""Names whose controllers return a ``SteerCommand`` (the others: diffdrive, wrappers)."""


def _source(name: str) -> str:
    return f"controller {name!r}"


def controller_class(name: str) -> type:
    """The class behind a registry name or ``module:Class``; InputError when none."""
    if not isinstance(name, str) or not name.strip():
        raise InputError("controller", "name", f"must be a non-empty string, got {name!r}")
    target = REGISTRY.get(name)
    if target is None:
        if ":" not in name:
            raise InputError(
                _source(name),
                "name",
                f"unknown controller; allowed: {', '.join(sorted(REGISTRY))} or module:Class",
            )
        target = name
    module_name, _, class_name = target.partition(":")
    if not module_name or not class_name or ":" in class_name:
        raise InputError(_source(name), "name", "must be module:Class, e.g. my_pkg.ctrl:MyCtrl")
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        # only a missing *named* module is the user's fault; a missing dependency says which
        raise InputError(
            _source(name), "name", f"cannot import module {module_name!r} ({err})"
        ) from None
    try:
        cls = getattr(module, class_name)
    except AttributeError:
        raise InputError(
            _source(name), "name", f"module {module_name!r} has no class {class_name!r}"
        ) from None
    if not isinstance(cls, type):
        raise InputError(_source(name), "name", f"{target} is not a class")
    return cls


def _build_params(cls: type, name: str, params: Mapping[str, Any]) -> Any:
    source = _source(name)
    params_cls = getattr(cls, "Params", None)
    if params_cls is None:
        if params:
            first = sorted(params)[0]
            raise InputError(source, f"params.{first}", "this controller takes no parameters")
        return None
    if hasattr(params_cls, "from_mapping"):
        try:
            return params_cls.from_mapping(dict(params), source)
        except InputError as err:
            raise InputError(source, f"params.{err.field}", err.message) from None
    if dataclasses.is_dataclass(params_cls):
        allowed = [f.name for f in dataclasses.fields(params_cls)]
        unknown = sorted(set(params) - set(allowed))
        if unknown:
            raise InputError(
                source, f"params.{unknown[0]}", f"unknown parameter; allowed: {', '.join(allowed)}"
            )
        try:
            return params_cls(**params)
        except InputError as err:
            raise InputError(source, f"params.{err.field}", err.message) from None
        except (TypeError, ValueError) as err:
            raise InputError(source, "params", str(err).splitlines()[0]) from None
    raise InputError(source, "Params", "Params must be a dataclass")


def resolve_controller(name: str, params: Mapping[str, Any] | None = None) -> Any:
    """A controller instance from a registry name or ``module:Class`` and its parameter table."""
    params = dict(params or {})
    cls = controller_class(name)
    built = _build_params(cls, name, params)
    try:
        controller = cls() if built is None else cls(built)
    except InputError as err:
        raise InputError(_source(name), err.field, err.message) from None
    except Exception as err:  # a user's constructor failing is reported, not a traceback
        first = str(err).splitlines()[0] if str(err) else ""
        raise InputError(_source(name), "name", f"{type(err).__name__}: {first}") from None
    for method in ("reset", "__call__"):
        if not callable(getattr(controller, method, None)):
            raise InputError(
                _source(name), "name", f"is not a controller: it has no {method}(...) method"
            )
    return controller


__all__ = ["REGISTRY", "STEERING_CONTROLLERS", "controller_class", "resolve_controller"]
