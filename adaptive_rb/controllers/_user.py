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

Loading a preset never runs code: a ``[controllers."my_module:MyController"]`` table is refused
when the preset loads (naming the file and the table), before anything is imported, unless the
controller is registered (:func:`register`) or its module is allowed: ``--allow-import my_module``
on the command line, :func:`allow_import` or :func:`allowing_imports` from Python. A
``module:Class`` given by the caller itself (``--controller``, ``make_controller``) is the
caller's say and is imported as asked.
"""
from __future__ import annotations

import contextlib
import importlib
import inspect
import os
import sys
from typing import Any, Callable, Iterable, Iterator, Mapping

from .._validate import like_default

__all__ = ["register", "registered", "is_user", "resolve", "make_user", "user_parameters", "allow_import",
           "allowing_imports", "import_allowed", "check_preset_import", "ControllerContractError"]

_REGISTRY: dict[str, tuple[Callable, dict[str, Any], bool]] = {}
#: Modules a preset's ``[controllers."module:attr"]`` table may import (an allow-list, empty by default).
_ALLOWED: set[str] = set()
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
    if module.endswith(".py") or not all(part.isidentifier() for part in module.split(".")):
        stem = os.path.splitext(os.path.basename(module.rstrip("/")))[0].lstrip(".") or "my_module"
        raise ValueError(f"controller {name!r}: the module must be a dotted module name importable from the "
                         f"working directory or sys.path, not a path or a relative name; got {module!r} (for a "
                         f"file {stem}.py, run from its folder with {stem}:{attr})")
    if not all(part.isidentifier() for part in attr.split(".")):
        raise ValueError(f"controller {name!r}: the attribute must be a (dotted) Python name; got {attr!r}")
    if os.getcwd() not in sys.path and "" not in sys.path:
        sys.path.insert(0, os.getcwd())  # as `python -m` would: a module beside the user's files
    try:
        mod = importlib.import_module(module)
    except ImportError as exc:
        raise ValueError(f"controller {name!r}: cannot import module {module!r} ({exc}); it must be importable "
                         f"from the working directory or sys.path") from None
    except Exception as exc:  # a SyntaxError, or anything the module raises while it is imported
        raise ValueError(f"controller {name!r}: importing module {module!r} raised {_what(exc)}") from None
    try:
        obj = mod
        for part in attr.split("."):
            obj = getattr(obj, part)
    except AttributeError:
        raise ValueError(f"controller {name!r}: module {module!r} ({getattr(mod, '__file__', '?')}) has no "
                         f"attribute {attr!r}") from None
    if not callable(obj):
        raise ValueError(f"controller {name!r}: {module}.{attr} must be a controller class or a factory "
                         f"function(n_joints, dt, **gains); got {type(obj).__name__} {obj!r:.80}")
    return register(name, obj)


def _what(exc: BaseException) -> str:
    """``TypeName: message (file:line)``, one line: where in the user's code ``exc`` was raised."""
    if isinstance(exc, SyntaxError):
        return f"SyntaxError: {exc.msg} ({exc.filename}:{exc.lineno})"
    tb = exc.__traceback__
    while tb is not None and tb.tb_next is not None:
        tb = tb.tb_next
    where = f" ({tb.tb_frame.f_code.co_filename}:{tb.tb_lineno})" if tb is not None else ""
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text[:300]}{where}"


class ControllerContractError(TypeError, ValueError):
    """A user controller that cannot be built, or that breaks the controller contract.

    A TypeError (the object is not a controller) and a ValueError (so that a command reports it
    in one line as a usage error, exit code 2, as it does every bad input).
    """


def _check_gain_type(name: str, key: str, value, default) -> None:
    """A gain must have its default's kind (:func:`adaptive_rb._validate.like_default`)."""
    try:
        like_default(f"controller {name!r}: gain {key!r}", value, default)
    except ValueError as exc:
        raise ControllerContractError(str(exc)) from None


