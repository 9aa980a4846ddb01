"""Robot models: the frozen :class:`Model` description and its MJCF loader."""

from lienewton.models.bundled import bundled_models, bundled_names, bundled_path
from lienewton.models.errors import (
    InputError,
    LieNewtonError,
    LoopClosureError,
    ModelError,
    ProblemError,
)
from lienewton.models.mjcf import from_mjmodel, load_mjcf
from lienewton.models.model import Actuator, Body, Coupling, Equality, Model, Tendon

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
