"""Small failure probabilities: subset simulation (Au & Beck 2001) in standard-normal space.

P(F) = P(y > 0) for a response y(u) of the d standard normals u of a flight (the relative
failure margin of one criterion, :func:`nrv_sim.tools.campaign.mc.margins`) is written as a product
of conditional probabilities P(y > b_1) P(y > b_2 | y > b_1) ... with intermediate levels b_k
chosen adaptively as the (1 - p0) quantile of the current samples, so each factor is about p0
(0.1) and is estimated well from a few thousand samples. The samples of each new level are
Markov chains started from the samples above the level, with the conditional-sampling move of
Papaioannou et al. (2015) (a preconditioned Crank-Nicolson proposal u' = rho u + sqrt(1 - rho^2) z,
which leaves the standard normal invariant, accepted when y(u') > b_k: a variant of Au & Beck's
modified Metropolis that needs no component-wise acceptance).

The coefficient of variation follows Au & Beck (2001), Eq. (29)-(31) (the chains' correlation
factor gamma_k estimated from the samples; levels taken as independent); the 95 % interval is
log-normal with that c.o.v. Each Markov step of all chains is one batch of flights, evaluated by
the campaign runner (in-process or on Dask), so the estimate does not depend on the number of
workers. Pure module: no rclpy, no matplotlib.
"""
from __future__ import annotations

import math
from typing import Callable

import numpy as np


def _gamma(ind: np.ndarray, p: float) -> float:
    """Au & Beck Eq. (29): the correlation factor of the level's indicator chains.
    ind: (n_chains, n_steps) booleans (sample above the next level)."""
    nc, ns = ind.shape
    if ns < 2 or p <= 0 or p >= 1:
        return 0.0
    N = nc * ns
    I = ind.astype(float)
    R0 = p * (1 - p)
    g = 0.0
    for k in range(1, ns):
        Rk = (I[:, :ns - k] * I[:, k:]).sum() / (N - k * nc) - p * p
        g += 2 * (1 - k * nc / N) * Rk / R0
    return max(0.0, g)


def subset_simulation(evaluate: Callable[[np.ndarray], np.ndarray], dim: int, n_per_level: int = 2000,
                      p0: float = 0.1, seed: int = 1, max_levels: int = 12, rho: float = 0.8,
                      first: tuple | None = None) -> dict:
    """Estimate P(y(u) > 0), u ~ N(0, I_dim). ``evaluate(U (m, dim)) -> y (m,)`` flies a batch.
    ``first`` = (U0, y0): an already flown plain Monte Carlo sample to start from (shared
    between criteria). Returns p, c.o.v., 95 % interval, levels and the flights flown."""
    ss = np.random.SeedSequence(seed)
    rng = np.random.default_rng(ss)
    N = int(n_per_level)
    nc = max(1, int(round(p0 * N)))
    ns = N // nc
    if first is None:
        U = rng.standard_normal((N, dim))
        y = np.asarray(evaluate(U), float)
        flights = N
    else:
        U, y = np.asarray(first[0], float), np.asarray(first[1], float)
        flights = 0
    p_prod = 1.0
    cov2 = 0.0
    levels = []
    for lev in range(max_levels + 1):
        order = np.argsort(-y, kind="stable")
        b = 0.5 * (y[order[nc - 1]] + y[order[nc]]) if len(y) > nc else y[order[-1]]
        if b >= 0.0 or lev == max_levels:
            pk = float(np.mean(y > 0.0))
            nk = int(np.sum(y > 0.0))
            gam = levels[-1]["gamma_next"] if levels else 0.0
            dk2 = (1 - pk) / (len(y) * pk) * (1 + gam) if pk > 0 else math.inf
            p_prod *= pk
            cov2 += dk2
            levels.append({"level": lev, "threshold": 0.0, "p_conditional": pk, "count": nk, "cov": math.sqrt(dk2)})
            break
        pk = nc / len(y)
        gam = levels[-1]["gamma_next"] if levels else 0.0
        dk2 = (1 - pk) / (len(y) * pk) * (1 + gam)
        p_prod *= pk
        cov2 += dk2
        seeds_u, seeds_y = U[order[:nc]].copy(), y[order[:nc]].copy()
        chains_u = [seeds_u]
        chains_y = [seeds_y]
        cur_u, cur_y = seeds_u, seeds_y
        acc = 0
        for _ in range(1, ns):
            cand = rho * cur_u + math.sqrt(1 - rho * rho) * rng.standard_normal(cur_u.shape)
            yc = np.asarray(evaluate(cand), float)
            flights += len(cand)
            ok = yc > b
            acc += int(ok.sum())
            cur_u = np.where(ok[:, None], cand, cur_u)
            cur_y = np.where(ok, yc, cur_y)
            chains_u.append(cur_u)
            chains_y.append(cur_y)
        U = np.concatenate(chains_u)            # step-major: row s*nc + c is chain c, step s
        y = np.concatenate(chains_y)
        # correlation factor of the next level's estimate, from these chains (Au & Beck Eq. 29)
        order2 = np.sort(y)[::-1]
        b_next = 0.5 * (order2[nc - 1] + order2[nc]) if len(y) > nc else order2[-1]
        thr = min(b_next, 0.0) if b_next < 0 else 0.0
        ind = np.stack(chains_y, axis=1) > thr
        p_next = float(ind.mean())
        levels.append({"level": lev, "threshold": float(b), "p_conditional": pk, "cov": math.sqrt(dk2),
                       "acceptance": acc / max(1, nc * (ns - 1)), "gamma_next": _gamma(ind, p_next)})
    cov = math.sqrt(cov2)
    s = math.sqrt(math.log1p(cov * cov)) if math.isfinite(cov) else math.inf
    ci = (p_prod * math.exp(-1.96 * s), min(1.0, p_prod * math.exp(1.96 * s))) if p_prod > 0 else (0.0, 1.0)
    return {"p": p_prod, "cov": cov, "ci95": list(ci), "levels": levels, "flights": flights,
            "n_per_level": N, "p0": p0, "rho": rho, "method": "subset simulation (Au & Beck 2001)"}
