"""State estimators between the sensors and the controllers, with constant input disturbances.

Every estimator turns a sensor reading y (``gsmpc.plant.sensors``) and the input applied over the
last control period into an ``Estimate``: the state X = [x, x_dot, theta, theta_dot] and, for the
filters, the constant input disturbances d = [d_cart, d_pole] [N] (signed like f_M and f_m: > 0
pushes along -x). A controller with ``USES_DISTURBANCE`` predicts with d, which makes it
offset-free (``gsmpc.control.mpc``).

``ESTIMATORS`` (the CLI's ``--estimator``):

- ``none``: today's loop, the controller sees the reading itself (the sensor must read the full
  state); no disturbance estimate.
- ``kalman``: a Kalman filter on the scheduled linear models of the controller (the same bank,
  the same nearest-angle rule), each with its steady-state gain from the discrete Riccati
  equation; the model augmented with d constant. Because the filter and the MPC predict with the
  same model, whatever that model gets wrong at rest ends in d and the cart rests on target.
- ``ekf``: an extended Kalman filter on eq. 14 (RK4 prediction, the analytic Jacobians), the same
  augmentation.

A sensor delay of n control periods is compensated: the filter estimates the state the reading
is of (n periods old) and predicts it forward through the n inputs applied since.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import asdict, dataclass
from typing import ClassVar, NamedTuple

import numpy as np
import scipy.linalg as sla

from ..model.fields import Field
from ..model.dynamics import f, jacobians
from ..model.linearize import OPERATING_ANGLES, ModelKind, model_bank, zoh_series
from ..model.params import PARAMS, Params
from ..plant.sensors import SensorSettings
from ..registry import Entry, Registry
from .mpc import DISTURBANCE_COLUMNS
from .affine import affine_function, correction_function, filter_function
from .schedule import NearestPoint, nearest_index

__all__ = ["Estimate", "EstimatorSettings", "Estimator", "ExactState", "ScheduledKalman", "ExtendedKalman",
           "ESTIMATORS", "DEFAULT_ESTIMATOR", "make_estimator", "MEASURE_FIELDS", "ESTIMATE_FIELDS",
           "augmented", "steady_state_gain", "taylor_expm", "EXPM_TERMS"]

N_AUG = 6  # [x, x_dot, theta, theta_dot, d_cart, d_pole]

#: What the loop logs of the reading (when the sensor is not exact) ...
MEASURE_FIELDS: tuple[Field, ...] = (
    Field("x_meas", "m", "number", "cart position as the sensor read it (quantized, noisy, delayed)"),
    Field("theta_meas", "rad", "number", "pole angle as the sensor read it (quantized, noisy, delayed)"),
)
#: ... and of the estimate (when an estimator runs).
ESTIMATE_FIELDS: tuple[Field, ...] = (
    Field("x_hat", "m", "number", "estimated cart position (what the controller sees)"),
    Field("x_dot_hat", "m/s", "number", "estimated cart velocity"),
    Field("theta_hat", "rad", "number", "estimated pole angle"),
    Field("theta_dot_hat", "rad/s", "number", "estimated pole angular velocity"),
    Field("d_cart_hat", "N", "number", "estimated constant disturbance on the cart (like f_M, > 0 along -x)"),
    Field("d_pole_hat", "N", "number", "estimated constant disturbance on the pole (like f_m, > 0 along -x)"),
)
ESTIMATE_KEYS = tuple(f.name for f in ESTIMATE_FIELDS)  # in z's order: X, then d


class Estimate(NamedTuple):
    X: np.ndarray  # [x, x_dot, theta, theta_dot] [m, m/s, rad, rad/s]
    d: np.ndarray | None  # [d_cart, d_pole] [N]; None: not estimated


@dataclass(frozen=True)
class EstimatorSettings:
    """The filters' covariances, as standard deviations per control period (the paper has no
    estimator; every value is ours, with its reason).

    ================  ========  ===============================================================
    setting           default   reason
    ================  ========  ===============================================================
    q_position        1e-5      [m, rad] per period: the positions integrate the velocities
                                exactly; a floor keeps the covariance positive definite
    q_velocity        1e-3      [m/s, rad/s] per period: what eq. 14 misses of MuJoCo's plant
                                and a scheduled linear model between its points
    w_cart            0.3       [N] white force on the cart, one sample per period, beside the
                                constant d_cart (the default cart noise has sigma 1 N, docs/conventions.md §5)
    q_d_cart          0.1       [N] per period, a random walk of d_cart: 5 N/s RMS, a push is
                                taken up within about 0.3 s
    w_pole            2.0       [N] white force on the pole: large, so that the pole's
                                innovations are mostly taken for noise. A wrong d_pole moves
                                the MPC's rest angle theta_s = -d_pole / (m g) for the whole
                                horizon: fed the paper's pole noise directly (w_pole ~ 0) RMS
                                theta rose from 0.58 to 1.0 deg, over the study's 1 deg
    q_d_pole          0.03      [N] per period, a random walk of d_pole: slow enough for the
                                noise, fast enough that the paper's 2 N pulse is recovered from
                                in time (0.01 is not: 6.5 s > 5 s)
                                The four were chosen on gauss_xd1 B-D (exact sensor) and
                                pulse_xd1_encoders A-D; docs/estimation.md gives the trials.
    r_floor           1e-6      [m, rad, m/s, rad/s]: an exact reading is still trusted only to
                                1 micro-unit, so R > 0 and the Riccati equation is regular;
                                far below any encoder's count
    ekf_substeps      2         RK4 steps per control period in the EKF's prediction (10 ms:
                                the plant's fastest mode, 10 1/s, times 0.01 s stays well
                                inside RK4's accurate range)
    ================  ========  ===============================================================
    """

    q_position: float = 1e-5  # [m, rad]
    q_velocity: float = 1e-3  # [m/s, rad/s]
    w_cart: float = 0.3  # [N]
    q_d_cart: float = 0.1  # [N]
    w_pole: float = 2.0  # [N]
    q_d_pole: float = 0.03  # [N]
    r_floor: float = 1e-6
    ekf_substeps: int = 2

    def __post_init__(self) -> None:
        for name in ("q_position", "q_velocity", "w_cart", "w_pole", "q_d_cart", "q_d_pole", "r_floor"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"EstimatorSettings.{name} must be a finite number > 0, got {v!r}")
        if not (isinstance(self.ekf_substeps, int) and self.ekf_substeps >= 1):
            raise ValueError(f"EstimatorSettings.ekf_substeps must be an integer >= 1, got {self.ekf_substeps!r}")

    def Q(self, Bdist) -> np.ndarray:
        """Process noise covariance of the augmented state, per control period: the floors, the
        white forces through the disturbance columns Bdist (4 x 2) of the model, the random walk
        of d."""
        s = [self.q_position, self.q_velocity, self.q_position, self.q_velocity, self.q_d_cart, self.q_d_pole]
        Q = np.diag(np.square(s))
        G = np.asarray(Bdist, dtype=float)
        Q[:4, :4] += G @ np.diag([self.w_cart ** 2, self.w_pole ** 2]) @ G.T
        return Q

    def R(self, sensor: SensorSettings) -> np.ndarray:
        """Measurement noise covariance of the sensor's reading: its noise and quantization, and
        the floor."""
        return np.diag(sensor.variances() + self.r_floor ** 2)


def augmented(Ad, Bd, cd) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Aa, Ba, ca) of z = [X, d]: X+ = Ad X + Bu u + Bdist d + cd, d+ = d."""
    Aa = np.eye(N_AUG)
    Aa[:4, :4] = Ad
    Aa[:4, 4:] = Bd[:, DISTURBANCE_COLUMNS]
    Ba = np.zeros(N_AUG)
    Ba[:4] = Bd[:, 0]
    ca = np.zeros(N_AUG)
    ca[:4] = cd
    return Aa, Ba, ca


