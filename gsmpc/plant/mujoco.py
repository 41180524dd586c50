"""The MuJoCo plant: models/cips.xml stepped by MuJoCo, addressed by names; f_m, f_M via xfrc_applied."""

from __future__ import annotations

import mujoco
import numpy as np

from ..model.params import PARAMS, Params, model_path

__all__ = ["MujocoPlant"]


class MujocoPlant:
    """The MJCF model stepped by MuJoCo; f_m, f_M enter through ``xfrc_applied`` by body name."""

    def __init__(self, params: Params = PARAMS, path=None):
        self.model = mujoco.MjModel.from_xml_path(str(path or model_path()))
        self.params = params
        if params != PARAMS:
            self._apply_params(params)
        # A diverging state must stay visible: MuJoCo would reset it to qpos0 with one warning
        # line, and the run would go on from rest as if nothing had happened. The loop stops a
        # case whose state is no longer finite (gsmpc.study.loop, DIVERGED_STATE).
        self.model.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_AUTORESET)
        self.data = mujoco.MjData(self.model)
        self.dt = float(self.model.opt.timestep)
        self._slider = self.model.joint("slider")
        self._hinge = self.model.joint("hinge")
        self._qx, self._qth = int(self._slider.qposadr[0]), int(self._hinge.qposadr[0])
        self._vx, self._vth = int(self._slider.dofadr[0]), int(self._hinge.dofadr[0])
        self._act = int(self.model.actuator("force").id)
        self._pole = int(self.model.body("pole").id)
        self._cart = int(self.model.body("cart").id)
        self.reset(np.zeros(4))

    def _apply_params(self, p: Params) -> None:
        """Write Table-1 parameters into the compiled model by name: masses, the pole's centre
        of mass (and its drawing), the slider's damping, gravity and the force range."""
        m = self.model
        cart, pole = m.body("cart"), m.body("pole")
        cart.mass[0], pole.mass[0] = p.M, p.m
        pole.ipos[:] = (0.0, 0.0, p.l)
        m.joint("slider").damping[0] = p.eta
        m.opt.gravity[:] = (0.0, 0.0, -p.g)
        m.actuator("force").ctrlrange[:] = (-p.u_max, p.u_max)
        rod, bob = m.geom("pole"), m.geom("bob")
        rod.pos[:] = (0.0, 0.0, p.l)
        rod.size[1] = p.l  # capsule half-length: the pole runs from the pivot to 2 l
        bob.pos[:] = (0.0, 0.0, p.l)

    def reset(self, X0) -> np.ndarray:
        mujoco.mj_resetData(self.model, self.data)
        self.set_state(X0)
        mujoco.mj_forward(self.model, self.data)
        return self.state

    def set_state(self, X) -> None:
        x, xd, th, thd = np.asarray(X, dtype=float)
        self.data.qpos[self._qx], self.data.qpos[self._qth] = x, th
        self.data.qvel[self._vx], self.data.qvel[self._vth] = xd, thd

    def apply(self, u: float, f_m: float, f_M: float) -> None:
        """Write the control and the disturbances into MjData (docs/conventions.md §4)."""
        self.data.ctrl[self._act] = u
        self.data.xfrc_applied[self._pole, 0] = -f_m
        self.data.xfrc_applied[self._cart, 0] = -f_M

    def step(self, u: float, f_m: float = 0.0, f_M: float = 0.0) -> np.ndarray:
        self.apply(u, f_m, f_M)
        mujoco.mj_step(self.model, self.data)
        return self.state

    def hold(self, u: float, runs: list[tuple[int, float, float]]) -> None:
        """u held over the runs; each run of constant disturbances is one mj_step(nstep=n) call,
        so a zero or held disturbance costs no Python per physics step."""
        m, d, xfrc, pole, cart = self.model, self.data, self.data.xfrc_applied, self._pole, self._cart
        d.ctrl[self._act] = u
        for n, f_m, f_M in runs:
            xfrc[pole, 0] = -f_m
            xfrc[cart, 0] = -f_M
            mujoco.mj_step(m, d, n)

    def accelerations(self, X, U) -> np.ndarray:
        """[x_ddot, theta_ddot] from mj_forward at state X and inputs U = [u, f_m, f_M]."""
        self.set_state(X)
        self.apply(*U)
        mujoco.mj_forward(self.model, self.data)
        return np.array([self.data.qacc[self._vx], self.data.qacc[self._vth]])

    @property
    def state(self) -> np.ndarray:
        q, v = self.data.qpos, self.data.qvel
        return np.array([q[self._qx], v[self._vx], q[self._qth], v[self._vth]])


