"""The cart-inverted pendulum as mathematics: Table 1, eq. 14 and its linear models."""

from .dynamics import N_INPUT, N_STATE, f, jacobians
from .linearize import OPERATING_ANGLES, LinearModel, ModelKind, linearize, model_bank, zoh
from .mjcf import Geometry, geometry, physics_dt
from .params import PARAMS, Params, model_path

__all__ = ["PARAMS", "Params", "model_path", "f", "jacobians", "N_STATE", "N_INPUT", "ModelKind",
           "OPERATING_ANGLES", "LinearModel", "linearize", "model_bank", "zoh", "Geometry", "geometry",
           "physics_dt"]
