"""An independent eq. 14 for the tests of the model and the plants: the cart and point-mass pole
derived here from the Lagrangian (not from gsmpc's own formula), its finite-difference Jacobians,
and parameters other than Table 1's (M != m != 1 kg, l != 0.5 m, eta != 10 kg/s, g != 9.81 m/s^2)."""

import numpy as np

from gsmpc.model.params import Params


P = Params(M=2.3, m=0.4, l=0.8, eta=3.7, g=9.5, u_max=60.0)  # every value differs from Table 1 and from 1


def lagrange(X, U, p):
    """Eq. 14 from the Lagrangian of the cart (x) and the point-mass pole at (x - l sin, l cos):
    [[M + m, -m l c], [-m l c, m l^2]] [x_dd, th_dd] = [u - eta x_d - f_M - f_m - m l s th_d^2,
    m g l s + f_m l c] (f_m acts at the pole's centre of mass along -x, f_M on the cart)."""
    _, xd, th, thd = X
    u, fm, fM = U
    s, c = np.sin(th), np.cos(th)
    Mass = np.array([[p.M + p.m, -p.m * p.l * c], [-p.m * p.l * c, p.m * p.l ** 2]])
    rhs = np.array([u - p.eta * xd - fM - fm - p.m * p.l * s * thd ** 2, p.m * p.g * p.l * s + fm * p.l * c])
    xdd, thdd = np.linalg.solve(Mass, rhs)
    return np.array([xd, xdd, thd, thdd])


def points(rng, n):
    X = rng.uniform([-5, -4, -np.pi, -8], [5, 4, np.pi, 8], size=(n, 4))
    U = rng.uniform([-60, -5, -5], [60, 5, 5], size=(n, 3))
    return X, U


def fd_jacobians(X, U, p, h=1e-6):
    A, B = np.zeros((4, 4)), np.zeros((4, 3))
    for k in range(4):
        e = np.zeros(4)
        e[k] = h
        A[:, k] = (lagrange(X + e, U, p) - lagrange(X - e, U, p)) / (2 * h)
    for k in range(3):
        e = np.zeros(3)
        e[k] = h
        B[:, k] = (lagrange(X, U + e, p) - lagrange(X, U - e, p)) / (2 * h)
    return A, B


#: The box of states random_points draws from: [m, m/s, rad, rad/s].
LO = np.array([-50.0, -15.0, -np.pi, -20.0])
HI = -LO


def random_points(rng, n):
    """n states X in [LO, HI] and inputs U = [u, f_m, f_M] (|u| <= 100 N, |f| <= 10 N)."""
    X = rng.uniform(LO, HI, size=(n, 4))
    U = np.column_stack([rng.uniform(-100, 100, n), rng.uniform(-10, 10, n), rng.uniform(-10, 10, n)])
    return X, U
