"""adaptive_rb: robust adaptive joint-space control of any URDF robot, built on Pinocchio."""
from . import _jit  # first: the compiled cache's stamp covers every law's home (see _jit)
from .model import Robot
# the plant package holds its compiled kernels (plant._kernels) beside the laws they call
from .plant import Deadzone, Disturbance, LuGreFriction, Plant, Saturation, Sensor, TustinFriction
from .reference import MinimumJerk, MultiSine, Reference, Sinusoid
from .simulate import SimulationDiverged, simulate
from .log import SimResult
from . import presets
from .presets import load_preset, load_robot

__version__ = "0.1.0"

__all__ = ["Robot", "load_robot", "Plant", "simulate", "SimResult", "SimulationDiverged", "Reference",
           "Sinusoid", "MinimumJerk", "MultiSine", "TustinFriction", "LuGreFriction", "Deadzone",
           "Saturation", "Sensor", "Disturbance", "load_preset", "presets"]
