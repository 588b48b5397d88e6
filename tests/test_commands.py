"""A controller's command of the wrong shape is a usage error (ValueError naming the shape), not a divergence,
in both loops of simulate() and in a batch, where a (n,) command must not be broadcast over a group's runs."""
import numpy as np
import pytest

import adaptive_rb as ar
from adaptive_rb.batch import BatchPlant, simulate_batch
from adaptive_rb.plant import Plant
from adaptive_rb.reference import Hold


class Fixed:
    """A controller that returns ``command`` (whatever its shape) at 1 kHz, without state or diagnostics."""

    dt, diagnostics = 1e-3, {}

    def __init__(self, command, n_joints=2):
        self.command, self.n_joints = np.asarray(command, dtype=float), n_joints

    def reset(self, batch=None):
        pass

    def update(self, t, q, v, ref):
        return self.command


def re_shape(shape):
    return "\\(" + ", ".join(str(s) for s in shape) + ("," if len(shape) == 1 else "") + "\\)"


@pytest.mark.parametrize("compiled", [False, True])
@pytest.mark.parametrize("command", [[1.0, 2.0, 3.0], [[1.0, 2.0]], 1.0])
def test_a_wrong_shaped_command_is_a_value_error_that_keeps_the_log(xy_table, compiled, command):
    shape = np.shape(command)
    with pytest.raises(ValueError, match=rf"controller returned shape {re_shape(shape)}.*expected \(2,\)") as info:
        ar.simulate(Plant(xy_table), Fixed(command), Hold([0.0, 0.0]), 0.1, compiled=compiled)
    assert not isinstance(info.value, ar.SimulationDiverged)
    res = info.value.result
    assert res.n_steps == 0 and res.status == "error" and "shape" in res.meta["message"]


@pytest.mark.parametrize("groups", [None, [1, 2]])
def test_a_batch_refuses_a_command_that_is_not_one_row_per_run(xy_table, groups):
    bp = BatchPlant(xy_table, 3)
    ctrls = Fixed([1.0, 2.0]) if groups is None else [Fixed([[1.0, 2.0]]), Fixed([1.0, 2.0])]
    wrong = r"controller \d \(Fixed\) returned shape \(2,\) for its \d runs at t = 0 s, expected \(\d, 2\)"
    with pytest.raises(ValueError, match=wrong):
        simulate_batch(bp, ctrls, Hold([0.0, 0.0]), 0.1, groups=groups)
    good = simulate_batch(bp, [Fixed([[1.0, 2.0]]), Fixed([[1.0, 2.0], [1.0, 2.0]])], Hold([0.0, 0.0]), 0.1,
                          groups=[1, 2])
    assert not good.diverged.any()
