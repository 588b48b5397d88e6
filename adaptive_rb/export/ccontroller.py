"""The exported C, compiled by the system compiler, as a controller of the contract (software in the loop)."""
from __future__ import annotations

import ctypes
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from ..controllers import _fused
from ..controllers._inputs import read_inputs
from ..controllers.adaptive import SlidingLawController
from ..controllers.pd import PIDController
from ..reference import Reference
from .c99 import CExport, export_c, write_export

__all__ = ["CFLAGS", "compile_export", "CController"]

#: How the export is compiled here (the warnings are errors: the generated C must be clean).
CFLAGS = ("-O2", "-std=c99", "-Wall", "-Werror", "-fPIC", "-shared")


def compile_export(exp: CExport, directory: str | Path, *, cc: str | None = None) -> Path:
    """Write ``exp`` into ``directory`` and compile it into ``lib<prefix>.so``; returns the library path.

    Raises
    ------
    RuntimeError
        No C compiler (``cc`` or ``$CC``) on PATH, or the compiler failed (its message included).
    """
    compiler = cc or os.environ.get("CC") or "cc"
    if shutil.which(compiler) is None:
        raise RuntimeError(f"CController: the C compiler {compiler!r} is not on PATH (set CC)")
    _, c_path = write_export(exp, directory)
    lib = Path(directory) / f"lib{exp.prefix}.so"
    proc = subprocess.run([compiler, *CFLAGS, "-o", str(lib), str(c_path), "-lm"], capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"CController: {compiler} failed on {c_path}:\n{proc.stderr}")
    return lib


def _structs(exp: CExport):
    n = exp.n_joints

    def ctype(shape):
        t = ctypes.c_double
        for d in reversed(shape):
            t = t * d
        return t

    class Params(ctypes.Structure):
        _fields_ = [(name, ctype(shape)) for name, shape in exp.fields]

    class State(ctypes.Structure):
        if exp.family != "sliding":  # one law per joint: its state (n,) or (n, N_STATE), its signal rows
            _fields_ = [("state", ctype((n,) if exp.state_columns == 1 else (n, exp.state_columns))),
                        ("sig", ctype((len(exp.signals), n))), ("started", ctypes.c_int)]
        else:
            _fields_ = [("est", ctype((n, _fused.N_EST))), ("est_used", ctype((n, _fused.N_EST))),
                        ("sig", ctype((_fused.N_SIG, n))), ("outside_count", ctypes.c_longlong * n),
                        ("span", ctype((n,))), ("started", ctypes.c_int)]

    return Params, State


