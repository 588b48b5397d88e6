"""The tuning cache: results kept under a hash of the preset, the controller, the budget, the settings and the code."""
from __future__ import annotations

import hashlib
import json
import os
import warnings
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # heavy imports (Pinocchio, matplotlib) wait until used
    from ..presets import Preset

from .budget import Budget
from .results import TuningResult
from .objective import REVERSALS
from .search import STRIBECK_RANGE, _settings, tune

__all__ = ["code_version", "cache_key", "default_cache_dir", "DEFAULT_CACHE_DIR", "CACHE_ENV"]

#: Where the tuning results are cached without $ADAPTIVE_RB_CACHE_DIR (:func:`default_cache_dir`).
DEFAULT_CACHE_DIR = Path("~/.cache/adaptive_rb/tuning")
#: The environment variable that moves the tuning cache (the test suite points it at a temporary folder).
CACHE_ENV = "ADAPTIVE_RB_CACHE_DIR"


def code_version() -> str:
    """``adaptive_rb.__version__`` + a hash of the package's Python sources (changes with any edit)."""
    from .. import __version__

    root = Path(__file__).resolve().parent.parent  # the whole package, not this subpackage
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return f"{__version__}+{h.hexdigest()[:16]}"


def cache_key(preset: Preset, controller: str, budget: Budget | None, settings: dict) -> str:
    """sha256 of the preset data (and its URDF's bytes), the controller, the budget, the settings and the code."""
    data = preset.to_dict()
    try:
        source = Path(preset.robot_source())
        urdf = hashlib.sha256(source.read_bytes()).hexdigest() if source.is_file() else str(source)
    except (ValueError, FileNotFoundError, OSError):
        urdf = None
    payload = {"preset": data, "urdf": urdf, "controller": controller,
               "budget": None if budget is None else [budget.kind, list(budget.value)],
               "settings": settings, "code": code_version()}
    from ..experiments import _jsonable

    return hashlib.sha256(json.dumps(_jsonable(payload), sort_keys=True).encode()).hexdigest()


def default_cache_dir() -> Path:
    """The tuning cache's folder, read at each call: ``$ADAPTIVE_RB_CACHE_DIR`` when set and not empty
    (``~`` expanded), else :data:`DEFAULT_CACHE_DIR` (``~/.cache/adaptive_rb/tuning``)."""
    value = os.environ.get(CACHE_ENV, "")
    return Path(value).expanduser() if value.strip() else DEFAULT_CACHE_DIR.expanduser()


def _cached_tune(p: Preset, controller: str, budget: Budget | None, cache_dir: Path | None, **kw) -> TuningResult:
    settings, _ = _settings(p, kw["trials"], kw["batch"], kw["plants"], kw["perturb"], kw["seed"], kw["duration"],
                            kw["transient"], kw.get("reversals", REVERSALS), kw.get("stribeck_range", STRIBECK_RANGE))
    key = cache_key(p, controller, budget, settings)
    path = None
    if cache_dir is not None:
        path = Path(cache_dir).expanduser() / f"{p.name}-{controller}-{key[:20]}.json"
        if path.is_file():
            try:
                d = json.loads(path.read_text())
                if d.get("key") == key:
                    return TuningResult.from_dict(d)
            except (ValueError, KeyError, TypeError, IndexError):
                pass  # a damaged entry is recomputed and replaced
    result = tune(p, controller, budget, **kw)
    result.key = key
    if path is not None:
        from .._atomic import write_json

        try:  # the cache only saves time: a result it cannot keep is still returned
            path.parent.mkdir(parents=True, exist_ok=True)
            write_json(path, result.to_dict(), what="tuning cache entry", allow_nan=False)
        except (OSError, ValueError) as exc:
            warnings.warn(f"tuning cache: the entry {path} was not written ({type(exc).__name__}: {exc}); the "
                          f"tuned gains are used all the same and are tuned again next time", RuntimeWarning,
                          stacklevel=2)
    return result
