"""Robot models: the frozen :class:`Model` description and its MJCF loader."""

from models.bundled import bundled_models, bundled_names, bundled_path
from models.errors import (
    InputError,
    LieNewtonError,
    LoopClosureError,
    ModelError,
    ProblemError,
)
from models.mjcf import from_mjmodel, load_mjcf
from models.model import Actuator, Body, Coupling, Equality, Model, Tendon

__all__ = [
    "Actuator",
    "Body",
    "Coupling",
    "Equality",
    "InputError",
    "LieNewtonError",
    "LoopClosureError",
    "Model",
    "ModelError",
    "ProblemError",
    "Tendon",
    "bundled_models",
    "bundled_names",
    "bundled_path",
    "from_mjmodel",
    "load_mjcf",
]
