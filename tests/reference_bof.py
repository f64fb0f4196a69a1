"""Slow float64 reference of the Bayesian Occupancy Filter, written straight from the paper.

Explicit loops over cells, velocity hypotheses and antecedents; used only by the tests on
small grids. Nothing here is shared with ``bvm.filter``.

Eq. (5): alpha_c(o, v_k) = sum_{A_C, O^-1} P(A_C) P(v_k | A_C) P(C | v_k A_C) P(O^-1 | A_C) P(o | O^-1)
with P(A_C) = 1/7, P(C | v_k A_C) = 1 only for the antecedent a_k = c - v_k, P(v_k | a) and
P(O^-1 | a) the previous marginals of the antecedent (or, with prediction="joint", the joint
P(O^-1, v_k | a)), P(o | o') = 1 - eps if o = o' else eps, velocity noise (1 - eps_v) P + eps_v pi_k
with the velocity prior pi = (p_still, (1 - p_still) / 6, ...) (uniform: p_still = 1/7), which an
antecedent outside the grid also takes (with P(O = 1) = outside_prior), as does the decay's prior.
Eqs. (6)-(8): beta = prod_i P(Z_i | o) alpha, normalised over the 14 values of the cell.
"""

from __future__ import annotations

import math

import numpy as np

# (d_rho, d_theta, d_phi) in cells per step, state order.
VELS = [(0, 0, 0), (1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1)]


def predict_ref(state, shape, wraps, *, eps, eps_v, outside_prior, decay=0.0, prior_occupancy=0.5,
                prediction="marginal", p_still=1.0 / 7.0):
    R, T, P = shape
    pi = [p_still] + [(1.0 - p_still) / 6.0] * 6
    s = np.asarray(state, dtype=np.float64)
    out = np.zeros_like(s)
    for i in range(R):
        for j in range(T):
            for k in range(P):
                alpha = np.zeros((2, 7))
                for v, (dr, dt, dp) in enumerate(VELS):
                    ai, aj, ak = i - dr, j - dt, k - dp
                    if wraps:
                        aj %= T
                    inside = 0 <= ai < R and 0 <= aj < T and 0 <= ak < P
                    if inside:
                        p_occ = [sum(s[0, w, ai, aj, ak] for w in range(7)),
                                 sum(s[1, w, ai, aj, ak] for w in range(7))]
                        p_vel = s[0, v, ai, aj, ak] + s[1, v, ai, aj, ak]
                        p_joint = [s[0, v, ai, aj, ak], s[1, v, ai, aj, ak]]
                    else:
                        p_occ = [1.0 - outside_prior, outside_prior]
                        p_vel = pi[v]
                        p_joint = [p_occ[0] * pi[v], p_occ[1] * pi[v]]
                    for o in (0, 1):
                        for o_prev in (0, 1):
                            trans = (1.0 - eps) if o == o_prev else eps
                            if prediction == "marginal":
                                term = ((1.0 - eps_v) * p_vel + eps_v * pi[v]) * p_occ[o_prev]
                            else:
                                term = (1.0 - eps_v) * p_joint[o_prev] + eps_v * pi[v] * p_occ[o_prev]
                            alpha[o, v] += (1.0 / 7.0) * term * trans
                alpha /= alpha.sum()
                if decay > 0:
                    prior = np.array([[(1.0 - prior_occupancy) * x for x in pi], [prior_occupancy * x for x in pi]])
                    alpha = (1.0 - decay) * alpha + decay * prior
                out[:, :, i, j, k] = alpha
    return out


def update_ref(state, likelihoods, *, floor=1e-6):
    s = np.asarray(state, dtype=np.float64)
    out = np.zeros_like(s)
    _, _, R, T, P = s.shape
    for i in range(R):
        for j in range(T):
            for k in range(P):
                lik = [1.0, 1.0]
                for L in likelihoods:
                    pair = [float(L[0, i, j, k]), float(L[1, i, j, k])]
                    m = max(pair)
                    lik = [lik[0] * pair[0] / m, lik[1] * pair[1] / m]
                m = max(lik)
                lik = [max(lik[0] / m, floor), max(lik[1] / m, floor)]
                beta = np.array([[lik[o] * s[o, v, i, j, k] for v in range(7)] for o in (0, 1)])
                out[:, :, i, j, k] = beta / beta.sum()
    return out


def entropy_ref(state):
    s = np.asarray(state, dtype=np.float64)
    _, _, R, T, P = s.shape
    H = np.zeros((R, T, P))
    for idx in np.ndindex(R, T, P):
        H[idx] = -sum(p * math.log(p) for p in s[(slice(None), slice(None), *idx)].ravel())
    return H


def kl_ref(new, old):
    p = np.asarray(new, dtype=np.float64)
    q = np.asarray(old, dtype=np.float64)
    _, _, R, T, P = p.shape
    D = np.zeros((R, T, P))
    for idx in np.ndindex(R, T, P):
        sl = (slice(None), slice(None), *idx)
        D[idx] = sum(a * math.log(a / b) for a, b in zip(p[sl].ravel(), q[sl].ravel()))
    return D


def gradient_ref(H, wraps):
    R, T, P = H.shape
    g = np.zeros((3, R, T, P))
    for i, j, k in np.ndindex(R, T, P):
        g[0, i, j, k] = H[i, j, k] - H[i - 1, j, k] if i > 0 else 0.0
        if j > 0 or wraps:
            g[1, i, j, k] = H[i, j, k] - H[i, (j - 1) % T, k]
        g[2, i, j, k] = H[i, j, k] - H[i, j, k - 1] if k > 0 else 0.0
    return g


def random_state(rng, shape):
    s = rng.uniform(0.01, 1.0, size=(2, 7, *shape))
    s /= s.sum(axis=(0, 1), keepdims=True)
    return s.astype(np.float32)


def random_likelihood(rng, shape):
    L = rng.uniform(0.0, 1.0, size=(2, *shape))
    L[:, rng.random(shape) < 0.3] = 1.0  # some "no detection" cells
    return L.astype(np.float32)
