"""Your own controller in adaptive_rb: a class with the controller contract, used by name.

    cd examples
    adaptive-rb run xy_table --controller my_controller:SaturatedPD --duration 5 --transient 1
    adaptive-rb compare xy_table --controllers pd,my_controller:SaturatedPD --duration 5 --transient 1
    python my_controller.py          # the same from Python: register, then run on a preset

The contract (``adaptive_rb.controllers.check_controller`` tests it): attributes ``n_joints``
and ``dt`` (s); ``reset()`` puts the controller back in its initial state; ``update(t, q, v,
ref) -> u`` gets the measured q, v (shape (n,), or (B, n) in the batched simulator) and the
reference ``ref = Reference(q, v, a)`` and returns the command u of the same shape (N or N·m);
``diagnostics`` maps names to arrays logged at every step (may be empty). The keyword
parameters with defaults are the gains a preset's ``[controllers."my_controller:SaturatedPD"]``
table or ``--set`` may set. A preset never imports code on its own: a preset with that table runs
with ``--allow-import my_controller`` (or ``--controller my_controller:SaturatedPD``), or after
``register`` from Python (docs/limits.md).
"""
import numpy as np


class SaturatedPD:
    """u = clip(kp (q_d − q) + kd (q̇_d − q̇), ±limit) per joint.

    Parameters
    ----------
    n_joints : int
    dt : float
        Control period, s.
    kp, kd, limit : float or array_like, shape (n,)
        N/m or N·m/rad, N·s/m or N·m·s/rad, N or N·m.
    """

    def __init__(self, n_joints, dt, kp=4.0e5, kd=4.0e3, limit=500.0):
        self.n_joints, self.dt = int(n_joints), float(dt)
        self.kp, self.kd, self.limit = (np.broadcast_to(np.asarray(x, float), (self.n_joints,)) for x in (kp, kd, limit))
        self.diagnostics = {}

    def reset(self):
        pass

    def update(self, t, q, v, ref):
        u = self.kp * (ref.q - q) + self.kd * (ref.v - v)
        return np.clip(u, -self.limit, self.limit)


if __name__ == "__main__":
    from adaptive_rb.controllers import check_controller, make_controller, register
    from adaptive_rb.experiments import prepare, run_controller

    register("saturated_pd", SaturatedPD)
    check_controller(make_controller("saturated_pd", n_joints=2, dt=1e-3))
    outcome = run_controller(prepare("xy_table", duration=5.0, transient=1.0), "saturated_pd")
    print(outcome.status, "RMS", [f"{1e6 * x:.2f} µm" for x in outcome.metrics["rms_error"]])
