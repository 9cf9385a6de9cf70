"""The Dormand-Prince 5(4) method as numbers (the role of scipy's ``_ivp/rk.py``): the Butcher
tableau, the embedded error estimate, the 4th-order continuous extension (scipy's ``RK45.P``) and
the step-size controller (safety 0.9, growth limited to [0.2, 5], exponent -1/5). No physics here:
:mod:`.step` runs the stages through the right-hand side."""
from __future__ import annotations

import math

import numpy as np
from numba import njit

from .layout import JIT

# nodes c_i and the stage coefficients a_ij (row i = stage i + 1)
C2, C3, C4, C5 = 1 / 5, 3 / 10, 4 / 5, 8 / 9
A21 = 1 / 5
A31, A32 = 3 / 40, 9 / 40
A41, A42, A43 = 44 / 45, -56 / 15, 32 / 9
A51, A52, A53, A54 = 19372 / 6561, -25360 / 2187, 64448 / 6561, -212 / 729
A61, A62, A63, A64, A65 = 9017 / 3168, -355 / 33, 46732 / 5247, 49 / 176, -5103 / 18656
# the 5th-order weights b_i (= the 7th stage's row: first same as last)
A71, A73, A74, A75, A76 = 35 / 384, 500 / 1113, 125 / 192, -2187 / 6784, 11 / 84
# the error weights e_i = b_i - b*_i (5th minus embedded 4th order)
E1, E3, E4, E5, E6, E7 = 71 / 57600, -71 / 16695, 71 / 1920, -17253 / 339200, 22 / 525, -1 / 40

#: continuous extension (4th order, as scipy's RK45.P): y(t0 + x h) = y0 + h sum_i k_i sum_j P[i, j] x^(j+1)
DENSE_P = np.array([
    [1.0, -8048581381 / 2820520608, 8663915743 / 2820520608, -12715105075 / 11282082432], [0.0, 0.0, 0.0, 0.0], [0.0, 131558114200 / 32700410799, -68118460800 / 10900136933, 87487479700 / 32700410799], [0.0, -1754552775 / 470086768, 14199869525 / 1410260304, -10690763975 / 1880347072], [0.0, 127303824393 / 49829197408, -318862633887 / 49829197408, 701980252875 / 199316789632], [0.0, -282668133 / 205662961, 2019193451 / 616988883, -1453857185 / 822651844], [0.0, 40617522 / 29380423, -110615467 / 29380423, 69997945 / 29380423], ])

#: the same tableau as arrays (for checks and readers; the compiled code uses the scalars above)
TABLEAU_C = np.array([0.0, C2, C3, C4, C5, 1.0, 1.0])
TABLEAU_A = np.array([
    [0, 0, 0, 0, 0, 0],
    [A21, 0, 0, 0, 0, 0],
    [A31, A32, 0, 0, 0, 0],
    [A41, A42, A43, 0, 0, 0],
    [A51, A52, A53, A54, 0, 0],
    [A61, A62, A63, A64, A65, 0],
    [A71, 0.0, A73, A74, A75, A76],
], dtype=float)
TABLEAU_B = np.array([A71, 0.0, A73, A74, A75, A76, 0.0])
TABLEAU_E = np.array([E1, 0.0, E3, E4, E5, E6, E7])

#: step-size controller: safety factor, growth limits, error exponent (-1 / (order + 1))
SAFETY, MIN_FACTOR, MAX_FACTOR, ERROR_EXPONENT = 0.9, 0.2, 5.0, -0.2


@njit(inline="always", **JIT)
def dense(y0, hh, k, x, yq):
    """The step's continuous extension at the fraction x of the step (0 <= x <= 1) into yq."""
    x2 = x * x
    x3 = x2 * x
    x4 = x3 * x
    for s in range(4):
        acc = 0.0
        for r in range(7):
            if r != 1:
                acc += k[r, s] * (DENSE_P[r, 0] * x + DENSE_P[r, 1] * x2 + DENSE_P[r, 2] * x3 + DENSE_P[r, 3] * x4)
        yq[s] = y0[s] + hh * acc


@njit(inline="always", **JIT)
def error_norm(err, y0, y1, atol, rtol):
    """RMS of the error estimate scaled by atol + rtol * max(|y0|, |y1|) (the step is accepted at <= 1)."""
    acc = 0.0
    for s in range(4):
        sc = atol[s] + rtol * max(abs(y0[s]), abs(y1[s]))
        e = err[s] / sc
        acc += e * e
    return math.sqrt(acc / 4.0)


@njit(inline="always", **JIT)
def step_factor(en, ok):
    """The next step's length over this one's for the error norm en (never growing after a rejection)."""
    fac = SAFETY * (en if en > 0 else 1e-10) ** ERROR_EXPONENT
    fac = min(max(fac, MIN_FACTOR), MAX_FACTOR)
    return fac if ok else min(fac, SAFETY)