def allow_import(*modules: str) -> None:
    """Let presets name ``"module:attr"`` controllers of these modules (and of their submodules).

    Parameters
    ----------
    *modules : str
        Dotted module names, as in ``--allow-import my_controllers``.
    """
    for module in modules:
        if not isinstance(module, str) or not module or not all(
                part.isidentifier() for part in module.split(".")):
            raise ValueError(f"allow_import.module must be a dotted module name such as my_controllers "
                             f"(no path, no ':attr'); got {module!r}")
        _ALLOWED.add(module)


@contextlib.contextmanager
def allowing_imports(modules: Iterable[str]) -> Iterator[None]:
    """:func:`allow_import` within a block; the allow-list is restored after it (one command of the CLI)."""
    before = set(_ALLOWED)
    try:
        allow_import(*modules)
        yield
    finally:
        _ALLOWED.clear()
        _ALLOWED.update(before)


def import_allowed(name: str) -> bool:
    """Whether a preset may name controller ``name``: anything but an unregistered ``"module:attr"``
    whose module (or a package above it) is not allowed."""
    if name in _REGISTRY or ":" not in name:
        return True
    module = name.partition(":")[0]
    parts = module.split(".")
    return any(".".join(parts[:k]) in _ALLOWED for k in range(1, len(parts) + 1))


def check_preset_import(name: str, where: str) -> None:
    """Refuse a preset's ``"module:attr"`` controller that is neither registered nor allowed.

    Nothing is imported. ``where`` names the file and the key (``preset 'x.toml': [controllers."m:C"]``).

    Raises
    ------
    ValueError
        Naming ``where``, the module and the three ways to allow it.
    """
    if import_allowed(name):
        return
    module, _, attr = name.partition(":")
    raise ValueError(f"{where} would import module {module!r} and call {attr!r} from it; a preset never runs "
                     f"code on its own. Allow the module on the command line with --allow-import {module} "
                     f"(or from Python: adaptive_rb.controllers.allow_import({module!r}), or "
                     f"register({name!r}, factory)), or give the controller yourself with --controller {name}")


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
    for key, value in gains.items():
        _check_gain_type(name, key, value, params[key])
    extra = {"robot": robot, "plant_truth": plant_truth} if wants_model else {}
    try:
        sig = inspect.signature(factory)
        extra = {k: v for k, v in extra.items() if k in sig.parameters or any(
            p.kind is p.VAR_KEYWORD for p in sig.parameters.values())}
    except (TypeError, ValueError):
        pass
    try:
        ctrl = factory(n_joints, dt, **extra, **gains)
    except Exception as exc:  # the user's code: one line that says where, not a traceback
        raise ControllerContractError(f"controller {name!r}: building it ({getattr(factory, '__qualname__', factory)}"
                                      f"(n_joints={n_joints}, dt={dt}, ...)) raised {_what(exc)}") from None
    missing = [a for a in _CONTRACT if not hasattr(ctrl, a)]
    if missing:
        raise ControllerContractError(
            f"controller {name!r} ({type(ctrl).__name__}) lacks {', '.join(missing)} of the controller contract "
            f"(n_joints, dt, reset(), update(t, q, v, ref) -> u, diagnostics)")
    not_callable = [a for a in ("reset", "update") if not callable(getattr(ctrl, a))]
    if not_callable:
        raise ControllerContractError(f"controller {name!r} ({type(ctrl).__name__}): {', '.join(not_callable)} "
                                      f"must be a method; got {getattr(ctrl, not_callable[0])!r:.80}")
    try:
        same = int(ctrl.n_joints) == int(n_joints) and float(ctrl.dt) == float(dt)
    except (TypeError, ValueError, OverflowError):
        same = False
    if not same:
        raise ControllerContractError(f"controller {name!r} was built with n_joints = {n_joints}, dt = {dt} but "
                                      f"reports n_joints = {ctrl.n_joints!r:.40}, dt = {ctrl.dt!r:.40}")
    return ctrl
