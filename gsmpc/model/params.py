"""Plant parameters of the cart-inverted pendulum (paper Table 1) and the path of its MJCF model."""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, fields, replace
from importlib import resources
from pathlib import Path

__all__ = ["Params", "PARAMS", "model_path"]


@dataclass(frozen=True)
class Params:
    """Physical constants of the CIPS, paper Table 1.

    =========  =====================================================  ======  =======
    field      meaning                                                unit    default
    =========  =====================================================  ======  =======
    M          cart mass                                              kg      1.0
    m          pole mass, concentrated at its centre of mass          kg      1.0
    l          pivot to pole centre of mass (the pole is 2l long)     m       0.5
    eta        viscous cart friction, f = eta * x_dot                 kg/s    10.0
    g          gravitational acceleration                             m/s^2   9.81
    u_max      bound on the driving force, |u| <= u_max               N       100.0
    =========  =====================================================  ======  =======

    The pole is a point mass: its inertia about the pivot is m*l**2 (paper eq. 2).
    ``models/cips.xml`` encodes the same numbers; ``tests/model/test_params.py`` proves they agree.
    """

    M: float = 1.0  # [kg]
    m: float = 1.0  # [kg]
    l: float = 0.5  # [m]
    eta: float = 10.0  # [kg/s]
    g: float = 9.81  # [m/s^2]
    u_max: float = 100.0  # [N]

    def __post_init__(self) -> None:
        for name in ("M", "m", "l", "eta", "g", "u_max"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ValueError(f"Params.{name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"Params.{name} must be finite, got {value!r}")
            if name in ("eta", "g"):
                if not value >= 0:
                    raise ValueError(f"Params.{name} must be >= 0, got {value!r}")
            elif not value > 0:
                raise ValueError(f"Params.{name} must be > 0, got {value!r}")
            object.__setattr__(self, name, float(value))

    def replace(self, **changes) -> "Params":
        """A copy with some parameters changed (validated again); unknown names raise."""
        unknown = sorted(set(changes) - {f.name for f in fields(self)})
        if unknown:
            raise ValueError(f"unknown plant parameter(s) {unknown}; valid: M, m, l, eta, g, u_max")
        return replace(self, **changes)


PARAMS = Params()


def model_path() -> Path:
    """Path of ``cips.xml``: inside the installed package, else the checkout's ``models/``.

    A wheel carries the file as ``gsmpc/models/cips.xml`` (pyproject's force-include); a
    checkout or an editable install reads the one source copy in ``models/``.
    """
    packaged = resources.files("gsmpc").joinpath("models").joinpath("cips.xml")
    if packaged.is_file():
        return Path(str(packaged))
    checkout = Path(__file__).resolve().parents[2] / "models" / "cips.xml"
    if checkout.is_file():
        return checkout
    raise FileNotFoundError(
        f"cips.xml not found: looked in the package ({packaged}) and the checkout ({checkout})"
    )