def steady_state_gain(A, C, Q, R) -> tuple[np.ndarray, np.ndarray]:
    """(L, P): the Kalman filter's steady-state gain (measurement update, x += L (y - C x)) and
    its a-priori error covariance P, the solution of the filter's discrete Riccati equation."""
    P = sla.solve_discrete_are(A.T, C.T, Q, R)
    L = P @ C.T @ np.linalg.inv(C @ P @ C.T + R)
    return L, P


#: Terms of the series e^M = sum M^k / k! for the EKF's transition matrix, M = A Ts. On this
#: plant ||A Ts|| < 1 at Ts = 0.02 s, so 9 terms leave < 1e-6 of relative error; and the series is
#: 100x cheaper than scipy's expm per step (whose Pade solve ran 20 ms per call on a loaded box).
EXPM_TERMS = 9


def taylor_expm(M) -> np.ndarray:
    """e^M by its truncated series (EXPM_TERMS terms): for the small ||M|| of one period."""
    return zoh_series(M, np.zeros((len(M), 0)), 1.0, EXPM_TERMS)[0]


class Estimator:
    """Base of the estimators: the delay line of inputs, the first reading, the row it logs.

    Subclasses give ``filter(z, y, u)`` (one period: predict with u, then correct with y) and
    ``predict(z, u)`` (the mean only, for the delay's forward prediction)."""

    ESTIMATES_DISTURBANCE: ClassVar[bool] = True

    def __init__(self, sensor: SensorSettings, Ts: float, settings: EstimatorSettings = EstimatorSettings()):
        self.sensor, self.Ts, self.settings = sensor, float(Ts), settings
        self.n_delay = sensor.delay_steps(Ts)
        self.idx = list(sensor.indices)
        self.C = np.eye(N_AUG)[self.idx]
        self.R = settings.R(sensor)
        self.exact = sensor.exact  # once: the property compares against a new SensorSettings
        self.fields = (() if self.exact else MEASURE_FIELDS) + ESTIMATE_FIELDS
        self._theta = sensor.measure.index("theta")  # where theta is in a reading
        self.reset()

    def reset(self) -> None:
        """A new run: the next reading is the first."""
        self.z: np.ndarray | None = None  # estimate of the state the readings are of
        self._inputs: deque = deque([0.0] * self.n_delay, maxlen=self.n_delay + 1)

    def update(self, y, u_last: float) -> Estimate:
        """The estimate now, from this step's reading y and the input held over the last period."""
        if not self.n_delay and self.z is not None:  # no delay line: one period of the filter
            z = self.z = self.filter(self.z, y, u_last)
            return Estimate(z[:4], z[4:])
        inputs = self._inputs
        inputs.append(float(u_last))
        if self.z is None:  # the first reading: positions (and velocities if read), d = 0
            z = np.zeros(N_AUG)
            z[self.idx] = y
            self.z = z
            self.start()
        else:
            self.z = self.filter(self.z, np.asarray(y, dtype=float), inputs[0])
        z = self.z
        for u in list(inputs)[1:]:  # the delay: from the reading's time to now
            z = self.predict(z, u)
        return Estimate(z[:4], z[4:])

    def start(self) -> None:
        """Called at the first reading (a filter sets its covariance here)."""

    def filter(self, z, y, u) -> np.ndarray:
        raise NotImplementedError

    def predict(self, z, u) -> np.ndarray:
        raise NotImplementedError

    def row(self, y, est: Estimate) -> dict:
        """This step's logged values (``fields``)."""
        out = {} if self.exact else {"x_meas": y[0], "theta_meas": y[self._theta]}
        out.update(zip(ESTIMATE_KEYS, est.X.tolist() + est.d.tolist()))
        return out

    def info(self) -> dict:
        return {"estimator.sensor": self.sensor.as_dict(), **{f"estimator.{k}": v for k, v in asdict(self.settings).items()}}


