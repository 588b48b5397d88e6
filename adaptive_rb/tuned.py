"""Tuned tables in use: a gains file applied to a preset (``run``/``compare --gains``), and the verdict of a fair
comparison's run (an infeasible tuning or a joint that did not track is never "ok").

:mod:`adaptive_rb.tuning` finds the tables; this module applies and judges them.
"""
from __future__ import annotations

import copy
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from .presets import Preset

__all__ = ["with_gains_file", "with_tuned", "mark_unfit", "MOTIONLESS_SHARE"]


def with_gains_file(preset: "Preset", path: str | Path) -> "Preset":
    """A copy of ``preset`` with the ``[controllers.NAME]`` tables of the TOML file ``path`` (what
    ``adaptive-rb tune -o FILE.toml`` writes) in place of its own (:func:`adaptive_rb.tuning.with_tuned`).

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        Not TOML, a top-level key other than ``controllers``, a table that is not a table, or a gain the
        controller refuses (naming the file and the key).
    """
    from ._toml import tomllib

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"--gains {str(path)!r}: no such file")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"--gains {str(path)!r} is not valid TOML: {exc}") from None
    extra = sorted(set(data) - {"controllers"})
    if extra:
        raise ValueError(f"--gains {str(path)!r}: a gains file holds [controllers.NAME] tables only; got key "
                         f"{extra[0]!r}")
    tables = data.get("controllers", {})
    if not tables:
        raise ValueError(f"--gains {str(path)!r} has no [controllers.NAME] table")
    for name, table in tables.items():
        if not isinstance(table, dict):
            raise ValueError(f"--gains {str(path)!r}: controllers.{name} must be a table; got {table!r}")
    try:
        return with_tuned(preset, tables)
    except ValueError as exc:
        raise ValueError(f"--gains {str(path)!r}: {exc}") from None


#: A joint whose RMS error is at least this share of the reference's own RMS motion (about its mean) after the
#: transient did not track: it stood (nearly) still. Healthy runs here stay below 5 % (README, "Any robot").
MOTIONLESS_SHARE = 0.5


def mark_unfit(outcome, result, transient: float) -> None:
    """A fair comparison's run is not "ok" when its tuning found no feasible table, or when a joint did not
    track (RMS error ≥ MOTIONLESS_SHARE of the reference's RMS motion): status "degraded", with the reasons.
    ``result`` is the controller's :class:`adaptive_rb.tuning.TuningResult`, or None."""
    reasons = []
    if result is not None and result.status == "infeasible":
        reasons.append(f"tuning: no trial met the budget and the health rules on every plant (status infeasible; "
                       f"best {result.achieved_text()})")
    res = outcome.result
    if outcome.metrics is not None and res is not None and res.n_steps and np.any(res.t >= transient):
        from .metrics import reference_motion, tracking_share

        share, motion = tracking_share(res, transient), reference_motion(res, transient)
        names = res.meta.get("joint_names") or [str(j) for j in range(res.n_joints)]
        for j in np.flatnonzero(np.nan_to_num(share, nan=0.0) >= MOTIONLESS_SHARE):
            reasons.append(f"joint {names[j]!r} did not track: RMS error {share[j]:.0%} of the reference's RMS motion "
                           f"{motion[j]:.3g} (>= {MOTIONLESS_SHARE:.0%})")
    if reasons:
        outcome.reasons = list(outcome.reasons) + reasons
        if outcome.status == "ok":
            outcome.status = "degraded"


def _toml_ready(table: dict) -> dict:
    out = {}
    for k, v in table.items():
        if isinstance(v, np.ndarray):
            v = v.tolist()
        if isinstance(v, tuple):
            v = list(v)
        if isinstance(v, (np.floating, np.integer)):
            v = v.item()
        out[k] = v
    return out


def with_tuned(preset: Preset, tables: dict[str, dict]) -> Preset:
    """A copy of ``preset`` whose ``[controllers.NAME]`` tables are replaced by ``tables`` (validated again)."""
    from .presets import _validated

    data = copy.deepcopy(preset.to_dict())
    ctrls = data.setdefault("controllers", {})
    for name, table in tables.items():
        ctrls[name] = _toml_ready(table)
    return _validated(data.get("name", preset.name), preset.path, data, preset.build_robot())
