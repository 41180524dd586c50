"""gsmpc: gain-scheduled model predictive control of a cart-inverted pendulum (He et al., 2023)."""

from .params import PARAMS, Params, model_path

__all__ = ["PARAMS", "Params", "model_path", "__version__"]
__version__ = "0.1.0"
