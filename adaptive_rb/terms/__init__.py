"""Terms of the control laws: each a frozen dataclass with pure methods.

A controller computes the :class:`Sliding` signals once per step, sums the
terms' torques into u_d, applies the deadzone inverse last, then Euler-steps
each estimate at ``dt`` and projects it.
"""
from ._common import from_gains
from .bounds import BoundAdaptation
from .deadzone import DeadzoneInverse
from .feedback import Feedback, FiniteTimeTerm, SwitchingTerm
from .friction import FrictionCompensator
from .funnel import FunnelBoundary, FunnelCompensator
from .gravity import GravityFeedforward
from .sliding import Sliding, SlidingSurface

__all__ = ["Sliding", "SlidingSurface", "Feedback", "FiniteTimeTerm", "SwitchingTerm", "BoundAdaptation",
           "FrictionCompensator", "DeadzoneInverse", "FunnelBoundary", "FunnelCompensator", "GravityFeedforward",
           "TABLES", "from_gains"]

#: The term tables a preset's ``[controllers.NAME]`` may hold (``[controllers.NAME.funnel]``): the ``TABLE``
#: that a term class of this package declares, with its fields' keys (``TABLE_KEYS``), sorted.
TABLES = tuple(sorted({obj.TABLE for obj in list(globals().values())
                       if isinstance(obj, type) and isinstance(getattr(obj, "TABLE", None), str)}))
