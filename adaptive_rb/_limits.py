"""What a count or a size given by the user may cost, checked before the work starts.

Every limit is declared here once, with its rule; the owners of the inputs (the preset's simulation
settings, ``InputDelay``, the log, ``check --samples``, ``montecarlo --runs`` and ``--workers``) call the
checks below, and the error names the option or key, the rule and the value. The limits are far above
what a study of this project needs (``docs/limits.md`` lists them with the reason for each); memory is
judged against what the machine has available now.
"""
from __future__ import annotations

import math
import os

__all__ = ["MAX_CONTROL_STEPS", "MAX_SUBSTEPS", "MAX_PLANT_STEPS", "MAX_DELAY_PERIODS", "MAX_SAMPLES", "MAX_RUNS",
           "MAX_SEED", "MEMORY_SHARE", "available_memory", "cores", "check_count", "check_seed", "check_memory",
           "check_workers", "check_run"]

#: Control steps of one run (duration / control_dt): 1e8 is 28 h of simulated time at 1 kHz.
MAX_CONTROL_STEPS = 10 ** 8
#: Plant steps per control period: 1000 resolves a 50 kHz mode at a 1 kHz loop (20 steps per period of it).
MAX_SUBSTEPS = 1000
#: Plant steps of one run (control steps x substeps): 1e9 is hours of the compiled loop, days of the Python one.
MAX_PLANT_STEPS = 10 ** 9
#: An input delay, in control periods: 1e6 is 1000 s at 1 kHz (its buffer holds this many commands).
MAX_DELAY_PERIODS = 10 ** 6
#: Random states of ``check``: 1e6 takes minutes on a 7-joint arm.
MAX_SAMPLES = 10 ** 6
#: Plants of one Monte-Carlo study: 1e6 (the 1000-plant XY study takes about 12 min on one core).
MAX_RUNS = 10 ** 6
#: Seeds are NumPy's: integers in [0, 2**63).
MAX_SEED = 2 ** 63 - 1
#: A log (or a study's arrays) may take at most this share of the memory available when it starts.
MEMORY_SHARE = 0.5


def available_memory() -> float:
    """Bytes of memory available to a new allocation (MemAvailable), or inf when unknown."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024.0
    except OSError:
        pass
    try:
        return float(os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (ValueError, OSError, AttributeError):
        return math.inf


def cores() -> int:
    """The CPU cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _integer(what: str, value) -> int:
    if isinstance(value, bool) or not (isinstance(value, int) or (isinstance(value, float) and value.is_integer())):
        try:
            import numpy as np

            if isinstance(value, np.integer):
                return int(value)
        except ImportError:  # pragma: no cover
            pass
        raise ValueError(f"{what} must be an integer; got {value!r}")
    return int(value)


def check_count(what: str, value, maximum: float, *, minimum: int = 1, why: str = "") -> int:
    """``value`` as an int in [minimum, maximum]; else a ValueError naming ``what``, the rule and the value."""
    n = _integer(what, value)
    if n < minimum or n > maximum:
        limit = f"{maximum:.0e}" if maximum >= 1e5 else f"{maximum:g}"
        raise ValueError(f"{what} must be an integer in [{minimum}, {limit}]{f' ({why})' if why else ''}; "
                         f"got {value!r}")
    return n


def check_seed(what: str, value) -> int:
    """A seed: an integer in [0, 2**63) (NumPy's Generator takes no negative seed)."""
    n = _integer(what, value)
    if not 0 <= n <= MAX_SEED:
        raise ValueError(f"{what} must be an integer in [0, 2**63 - 1] (NumPy takes no negative seed); got {value!r}")
    return n


def check_memory(what: str, nbytes: float, advice: str) -> None:
    """Refuse ``nbytes`` beyond :data:`MEMORY_SHARE` of the memory available now."""
    free = available_memory()
    if not nbytes <= MEMORY_SHARE * free:
        raise ValueError(f"{what} would take about {nbytes / 2**30:.3g} GiB of the {free / 2**30:.3g} GiB available "
                         f"(limit: {MEMORY_SHARE:.0%} of it). {advice}")


def check_workers(what: str, value, *, scheduler: str | None = None, hint: str = "") -> int:
    """Worker processes on this machine: 1 … :func:`cores` (a remote Dask scheduler has its own workers)."""
    n = _integer(what, value)
    remote = scheduler not in (None, "local")
    if n < 1 or (not remote and n > cores()):
        raise ValueError(f"{what} must be an integer in [1, {cores()}] (the CPU cores this process may use"
                         f"{hint}); got {value!r}")
    return n


def check_run(where: str, duration: float, control_dt: float, substeps: int, key: str | None = None) -> int:
    """The control steps of a run (duration / control_dt), refused beyond :data:`MAX_CONTROL_STEPS` or
    :data:`MAX_PLANT_STEPS` plant steps. ``where`` names the settings (``preset 'x.toml': simulation``),
    ``key`` the duration's option or key (default ``where.duration``)."""
    ratio = float(duration) / float(control_dt)  # a float first: 1e308 s is refused here, not an int overflow
    if not ratio <= MAX_CONTROL_STEPS:
        raise ValueError(f"{key or where + '.duration'} = {duration:g} s at control_dt = {control_dt:g} s is "
                         f"{ratio:.3g} control steps; at most {MAX_CONTROL_STEPS:.0e} (duration / control_dt)")
    steps = int(round(ratio))
    if steps * int(substeps) > MAX_PLANT_STEPS:
        raise ValueError(f"{where}: duration / control_dt x substeps = {steps} x {substeps} = "
                         f"{steps * substeps:.3g} plant steps; at most {MAX_PLANT_STEPS:.0e} (shorten the run or "
                         f"lower substeps)")
    return steps