class ExactState(Estimator):
    """No estimator: the controller sees the reading itself, as in the paper (which must then
    be the full state)."""

    ESTIMATES_DISTURBANCE = False

    def __init__(self, sensor: SensorSettings, Ts: float, settings: EstimatorSettings = EstimatorSettings(),
                 **_):
        if not sensor.full:
            raise ValueError(f"--estimator none hands the reading to the controller, which needs the full state; "
                             f"this sensor measures only {list(sensor.measure)}: use an estimator "
                             f"({', '.join(k for k in ESTIMATORS if k != 'none')})")
        self.sensor, self.Ts, self.settings = sensor, float(Ts), settings
        self.exact = sensor.exact
        self.fields = () if self.exact else MEASURE_FIELDS

    def reset(self) -> None:
        pass

    def update(self, y, u_last: float) -> Estimate:
        return Estimate(y, None)

    def row(self, y, est: Estimate) -> dict:
        return {} if self.exact else {"x_meas": y[0], "theta_meas": y[2]}

    def info(self) -> dict:
        return {} if self.sensor.exact else {"estimator.sensor": self.sensor.as_dict()}


class ScheduledKalman(Estimator):
    """Kalman filter on the controller's scheduled models, each with its steady-state gain; the
    model and gain of the operating angle nearest the estimated theta predict and correct.

    The step runs on Python floats through maps generated once at construction
    (``gsmpc.control.affine``): the prediction [Aa | Ba] [z; u] + ca and the correction
    z + L (y - C z) of each operating point. ``models`` and ``gains`` keep the
    matrices they are made of."""

    def __init__(self, sensor: SensorSettings, Ts: float, settings: EstimatorSettings = EstimatorSettings(),
                 params: Params = PARAMS, model: ModelKind | str = ModelKind.AFFINE, angles=OPERATING_ANGLES):
        super().__init__(sensor, Ts, settings)
        self.points = np.asarray(angles, dtype=float)
        bank = model_bank(Ts, model, self.points, params)
        self.models = [augmented(m.Ad, m.Bd, m.cd) for m in bank]
        self.Qs = [settings.Q(m.Bd[:, DISTURBANCE_COLUMNS]) for m in bank]
        self.gains = [steady_state_gain(Aa, self.C, Q, self.R) for (Aa, _, _), Q in zip(self.models, self.Qs)]
        self.nearest = NearestPoint(self.points)
        self._predictions = [affine_function(np.column_stack([Aa, Ba]), ca, "predict") for Aa, Ba, ca in self.models]
        self._corrections = [correction_function(L, self.idx) for L, _ in self.gains]
        # Each point's prediction and its own correction in one call, for a prediction that stays
        # in the point's region (away from its midpoints by REGION_MARGIN; else the two steps).
        mids = self.nearest.mids
        edges = [-math.inf] + [m_ + REGION_MARGIN for m_ in mids], [m_ - REGION_MARGIN for m_ in mids] + [math.inf]
        self._filters = [filter_function(np.column_stack([Aa, Ba]), ca, L, self.idx, 2, (lo, hi), "filter")
                         for (Aa, Ba, ca), (L, _), lo, hi in zip(self.models, self.gains, *edges)]

    def active(self, z) -> int:
        return nearest_index(z[2], self.points)

    def _predict(self, z, u: float) -> tuple:
        return self._predictions[self.nearest(z[2])](*z, u)

    def _filter(self, z, y, u: float) -> tuple:
        near = self.nearest
        zp = self._predictions[near(z[2])](*z, u)
        return self._corrections[near(zp[2])](*zp, *y)

    def predict(self, z, u) -> np.ndarray:
        return np.array(self._predict(_floats(z), float(u)))

    def filter(self, z, y, u) -> np.ndarray:
        return np.array(self._filter(_floats(z), _floats(y), float(u)))

    def update(self, y, u_last: float) -> Estimate:
        zl = self._zl
        if zl is None or self.n_delay:  # the first reading and the delay line: the general path
            return Estimator.update(self, y, u_last)
        yl = y.tolist() if type(y) is np.ndarray else _floats(y)
        u = float(u_last)
        new = self._filters[self.nearest(zl[2])](*zl, u, *yl)
        if new is None:  # the prediction left its point's region: predict, then correct apart
            new = self._filter(zl, yl, u)
        self._zl = new
        est = self._last = Estimate(np.array(new[:4]), np.array(new[4:]))
        return est

    def row(self, y, est: Estimate) -> dict:
        if est is not self._last:  # not this step's: the general row
            return Estimator.row(self, y, est)
        if self.exact:  # the same floats, without indexing the arrays
            return dict(zip(ESTIMATE_KEYS, self._zl))
        out = {"x_meas": float(y[0]), "theta_meas": float(y[self._theta])}
        out.update(zip(ESTIMATE_KEYS, self._zl))
        return out

    @property
    def z(self):
        """The estimate of the state the readings are of, [X, d] (a new array: the filter keeps
        it as floats, ``_zl``)."""
        return None if self._zl is None else np.array(self._zl)

    @z.setter
    def z(self, value) -> None:
        self._zl = None if value is None else tuple(_floats(value))
        self._last = None


