"""The gains of a preset's ``[controllers.NAME]`` tables: the term tables the term classes declare
(:func:`term_tables`, :func:`term_keys`), their flattening at load and nesting for writing
(:func:`nest_gains`), and ``extends`` (a table built on another, key by key).

:mod:`adaptive_rb.presets` re-exports the public names; :meth:`adaptive_rb.presets.Preset.gains` is the
entry point.
"""
from __future__ import annotations

from typing import Any

from ._validate import unknown_name
from .terms import TABLES

__all__ = ["term_tables", "term_keys", "nest_gains", "GAINS_FROM"]


# ------------------------------------------------------------------ term tables
def term_tables() -> tuple[str, ...]:
    """The term tables a ``[controllers.NAME]`` table may hold: the ``TABLE`` each term class declares.

    :data:`adaptive_rb.terms.TABLES`: ``bound``, ``deadzone``, ``finite_time``, ``friction``, ``funnel``.
    A controller's SI gain key that starts with a table's name and ``_`` may be written in that table with
    the prefix dropped (``funnel_final`` is ``final`` of ``[controllers.NAME.funnel]``; :func:`term_keys`),
    so a term with a single gain has its table too. Keys that start with no table's name (``slope``,
    ``sign``, ``stribeck_velocity``) and the dimensionless knobs (``funnel_gain_ratio``, not an SI gain)
    stay in ``[controllers.NAME]``.

    Returns
    -------
    tuple of str
        Sorted table names.
    """
    return TABLES


def term_keys(controller: str) -> dict[str, dict[str, str]]:
    """The term tables of ``controller``: term -> {key in the term table: the flat gain key}.

    ``term_keys("robust_adaptive")["funnel"]["final"] == "funnel_final"``. Only the SI gain
    keys of the controller (:func:`adaptive_rb.controllers.controller_defaults`) are mapped;
    a term with none of them is absent.
    """
    from .controllers import controller_defaults

    out: dict[str, dict[str, str]] = {}
    for key in controller_defaults(controller):
        for term in term_tables():
            if key.startswith(term + "_"):
                out.setdefault(term, {})[key[len(term) + 1:]] = key
    return out


def nest_gains(table: dict, controller: str | None = None) -> dict:
    """A flat ``[controllers.NAME]`` table with every gain of a term moved into its term table.

    The inverse of the mapping at load: ``{"slope": 10, "funnel_final": 1e-3}`` ->
    ``{"slope": 10, "funnel": {"final": 1e-3}}``. Only the keys of :func:`term_keys` move (of
    ``controller``; without it, or for a controller that cannot be resolved, of any built-in
    controller): knobs such as ``funnel_gain_ratio`` stay. Keys already in term tables stay there.
    """
    from .controllers import CONTROLLER_NAMES

    names = CONTROLLER_NAMES
    if controller is not None:
        try:
            term_keys(controller)
            names = (controller,)
        except (ValueError, ImportError, AttributeError):
            pass
    place = {flat: (term, key) for name in names for term, keys in term_keys(name).items()
             for key, flat in keys.items()}
    out: dict[str, Any] = {}
    nested: dict[str, dict] = {}
    for key, value in table.items():
        if isinstance(value, dict):
            nested.setdefault(key, {}).update(value)
        elif key in place:
            nested.setdefault(place[key][0], {})[place[key][1]] = value
        else:
            out[key] = value
    return {**out, **nested}


def _flattened(cname: str, table: dict, path) -> dict:
    """``[controllers.NAME]`` with its term tables written as flat gain keys (``funnel.final`` -> ``funnel_final``).

    Raises
    ------
    ValueError
        An unknown term or key (naming the file and the full dotted key, and the valid ones), or a
        gain given both in a term table and flat.
    """
    where = f"preset {str(path)!r}"
    flat = {key: value for key, value in table.items() if not isinstance(value, dict)}
    if len(flat) == len(table):
        return flat
    terms = term_keys(cname)
    for term, sub in table.items():
        if not isinstance(sub, dict):
            continue
        if term not in terms:
            from .controllers import controller_parameters

            if term in controller_parameters(cname):  # a user controller's gain that takes a table
                flat[term] = sub
                continue
            raise ValueError(f"{where}: " + str(unknown_name(f"term table of {cname!r}:", f"controllers.{cname}.{term}",
                                                             [f"controllers.{cname}.{t}" for t in terms])))
        for key, value in sub.items():
            dotted = f"controllers.{cname}.{term}.{key}"
            if key not in terms[term]:
                valid = [f"controllers.{cname}.{term}.{k}" for k in terms[term]]
                raise ValueError(f"{where}: {unknown_name('key', dotted, valid)} (the model-scaling knobs and "
                                 f"the keys without a term's prefix stay in [controllers.{cname}])")
            if isinstance(value, dict):
                raise ValueError(f"{where}: {dotted} must be a value, not a table; got {value!r}")
            name = terms[term][key]
            if name in table:
                raise ValueError(f"{where}: {dotted} and controllers.{cname}.{name} are the same gain, given "
                                 f"twice; keep one of them")
            flat[name] = value
    return flat


def _written(ctrls: dict, cname: str, key: str) -> str:
    """The dotted key where gain ``key`` of ``[controllers.cname]`` is written (following ``extends``)."""
    seen = set()
    name = cname
    while name in ctrls and name not in seen:
        seen.add(name)
        table = ctrls[name]
        if key in table:
            return f"controllers.{name}.{key}"
        for term in term_tables():
            if key.startswith(term + "_") and isinstance(table.get(term), dict) \
                    and key[len(term) + 1:] in table[term]:
                return f"controllers.{name}.{term}.{key[len(term) + 1:]}"
        name = table.get("extends")
    return f"controllers.{cname}.{key}"


def _extended(ctrls: dict, name: str, path="the preset", seen: tuple = ()) -> dict:
    """``[controllers.NAME]`` with its term tables flattened and ``extends`` resolved (a chain of tables,
    the later keys winning, key by key: a child's ``[..funnel] final`` overrides only ``funnel_final``)."""
    table = _flattened(name, ctrls[name], path) if name in ctrls else {}
    base = table.pop("extends", None)
    if base is None:
        return table
    if not isinstance(base, str) or base not in ctrls:
        raise ValueError(f"controllers.{name}.extends must name another [controllers.NAME] table of the preset "
                         f"(one of {sorted(k for k in ctrls if k != name)}); got {base!r}")
    if base in seen + (name,):
        raise ValueError(f"controllers.{name}.extends = {base!r} makes a cycle: "
                         f"{' -> '.join(seen + (name, base))}")
    return {**_extended(ctrls, base, path, seen + (name,)), **table}


#: Controllers whose gains, when a preset has no table for them, come from another controller's table.
GAINS_FROM = {"adaptive_gain_matched": "robust_adaptive"}
