"""Your own controllers beside the built-in ones: ``register(name, factory)`` and ``"module:Class"`` names.

A factory is any callable ``factory(n_joints, dt, **gains) -> controller`` (a controller class
is one); it may also accept ``robot=`` and ``plant_truth=`` (the true model and plant, for a
model-based design). What it returns must satisfy the controller contract
(:func:`adaptive_rb.controllers.check_controller`): attributes ``n_joints`` and ``dt``, methods
``reset()`` and ``update(t, q, v, ref) -> u`` and a ``diagnostics`` mapping. To run in the
batched simulator (``montecarlo``, ``tune``), ``update`` must also take arrays of shape (B, n).

The gains a preset's ``[controllers.NAME]`` table (or ``--set controllers.NAME.KEY=...``) may
set are the factory's keyword parameters with defaults, read from its signature, unless
``parameters=`` is given.

``"my_module:MyController"`` (a module importable from the working directory or sys.path, then
an attribute of it) is registered under that very name the first time it is used, in every
process that uses it, so Dask workers resolve it too.
"""
from __future__ import annotations

import importlib
import inspect
import os
import sys
from typing import Any, Callable, Mapping

__all__ = ["register", "registered", "is_user", "resolve", "make_user", "user_parameters"]

_REGISTRY: dict[str, tuple[Callable, dict[str, Any], bool]] = {}
_RESERVED = ("n_joints", "dt", "robot", "plant_truth", "reference", "sensor")
_CONTRACT = ("n_joints", "dt", "reset", "update", "diagnostics")


def register(name: str, factory: Callable, *, parameters: Mapping[str, Any] | None = None,
             replace: bool = False) -> str:
    """Register ``factory`` under ``name`` for ``make_controller``, presets and the CLI.

    Parameters
    ----------
    name : str
        A new name (a built-in one is refused); ``"module:attr"`` names are what :func:`resolve` uses.
    factory : callable
        ``factory(n_joints, dt, **gains)``; may accept ``robot=`` and ``plant_truth=``.
    parameters : mapping, optional
        Gain key → default. Default: the keyword parameters with defaults of ``factory``'s signature.
    replace : bool
        Allow replacing an earlier registration of ``name``.

    Returns
    -------
    str
        ``name``.
    """
    if not isinstance(name, str) or not name or any(c.isspace() for c in name) or "," in name:
        raise ValueError(f"register.name must be a non-empty string without spaces or commas; got {name!r}")
    if name in _REGISTRY and not replace:
        raise ValueError(f"controller {name!r} is already registered; pass replace=True to replace it")
    if not callable(factory):
        raise TypeError(f"register.factory must be callable (a class or a function); got {factory!r}")
    try:
        sig = inspect.signature(factory)
    except (TypeError, ValueError):
        sig = None
    accepts = set() if sig is None else {p.name for p in sig.parameters.values()}
    if parameters is None:
        parameters = {} if sig is None else {
            p.name: p.default for p in sig.parameters.values()
            if p.default is not inspect.Parameter.empty and p.name not in _RESERVED
            and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}
    wants_model = sig is not None and ("robot" in accepts or "plant_truth" in accepts or any(
        p.kind is p.VAR_KEYWORD for p in sig.parameters.values()))
    _REGISTRY[name] = (factory, dict(parameters), wants_model)
    return name


def registered() -> tuple[str, ...]:
    """The names registered so far, in order."""
    return tuple(_REGISTRY)


def is_user(name: str) -> bool:
    """Whether ``name`` is (or, as ``"module:attr"``, can be) a user controller."""
    return name in _REGISTRY or (isinstance(name, str) and ":" in name)


def resolve(name: str) -> str:
    """Register ``"module:attr"`` on first use (importing the module); return ``name``.

    Raises
    ------
    ValueError
        The module cannot be imported or has no such attribute (naming both).
    """
    if name in _REGISTRY or ":" not in name:
        return name
    module, _, attr = name.partition(":")
    if not module or not attr:
        raise ValueError(f"controller {name!r}: expected 'module:Class' (e.g. my_controllers:MyController)")
    if os.getcwd() not in sys.path and "" not in sys.path:
        sys.path.insert(0, os.getcwd())  # as `python -m` would: a module beside the user's files
    try:
        mod = importlib.import_module(module)
    except ImportError as exc:
        raise ValueError(f"controller {name!r}: cannot import module {module!r} ({exc}); it must be importable "
                         f"from the working directory or sys.path") from None
    try:
        obj = mod
        for part in attr.split("."):
            obj = getattr(obj, part)
    except AttributeError:
        raise ValueError(f"controller {name!r}: module {module!r} ({getattr(mod, '__file__', '?')}) has no "
                         f"attribute {attr!r}") from None
    return register(name, obj)


def user_parameters(name: str) -> dict[str, Any]:
    """Gain key → default of a user controller."""
    return dict(_REGISTRY[resolve(name)][1])


def make_user(name: str, n_joints: int, dt: float, robot=None, plant_truth=None, **gains: Any):
    """Build a user controller and check the contract's attributes (naming what is missing)."""
    factory, params, wants_model = _REGISTRY[resolve(name)]
    unknown = [k for k in gains if k not in params]
    if unknown:
        raise ValueError(f"controller {name!r} has no gain {unknown[0]!r}; its gains (keyword parameters of "
                         f"{getattr(factory, '__qualname__', factory)!r}): {', '.join(params) or 'none'}")
    extra = {"robot": robot, "plant_truth": plant_truth} if wants_model else {}
    try:
        sig = inspect.signature(factory)
        extra = {k: v for k, v in extra.items() if k in sig.parameters or any(
            p.kind is p.VAR_KEYWORD for p in sig.parameters.values())}
    except (TypeError, ValueError):
        pass
    ctrl = factory(n_joints, dt, **extra, **gains)
    missing = [a for a in _CONTRACT if not hasattr(ctrl, a)]
    if missing:
        raise TypeError(f"controller {name!r} ({type(ctrl).__name__}) lacks {', '.join(missing)} of the controller "
                        f"contract (n_joints, dt, reset(), update(t, q, v, ref) -> u, diagnostics)")
    if int(getattr(ctrl, "n_joints")) != int(n_joints) or float(getattr(ctrl, "dt")) != float(dt):
        raise ValueError(f"controller {name!r} was built with n_joints = {n_joints}, dt = {dt} but reports "
                         f"n_joints = {ctrl.n_joints}, dt = {ctrl.dt}")
    return ctrl
