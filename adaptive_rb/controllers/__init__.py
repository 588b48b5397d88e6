"""Controllers: baselines and the adaptive laws of the paper."""
from .base import Controller, check_controller
from .pd import PDController

__all__ = ["Controller", "check_controller", "PDController"]