class CController:
    """A controller whose update is the exported C, compiled and called through ctypes.

    It satisfies the controller contract (``n_joints``, ``dt``, ``reset``, ``update``,
    ``diagnostics``; :func:`~adaptive_rb.controllers.check_controller`) for one plant, so
    :func:`adaptive_rb.simulate` runs the C in the closed loop. ``diagnostics`` has the keys of
    the Python controller (:meth:`SlidingLawController.unpack_diagnostics`).

    Parameters
    ----------
    ctrl : SlidingLawController, PDController, PIDController, DisturbanceObserverController, ADRCController or ESOCompensatedController
        The controller to export (its gains, initial estimates and ``dt``; PD/PID without gravity).
    directory : str or Path, optional
        Where the ``.h``, ``.c`` and ``.so`` go; default a temporary folder removed with the object.
    prefix : str
        C prefix (also the file names).
    cc : str, optional
        The C compiler (default ``$CC`` or ``cc``).
    """

    def __init__(self, ctrl: SlidingLawController, directory: str | Path | None = None, *, prefix: str = "arb",
                 cc: str | None = None):
        self.export = export_c(ctrl, prefix=prefix)
        self.n_joints, self.dt = ctrl.n_joints, ctrl.dt
        self._tmp = tempfile.TemporaryDirectory(prefix="adaptive_rb_c_") if directory is None else None
        self.directory = Path(self._tmp.name if directory is None else directory)
        self.library = compile_export(self.export, self.directory, cc=cc)
        self._lib = ctypes.CDLL(str(self.library))
        Params, State = _structs(self.export)
        self._params, self._state = Params(), State()
        p = self.export.prefix
        self._lib[f"{p}_init"].argtypes = [ctypes.POINTER(Params)]
        self._lib[f"{p}_reset"].argtypes = [ctypes.POINTER(Params), ctypes.POINTER(State)]
        vec = np.ctypeslib.ndpointer(np.float64, ndim=1, shape=(self.n_joints,), flags="C_CONTIGUOUS")
        upd = self._update_c = self._lib[f"{p}_update"]
        upd.argtypes = [ctypes.POINTER(Params), ctypes.POINTER(State), ctypes.c_double, vec, vec, vec, vec, vec, vec]
        upd.restype = ctypes.c_int
        self._lib[f"{p}_init"](ctypes.byref(self._params))
        n = self.n_joints
        self._pid = self.export.family != "sliding"
        names = self.export.signals
        self._signals = [k for k, name in enumerate(names) if name != "u_integral" or isinstance(ctrl, PIDController)]
        self._names = names
        if self._pid:
            self._est = np.ctypeslib.as_array(self._state.state).reshape((n,) if self.export.state_columns == 1
                                                                        else (n, self.export.state_columns))
            self._sig = np.ctypeslib.as_array(self._state.sig).reshape(len(names), n)
        else:
            self._est = np.ctypeslib.as_array(self._state.est).reshape(n, _fused.N_EST)
            self._est_used = np.ctypeslib.as_array(self._state.est_used).reshape(n, _fused.N_EST)
            self._sig = np.ctypeslib.as_array(self._state.sig).reshape(_fused.N_SIG, n)
            self._count = np.ctypeslib.as_array(self._state.outside_count)
        self._pp, self._sp = ctypes.byref(self._params), ctypes.byref(self._state)
        self.reset()

    def reset(self) -> None:
        """Back to the initial estimates (``PREFIX_reset``)."""
        self._lib[f"{self.export.prefix}_reset"](self._pp, self._sp)
        self._packed = None
        self._diag: dict[str, np.ndarray] = {}

    def update(self, t: float, q: np.ndarray, v: np.ndarray, ref: Reference) -> np.ndarray:
        """The command u, shape (n,), N or N·m, from the compiled ``PREFIX_update``.

        Raises
        ------
        ValueError
            Wrong shape, or NaN/inf in an input (naming the input, joint and t).
        """
        q, v, q_d, v_d, a_d = (np.ascontiguousarray(a, dtype=np.float64)
                               for a in read_inputs("CController", self.n_joints, (self.n_joints,), t, q, v, ref))
        u = np.empty(self.n_joints)
        if self._update_c(self._pp, self._sp, float(t), q, v, q_d, v_d, a_d, u) != 0:
            raise ValueError(f"CController.update: non-finite input at t = {t:.6g} s")
        if self._pid:
            sig = self._sig.copy()
            self._diag = {self._names[k]: sig[k] for k in self._signals}
            return u
        self._packed = (self._sig.copy(), self._est_used.copy(), self._count.copy())
        self._diag = None
        return u

    @property
    def estimates(self) -> np.ndarray:
        """The state the next update uses (a copy): the packed estimates, shape (n, 11), layout of ``_fused``;
        for PD/PID the integral torque I, for the DOB its filter state x, shape (n,); for ADRC [ẑ_1, ẑ_2, ẑ_3,
        u_told] per joint, shape (n, 4), and for eso_compensated those and [F̂_c, F̂_s, F̂_v, d̂_r, d̂_l], shape (n, 9)
        (u_told: the command the observer was told of; θ̂_f and d̂ read 0 before the first update)."""
        return self._est.copy()

    def diagnostics_packed(self):
        """``(signals (13, n), estimates used (n, 11), outside_count (n,))`` of the last update, or None
        (before it, and always for the per-joint families: PD/PID, the DOB, ADRC, eso_compensated)."""
        return self._packed

    @property
    def diagnostics(self) -> dict[str, np.ndarray]:
        """The Python controller's diagnostics keys, from the C state of the last update."""
        if self._diag is None:
            self._diag = SlidingLawController.unpack_diagnostics(*self._packed)
        return self._diag
