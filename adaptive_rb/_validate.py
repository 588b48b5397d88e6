"""Input validation shared by every module: errors name the owner, the rule and the value."""
from __future__ import annotations

import difflib
from typing import Iterable

import numpy as np
from numpy.typing import ArrayLike


def _fmt(value: object) -> str:
    arr = np.asarray(value) if not isinstance(value, str) else value
    if isinstance(arr, np.ndarray):
        return np.array2string(arr, separator=", ", threshold=12)
    return repr(value)


def has_bool(value: object) -> bool:
    """Whether ``value`` is, or holds, a bool (``true`` in a TOML file): NumPy would take it as 1.0 or 0.0."""
    if isinstance(value, (bool, np.bool_)):
        return True
    if isinstance(value, np.ndarray):
        return value.dtype.kind == "b" or (value.dtype.kind == "O" and any(has_bool(v) for v in value.flat))
    if isinstance(value, (list, tuple)):
        return any(has_bool(v) for v in value)
    return False


def number(owner: str, value: object) -> float:
    """``value`` as a float; a bool, a string or anything else that is not a real number is refused."""
    if has_bool(value) or isinstance(value, (str, bytes)):
        raise ValueError(f"{owner} must be a number, not {'a bool' if has_bool(value) else 'a string'}; "
                         f"got {value!r}")
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{owner} must be a number; got {value!r:.80}") from None


def _real(value: object) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def _numeric(value: object) -> bool:
    """A real number, or a (nested, non-empty) list or array of them; never a bool or a string."""
    if isinstance(value, np.ndarray):
        return value.dtype.kind in "iuf"
    if isinstance(value, (list, tuple)):
        return len(value) > 0 and all(_numeric(v) for v in value)
    return _real(value)


def like_default(owner: str, value: object, default: object) -> None:
    """Refuse a gain of another kind than its default: a number (or per-joint numbers), a bool or a string.

    ``kp = true`` where the default is 100.0 would be 1.0 to NumPy; ``"3"`` would fail mid-run. A default
    of None (or of another kind) leaves the value to the owner's own checks.
    """
    if _numeric(default):
        ok, kind = _numeric(value), "a number or a list of numbers (not a bool or a string)"
    elif isinstance(default, (bool, np.bool_)):
        ok, kind = isinstance(value, (bool, np.bool_)), "true or false"
    elif isinstance(default, str):
        ok, kind = isinstance(value, str) or _numeric(value), "a string"  # a str option may also take a number
    else:
        return
    if not ok:
        raise ValueError(f"{owner} must be {kind}, like its default {default!r}; got {value!r:.80}")


def joint_array(owner: str, value: ArrayLike, n: int, columns: int | None = None) -> np.ndarray:
    """``value`` as a new float array of shape ``(n,)`` or ``(n, columns)``, values unchecked.

    A scalar is broadcast to every joint (with ``columns``, so is a length-``columns`` vector);
    anything else must have the shape already. A bool (or an array holding one) is refused:
    ``coulomb = true`` is a mistake, never 1.0.
    """
    if has_bool(value):
        raise ValueError(f"{owner} must be numeric, not a bool (true/false); got {value!r}")
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{owner} must be numeric; got {value!r}") from None
    shape = (n,) if columns is None else (n, columns)
    if arr.ndim == 0 or (columns is not None and arr.shape == (columns,)):
        arr = np.broadcast_to(arr, shape).copy()
    if arr.shape != shape:
        raise ValueError(f"{owner} must be a scalar or have shape {shape}; got shape {arr.shape}")
    return arr


def per_joint(owner: str, value: ArrayLike, n: int, *, rule: str | None = None,
              columns: int | None = None) -> np.ndarray:
    """Broadcast a scalar or check an array to shape ``(n,)`` (or ``(n, columns)``).

    Parameters
    ----------
    owner : str
        ``"Owner.parameter"`` used in the error message.
    value : float or array_like
        Scalar (broadcast to every joint), shape ``(n,)``, or shape ``(n, columns)``;
        with ``columns`` a length-``columns`` vector is broadcast to every joint.
    n : int
        Number of joints.
    rule : {"> 0", ">= 0", "<= 0", "< 0", None}
        Sign rule checked element-wise.
    """
    arr = joint_array(owner, value, n, columns)
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{owner} must be finite; got {_fmt(arr)}")
    if rule is not None:
        ok = {"> 0": arr > 0, ">= 0": arr >= 0, "<= 0": arr <= 0, "< 0": arr < 0}[rule]
        if not np.all(ok):
            raise ValueError(f"{owner} must be {rule}; got {_fmt(arr)}")
    arr.setflags(write=False)
    return arr


def positive_scalar(owner: str, value: float, *, strict: bool = True) -> float:
    x = number(owner, value)
    if not np.isfinite(x) or (x <= 0 if strict else x < 0):
        raise ValueError(f"{owner} must be {'> 0' if strict else '>= 0'}; got {value!r}")
    return x


def state_vector(name: str, value: ArrayLike, n: int, *, robot: str | None = None,
                 t: float | None = None, batch: bool = False) -> np.ndarray:
    """Check a state vector: shape ``(n,)`` (or ``(B, n)`` when ``batch``), finite.

    Returns a float array; the caller's array is never modified.
    """
    arr = np.asarray(value, dtype=float)
    ok_shape = arr.shape == (n,) or (batch and arr.ndim == 2 and arr.shape[1] == n)
    if not ok_shape:
        where = f" for {robot!r}" if robot else ""
        want = f"({n},)" + (f" or (B, {n})" if batch else "")
        raise ValueError(f"{name} must have shape {want}{where}; got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        joint = int(bad[-1])
        kind = "NaN" if np.isnan(arr[tuple(bad)]) else "inf"
        when = f", t = {t:.6g} s" if t is not None else ""
        raise ValueError(f"{name} contains {kind} at joint {joint}{when}")
    return arr


def unknown_name(kind: str, name: str, valid: Iterable[str]) -> ValueError:
    """Error for a name not among ``valid``, suggesting the closest."""
    valid = sorted(valid)
    close = difflib.get_close_matches(name, valid, n=1)
    hint = f"; did you mean {close[0]!r}?" if close else ""
    shown = ", ".join(valid[:40]) + (f", … ({len(valid) - 40} more)" if len(valid) > 40 else "")
    return ValueError(f"unknown {kind} {name!r}{hint} Valid: {shown}")