#: [rad] How far inside its region (between the midpoints of the operating angles) a prediction
#: must be for the fused step (``filter_function``): far above the midpoints' rounding (1e-16),
#: where a tie is decided by ``NearestPoint``, and far below any angle that matters.
REGION_MARGIN = 1e-9


def _floats(v) -> list[float]:
    """A vector as a list of Python floats (NumPy scalars make the generated maps 3x slower)."""
    return v.tolist() if isinstance(v, np.ndarray) else [float(a) for a in v]


class ExtendedKalman(Estimator):
    """Extended Kalman filter on eq. 14 with the constant input disturbances as states.

    ``compiled`` (default: when Numba is installed, the ``fast`` extra) runs the step as one
    compiled function (``gsmpc.control.ekf_kernel``); else, and as the reference, the NumPy
    path below. The two agree to rounding."""

    def __init__(self, sensor: SensorSettings, Ts: float, settings: EstimatorSettings = EstimatorSettings(),
                 params: Params = PARAMS, compiled: bool | None = None, **_):
        from . import ekf_kernel

        self.params = params
        self.compiled = ekf_kernel.available() if compiled is None else bool(compiled)
        if self.compiled and not ekf_kernel.available():
            raise ValueError("the compiled EKF needs Numba: pip install \".[fast]\"")
        self._kernel = ekf_kernel.ekf_step if self.compiled else None
        super().__init__(sensor, Ts, settings)
        self._idx = np.asarray(self.idx, dtype=np.int64)
        self._phys = np.array([params.M, params.m, params.l, params.eta, params.g])
        self._P_next = np.empty((N_AUG, N_AUG))  # the compiled step writes the next P here
        # The initial covariance: the steady state of the linear filter at theta = 0.
        (m0,) = model_bank(Ts, ModelKind.AFFINE, [0.0], params)
        self.Q = settings.Q(m0.Bd[:, DISTURBANCE_COLUMNS])  # the white forces as at theta = 0
        _, self.P0 = steady_state_gain(augmented(m0.Ad, m0.Bd, m0.cd)[0], self.C, self.Q, self.R)

    def start(self) -> None:
        self.P = self.P0.copy()

    def _U(self, z, u) -> np.ndarray:
        return np.array([u, z[5], z[4]])  # [u, f_m, f_M]: d_pole acts like f_m, d_cart like f_M

    def predict(self, z, u) -> np.ndarray:
        X, U, p = z[:4], self._U(z, u), self.params
        n = self.settings.ekf_substeps
        h = self.Ts / n
        for _ in range(n):
            k1 = f(X, U, p)
            k2 = f(X + 0.5 * h * k1, U, p)
            k3 = f(X + 0.5 * h * k2, U, p)
            k4 = f(X + h * k3, U, p)
            X = X + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return np.concatenate([X, z[4:]])

    def transition(self, z, u) -> np.ndarray:
        """The Jacobian of one period's prediction at z: the continuous Jacobian, held."""
        A, B = jacobians(z[:4], self._U(z, u), self.params)
        Ac = np.zeros((N_AUG, N_AUG))
        Ac[:4, :4] = A
        Ac[:4, 4:] = B[:, DISTURBANCE_COLUMNS]
        return taylor_expm(Ac * self.Ts)

    def filter(self, z, y, u) -> np.ndarray:
        if self._kernel is not None:
            z_next, P_next = np.empty(N_AUG), self._P_next
            self._kernel(np.asarray(z, dtype=float), self.P, np.asarray(y, dtype=float), float(u), self._idx,
                         self.Q, self.R, self._phys, self.Ts, self.settings.ekf_substeps, EXPM_TERMS, z_next, P_next)
            self.P, self._P_next = P_next, self.P
            return z_next
        F = self.transition(z, u)
        z = self.predict(z, u)
        P = F @ self.P @ F.T + self.Q
        C, R = self.C, self.R
        K = np.linalg.solve(C @ P @ C.T + R, C @ P).T
        IKC = np.eye(N_AUG) - K @ C
        self.P = IKC @ P @ IKC.T + K @ R @ K.T  # Joseph form: stays symmetric positive definite
        return z + K @ (y - z[self.idx])


#: name -> Entry("module:class", one line of help): the CLI's --estimator choices.
ESTIMATORS: Registry[Entry] = Registry("estimator", {
    "none": Entry(f"{__name__}:ExactState", "the controller sees the sensor's reading (today's exact state)"),
    "kalman": Entry(f"{__name__}:ScheduledKalman",
                    "Kalman filter on the scheduled models + input disturbances (gsmpc's default)"),
    "ekf": Entry(f"{__name__}:ExtendedKalman",
                 "extended Kalman filter on eq. 14 + input disturbances (tracking's default)"),
})

#: The shipped default (docs/estimation.md: the comparison behind it).
DEFAULT_ESTIMATOR = "kalman"


def make_estimator(name: str, sensor: SensorSettings = SensorSettings(), Ts: float = 0.02,
                   params: Params = PARAMS, model: ModelKind | str = ModelKind.AFFINE,
                   settings: EstimatorSettings = EstimatorSettings()) -> Estimator:
    """The estimator registered as ``name`` for a sensor, the controller's Ts [s] and model."""
    cls = ESTIMATORS.load(name)
    return cls(sensor, Ts, settings, params=params, model=model)
