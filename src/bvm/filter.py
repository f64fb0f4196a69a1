"""The Bayesian Occupancy Filter of the BVM as pure functions on arrays (paper eqs. 3-9, 12-13).

State layout (docs/design.md): a float32 array ``state`` of shape ``(2, 7, *spec.shape)``
holding ``P(O, V)`` per cell, occupancy first (0 empty, 1 occupied), velocity hypotheses in
the order :data:`VELOCITIES` = (still, +rho, -rho, +theta, -theta, +phi, -phi), one cell per
time step. A likelihood is a float32 array ``(2, *spec.shape)``: ``L[0] = P(Z | O=0)``,
``L[1] = P(Z | O=1)``; ``(1, 1)`` is "no detection".

Every function has a ``backend`` keyword: ``"numba"`` (default, the parallel kernels of
:mod:`bvm._kernels`) or ``"numpy"`` (the readable reference, vectorised NumPy in float64).
The tests check both against a slow loop implementation written straight from the paper.

>>> from bvm.grid import GridSpec
>>> spec = GridSpec(n_rho=2, theta_range_deg=(-10.0, 10.0), d_theta_deg=10.0,
...                 phi_range_deg=(-4.0, 4.0), d_phi_deg=2.0)
>>> cfg = FilterConfig()
>>> s = uniform_state(spec, cfg)
>>> s.shape, float(occupancy(s)[0, 0, 0])
((2, 7, 2, 2, 4), 0.5)
>>> L = np.ones((2, *spec.shape), np.float32); L[1] = 4.0   # evidence for "occupied"
>>> s = update(predict(s, spec, cfg), L)
>>> round(float(occupancy(s)[0, 0, 0]), 4)
0.8
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvm import _kernels
from bvm._config_io import checked_kwargs
from bvm.grid import GridSpec

__all__ = [
    "VELOCITIES",
    "FilterConfig",
    "uniform_state",
    "validate_state",
    "validate_likelihoods",
    "combine_likelihoods",
    "prepare_likelihood",
    "predict",
    "update",
    "revise_occupancy",
    "step",
    "occupancy",
    "velocity",
    "entropy",
    "entropy_at",
    "kl_at",
    "entropy_gradient",
    "kl_divergence",
    "information_gain",
    "entropy_and_information_gain",
    "shift_state",
    "shift_grid",
    "STATE_CHANGE_TOL",
    "P_STILL_UNIFORM",
    "velocity_prior",
]

#: Velocity hypotheses, in state order: the displacement (d_rho, d_theta, d_phi) in cells per step.
VELOCITIES: tuple[tuple[int, int, int], ...] = (
    (0, 0, 0), (1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, -1, 0), (0, 0, 1), (0, 0, -1),
)
N_VELOCITIES = len(VELOCITIES)
#: A cell "changed" (for the information gain) when one of its 14 probabilities moved by more.
STATE_CHANGE_TOL = 1e-6
#: Largest allowed deviation of a cell's sum from 1 for a state handed in by a caller.
STATE_SUM_TOL = 1e-4
#: ``p_still`` of eq. (5) as printed: every velocity hypothesis equally likely a priori.
P_STILL_UNIFORM = 1.0 / N_VELOCITIES
_BACKENDS = ("numba", "numpy")
_PREDICTIONS = ("marginal", "joint")


@dataclass(frozen=True)
class FilterConfig:
    """Parameters of the Bayesian Occupancy Filter (defaults defined here only).

    The defaults are the setting the experiments use, chosen by measurement against the
    simulator's ground truth (docs/design.md, "Departures from the printed equations"): a still-biased velocity prior
    and the joint prediction, so that static evidence persists while the gaze is elsewhere.
    :meth:`FilterConfig.paper_literal` is eq. (5) exactly as printed (uniform ``P(V)``,
    marginal prediction), under which an unobserved occupied cell next to free space loses
    half its evidence within a few steps.

    Attributes
    ----------
    eps : float
        Occupancy transition error, ``P(o | o') = 1 - eps`` if ``o = o'`` else ``eps``
        (paper section IV-B), per step, in ``[0, 0.5)``. Default ``5e-4``: an unobserved
        occupied cell relaxes toward 0.5 with a time constant of ``1 / (2 eps)`` = 1000 steps
        (100 s at the experiments' 10 Hz).
    eps_v : float
        Velocity noise, ``P(v | a) = (1 - eps_v) P_prev(v | a) + eps_v P(V = v)``, in ``[0, 1]``.
        Default ``1e-2``.
    p_still : float
        Prior probability ``P(V = still)`` of the velocity hypotheses; the six moving ones
        share the rest equally, ``P(V = v) = (1 - p_still) / 6``. In ``(0, 1)``. Eq. (5) leaves
        ``P(V)`` open; this prior is used, consistently, for the initial state, as the target
        of the velocity noise ``eps_v``, for antecedents outside the grid, for the decay and for
        cells shifted in by a rotation. Default ``0.99``; :data:`P_STILL_UNIFORM` (1/7) is the
        uniform prior of the printed equation.
    outside_prior : float
        ``P(O = 1)`` of an antecedent outside the grid in distance or elevation (or azimuth,
        when the range is not a full circle); its velocity follows ``P(V)``. In ``[0, 1]``,
        default 0.5.
    decay : float
        "Forgetfulness" (paper section VI): after each prediction every cell is relaxed as
        ``(1 - decay) P + decay P_prior``. In ``[0, 1]``; 0 (default) switches it off.
    prior_occupancy : float
        Uninformed prior ``P(O = 1)`` of :func:`uniform_state` and of the decay, in ``(0, 1)``.
    prediction : str
        ``"joint"`` (default): the previous joint ``P(O^-1, V = v | a)`` of the antecedent
        (docs/conventions.md section 3), which keeps the occupancy of a cell tied to its own velocity;
        ``"marginal"``: eq. (5) exactly as printed, the product of the antecedent's previous
        marginals ``P(v | a) P(O^-1 | a)``.
    likelihood_ratio_floor : float
        Each likelihood pair is scaled to ``max = 1`` and its smaller member raised to at
        least this value, so that no single update drives a probability to exactly 0 or 1.
        In ``(0, 1]``, default ``1e-6``.

    With ``eps, eps_v > 0`` every probability stays strictly inside (0, 1): after a
    prediction each joint entry is at least about ``eps * eps_v * min P(V)`` times the cell's
    share of its antecedents.
    """

    eps: float = 5e-4
    eps_v: float = 1e-2
    p_still: float = 0.99
    outside_prior: float = 0.5
    decay: float = 0.0
    prior_occupancy: float = 0.5
    prediction: str = "joint"
    likelihood_ratio_floor: float = 1e-6

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name != "prediction":
                value = float(getattr(self, f.name))
                if not math.isfinite(value):
                    raise ValueError(f"FilterConfig.{f.name} must be finite, got {value}")
                object.__setattr__(self, f.name, value)
        checks = (
            ("eps", 0.0 <= self.eps < 0.5, "[0, 0.5)"),
            ("eps_v", 0.0 <= self.eps_v <= 1.0, "[0, 1]"),
            ("p_still", 0.0 < self.p_still < 1.0, "(0, 1)"),
            ("outside_prior", 0.0 <= self.outside_prior <= 1.0, "[0, 1]"),
            ("decay", 0.0 <= self.decay <= 1.0, "[0, 1]"),
            ("prior_occupancy", 0.0 < self.prior_occupancy < 1.0, "(0, 1)"),
            ("likelihood_ratio_floor", 0.0 < self.likelihood_ratio_floor <= 1.0, "(0, 1]"),
        )
        for name, ok, rng in checks:
            if not ok:
                raise ValueError(f"FilterConfig.{name} must lie in {rng}, got {getattr(self, name)}")
        if self.prediction not in _PREDICTIONS:
            raise ValueError(
                f"FilterConfig.prediction must be one of {_PREDICTIONS}, got {self.prediction!r}"
            )

    @classmethod
    def paper_literal(cls) -> "FilterConfig":
        """Eq. (5) as printed: uniform ``P(V)`` (``p_still = 1/7``), marginal prediction, and the
        former default ``eps = 1e-3`` (change single fields with ``dataclasses.replace``)."""
        return cls(p_still=P_STILL_UNIFORM, prediction="marginal", eps=1e-3)

    def to_dict(self) -> dict[str, object]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> "FilterConfig":
        """Inverse of :meth:`to_dict`; unknown keys and wrong types are named (``bvm._config_io``)."""
        return cls(**checked_kwargs(cls, d))


# ------------------------------------------------------------------------- validation
def _check_backend(backend: str) -> None:
    if backend not in _BACKENDS:
        raise ValueError(f"backend must be one of {_BACKENDS}, got {backend!r}")


def _state_shape(spec: GridSpec) -> tuple[int, ...]:
    return (2, N_VELOCITIES, *spec.shape)


def validate_state(state: NDArray, spec: GridSpec | None = None, *, name: str = "state") -> NDArray[np.float32]:
    """Check a filter state (shape, finite, >= 0, cells sum to 1) and return it as C-contiguous float32."""
    arr = np.asarray(state)
    if arr.dtype.kind != "f":
        raise ValueError(f"{name} must be a floating-point array, got dtype {arr.dtype}")
    if spec is not None and arr.shape != _state_shape(spec):
        raise ValueError(f"{name} must have shape {_state_shape(spec)} (2, 7, *spec.shape), got {arr.shape}")
    if arr.ndim != 5 or arr.shape[:2] != (2, N_VELOCITIES):
        raise ValueError(f"{name} must have shape (2, 7, n_rho, n_theta, n_phi), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    if np.any(arr < 0):
        raise ValueError(f"{name} must be >= 0 everywhere (probabilities)")
    sums = arr.sum(axis=(0, 1), dtype=np.float64)
    worst = float(np.max(np.abs(sums - 1.0)))
    if worst > STATE_SUM_TOL:
        raise ValueError(f"{name}: each cell's 14 probabilities must sum to 1 (worst deviation {worst:.3g})")
    return np.ascontiguousarray(arr, dtype=np.float32)


def _scaled_pairs(arr: NDArray) -> NDArray[np.float32]:
    """Each cell's pair divided by its larger member in float64, then cast to float32.

    Only the ratio ``P(Z|O=0) : P(Z|O=1)`` enters the update (eq. 6), so this changes
    nothing a valid likelihood means, and values that float32 cannot hold (``1e50``, or a
    pair of ``1e-45`` subnormals) keep their ratio. Invalid pairs (NaN, inf, negative, (0, 0))
    stay invalid for the check that follows.
    """
    a = np.asarray(arr, dtype=np.float64)
    with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
        m = np.maximum(a[0], a[1])
        return np.ascontiguousarray(a / np.where(m > 0.0, m, 1.0), dtype=np.float32)


def _validate_likelihood(lik: NDArray, i: int, expected: tuple[int, ...]) -> tuple[NDArray[np.float32], int]:
    """Check likelihood ``i`` *as the kernels will read it* (float32, after the per-cell
    scaling), so that no value that is only bad after the conversion gets through."""
    arr = np.asarray(lik)
    if arr.dtype.kind != "f":
        raise ValueError(
            f"likelihood {i} must be a float array (P(Z|O=0), P(Z|O=1)); got dtype {arr.dtype}"
        )
    if arr.shape != expected:
        raise ValueError(f"likelihood {i} must have shape {expected} (2, *spec.shape), got {arr.shape}")
    # A float64 (or other) likelihood is scaled per cell before the cast, so it cannot overflow.
    arr = np.ascontiguousarray(arr) if arr.dtype == np.float32 else _scaled_pairs(arr)
    n_nonfinite, n_negative, n_zero, n_informative, n_out_of_scale = _kernels.check_likelihood_kernel(
        arr.reshape(-1), arr[0].size
    )
    if n_nonfinite:
        raise ValueError(f"likelihood {i} has {n_nonfinite} cells with NaN or infinite values")
    if n_negative:
        raise ValueError(f"likelihood {i} has {n_negative} cells with negative values")
    if n_zero:
        raise ValueError(
            f"likelihood {i} has {n_zero} cells where P(Z|O=0) = P(Z|O=1) = 0 (use (1, 1) for no detection)"
        )
    if n_out_of_scale:
        # float32 pairs too small (subnormal) or too large for the kernels' 1 / max: rescaled copy.
        arr = _scaled_pairs(arr)
        n_informative = _kernels.check_likelihood_kernel(arr.reshape(-1), arr[0].size)[3]
    return arr, int(n_informative)


def validate_likelihoods(likelihoods: tuple[NDArray, ...], spec_shape: tuple[int, ...]) -> list[NDArray[np.float32]]:
    """Check likelihood arrays ``(2, *spec_shape)`` and return them as C-contiguous float32.

    Raises ValueError for a wrong shape, a non-float dtype, NaN/inf, negative values or a
    cell whose pair is (0, 0). Pairs float32 cannot hold as they are (values beyond its range,
    or both members subnormal) are scaled per cell to a maximum of 1 (their ratio is kept).
    """
    if len(likelihoods) == 0:
        raise ValueError("update needs at least one likelihood array of shape (2, *spec.shape)")
    expected = (2, *spec_shape)
    return [_validate_likelihood(lik, i, expected)[0] for i, lik in enumerate(likelihoods)]


def prepare_likelihood(likelihoods: tuple[NDArray, ...], spec_shape: tuple[int, ...]) -> tuple[NDArray[np.float32], int]:
    """Validate and combine likelihoods; returns ``(L, n_informative)`` where ``L`` is the
    ``(2, *spec_shape)`` float32 product and ``n_informative`` counts cells with ``L[0] != L[1]``."""
    if len(likelihoods) == 1:
        return _validate_likelihood(likelihoods[0], 0, (2, *spec_shape))
    lik = combine_likelihoods(validate_likelihoods(likelihoods, spec_shape))
    return lik, int(_kernels.check_likelihood_kernel(lik.reshape(-1), lik[0].size)[3])


def combine_likelihoods(likelihoods: list[NDArray[np.float32]], *, backend: str = "numba") -> NDArray[np.float32]:
    """Product over sensors (eq. 6) of validated likelihoods, each pair rescaled to max 1.

    The product is formed in float64 per cell, so it cannot underflow. Raises ValueError
    where two sensors contradict each other outright (one says ``P(Z | O=1) = 0``, another
    ``P(Z | O=0) = 0``): no occupancy explains both.
    """
    _check_backend(backend)
    if len(likelihoods) == 1:
        return likelihoods[0]
    if backend == "numpy":
        acc = np.ones_like(likelihoods[0], dtype=np.float64)
        n_conflicts = 0
        for lik in likelihoods:
            lik64 = lik.astype(np.float64)
            acc *= lik64 / lik64.max(axis=0)
            m = acc.max(axis=0)
            bad = m == 0.0
            n_conflicts = max(n_conflicts, int(bad.sum()))
            acc /= np.where(bad, 1.0, m)  # keep the pair's maximum at 1: no underflow
        out = acc.astype(np.float32)
    else:
        out = np.empty_like(likelihoods[0], dtype=np.float32)
        acc = likelihoods[0]
        n_conflicts = 0
        for lik in likelihoods[1:]:
            n_conflicts = max(n_conflicts, int(_kernels.multiply_likelihood_kernel(
                acc.reshape(-1), lik.reshape(-1), out.reshape(-1), out[0].size)))
            acc = out
    if n_conflicts:
        raise ValueError(
            f"{n_conflicts} cells have contradicting likelihoods: one sensor gives P(Z|O=1) = 0 and another "
            "P(Z|O=0) = 0 there; give each sensor a likelihood floor (no sensor is ever certain)"
        )
    return out


# --------------------------------------------------------------------------- the prior
def velocity_prior(config: FilterConfig) -> NDArray[np.float64]:
    """``P(V)`` over the 7 hypotheses in :data:`VELOCITIES` order: ``p_still`` for still and
    ``(1 - p_still) / 6`` for each moving one.

    >>> velocity_prior(FilterConfig(p_still=0.94)).round(3).tolist()
    [0.94, 0.01, 0.01, 0.01, 0.01, 0.01, 0.01]
    """
    pv = np.full(N_VELOCITIES, (1.0 - config.p_still) / (N_VELOCITIES - 1))
    pv[0] = config.p_still
    return pv


def uniform_state(spec: GridSpec, config: FilterConfig | None = None) -> NDArray[np.float32]:
    """The uninformed state ``P(O, V) = P(O) P(V)``: ``P(O=1) = config.prior_occupancy`` and
    the velocity prior :func:`velocity_prior` (uniform for :meth:`FilterConfig.paper_literal`)."""
    config = FilterConfig() if config is None else config
    state = np.empty(_state_shape(spec), dtype=np.float32)
    state[...] = _prior_joint(config).astype(np.float32)[:, :, None, None, None]
    return state


def _prior_joint(config: FilterConfig) -> NDArray[np.float64]:
    """(2, 7) prior joint ``P(O) P(V)`` of the initial state, the decay and shifted-in cells."""
    return np.outer([1.0 - config.prior_occupancy, config.prior_occupancy], velocity_prior(config))


# ----------------------------------------------------------------- NumPy reference path
def _from_antecedent(x: NDArray, v: int, wraps: bool, fill: float) -> NDArray:
    """``out[c] = x[c - v]`` over the last three axes (cell c, hypothesis v); outside -> fill."""
    out = np.empty_like(x)
    out[...] = fill
    for axis_offset, shift in enumerate(VELOCITIES[v]):
        if shift == 0:
            continue
        axis = x.ndim - 3 + axis_offset
        n = x.shape[axis]
        if axis_offset == 1 and wraps:
            return np.roll(x, shift, axis=axis)
        src = [slice(None)] * x.ndim
        dst = [slice(None)] * x.ndim
        if shift > 0:
            src[axis], dst[axis] = slice(0, n - shift), slice(shift, n)
        else:
            src[axis], dst[axis] = slice(-shift, n), slice(0, n + shift)
        out[tuple(dst)] = x[tuple(src)]
        return out
    return x.copy()


def _predict_numpy(state: NDArray, spec: GridSpec, config: FilterConfig) -> NDArray[np.float64]:
    s = state.astype(np.float64)
    eps, eps_v = config.eps, config.eps_v
    p_out = config.outside_prior
    pv = velocity_prior(config)  # P(V = v): initial state, eps_v target, outside antecedents
    wraps = spec.theta_wraps
    q = s[1].sum(axis=0)  # P(O^-1 = 1 | a), eq. (9a) of the previous state
    alpha = np.empty_like(s)
    for v in range(N_VELOCITIES):
        q_a = _from_antecedent(q, v, wraps, p_out)
        if config.prediction == "marginal":
            # Eq. (5): alpha(o, v) = P(A) P(v | a) sum_o' P(O^-1 = o' | a) P(o | o'), a = c - v,
            # P(v | a) = (1 - eps_v) P_prev(v | a) + eps_v P(V = v)
            w_a = _from_antecedent(s[0, v] + s[1, v], v, wraps, pv[v])
            w_a = (1.0 - eps_v) * w_a + eps_v * pv[v]
            q_pred = (1.0 - eps) * q_a + eps * (1.0 - q_a)
            alpha[1, v] = w_a * q_pred / N_VELOCITIES
            alpha[0, v] = w_a * (1.0 - q_pred) / N_VELOCITIES
        else:
            # Joint option: P(v | a) P(O^-1 | a) replaced by the noisy joint
            # (1 - eps_v) P(O^-1, v | a) + eps_v P(V = v) P(O^-1 | a).
            j0 = _from_antecedent(s[0, v], v, wraps, (1.0 - p_out) * pv[v])
            j1 = _from_antecedent(s[1, v], v, wraps, p_out * pv[v])
            n0 = (1.0 - eps_v) * j0 + eps_v * pv[v] * (1.0 - q_a)
            n1 = (1.0 - eps_v) * j1 + eps_v * pv[v] * q_a
            alpha[1, v] = ((1.0 - eps) * n1 + eps * n0) / N_VELOCITIES
            alpha[0, v] = ((1.0 - eps) * n0 + eps * n1) / N_VELOCITIES
    alpha /= alpha.sum(axis=(0, 1), keepdims=True)
    if config.decay > 0:
        prior = _prior_joint(config)[:, :, None, None, None]
        alpha = (1.0 - config.decay) * alpha + config.decay * prior
    return alpha


def _update_numpy(state: NDArray, lik: NDArray, floor: float) -> NDArray[np.float64]:
    lik64 = lik.astype(np.float64)
    lik64 = np.maximum(lik64 / lik64.max(axis=0), floor)
    # Eq. (6): beta(o, v) = prod_i P(Z_i | o) alpha(o, v); eqs. (7)-(8): divide by sum_v l(v).
    beta = state.astype(np.float64) * lik64[:, None]
    return beta / beta.sum(axis=(0, 1), keepdims=True)


# ------------------------------------------------------------------------ the filter
def _output(out: NDArray | None, shape: tuple[int, ...]) -> NDArray[np.float32]:
    if out is None:
        return np.empty(shape, dtype=np.float32)
    if out.shape != shape or out.dtype != np.float32 or not out.flags.c_contiguous:
        raise ValueError(f"out must be a C-contiguous float32 array of shape {shape}")
    return out


def predict(state: NDArray, spec: GridSpec, config: FilterConfig | None = None, *,
            out: NDArray | None = None, backend: str = "numba") -> NDArray[np.float32]:
    """Prediction step, eq. (5) (then the optional decay); returns the normalised alpha.

    ``out`` (float32, same shape, must not be ``state``) receives the result if given.
    Antecedents outside the grid take ``config.outside_prior`` with the velocity prior.
    """
    config = FilterConfig() if config is None else config
    _check_backend(backend)
    state = validate_state(state, spec)
    out = _output(out, state.shape)
    if np.shares_memory(out, state):
        raise ValueError("predict cannot work in place: pass an out array distinct from state")
    if backend == "numpy":
        out[...] = _predict_numpy(state, spec, config)
    else:
        _kernels.sweep_kernel(state.reshape(-1), out.reshape(-1), None, spec.shape, spec.theta_wraps, config)
    return out


def update(state: NDArray, *likelihoods: NDArray, config: FilterConfig | None = None,
           out: NDArray | None = None, backend: str = "numba") -> NDArray[np.float32]:
    """Estimation step, eqs. (6)-(8): multiply by the likelihoods and normalise each cell.

    Several likelihoods are multiplied (independent sensors). ``out`` may be ``state``
    itself (in place); inputs are validated before anything is written.
    """
    config = FilterConfig() if config is None else config
    _check_backend(backend)
    state = validate_state(state)
    lik = combine_likelihoods(validate_likelihoods(likelihoods, state.shape[2:]))
    out = _output(out, state.shape)
    if backend == "numpy":
        out[...] = _update_numpy(state, lik, config.likelihood_ratio_floor)
    else:
        _kernels.update_kernel(state.reshape(-1), out.reshape(-1), lik.reshape(-1), lik[0].size,
                               np.float32(config.likelihood_ratio_floor))
    return out


def revise_occupancy(state: NDArray, cells: NDArray, occupancy: NDArray, *,
                     out: NDArray | None = None) -> NDArray[np.float32]:
    """Set ``P(O = 1)`` of the cells at the flat indices ``cells`` ``(N,)`` (into ``spec.shape``, no
    repeats) to ``occupancy`` ``(N,)``, keeping each cell's velocity belief (eq. 9b):
    ``P(O = o, V = v) <- P'(o) P(V = v)``. Not a sensor update: it takes evidence back (the
    loop's explaining away, :mod:`bvm.loop.evidence`), so the cell's occupancy and velocity are
    left independent, as in the initial state, rather than the velocity belief of a hypothesis
    the evidence had all but ruled out being revived with it. The cost is ``O(N)`` past the
    checks. ``out`` may be ``state`` itself (in place).
    """
    checked = validate_state(state)
    cells, p = _check_cells(cells, occupancy, checked[0, 0].size)
    out = _output(out, checked.shape)
    if out is not state:
        out[...] = checked
    _revise_occupancy_inplace(out, cells, p)
    return out


def _check_cells(cells: NDArray, occupancy: NDArray, n_cells: int) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
    cells = np.asarray(cells)
    if cells.ndim != 1 or not (cells.size == 0 or np.issubdtype(cells.dtype, np.integer)):
        raise ValueError(f"cells must be a 1-D array of flat cell indices, got {cells.dtype} {cells.shape}")
    cells = cells.astype(np.intp)
    if cells.size and (cells.min() < 0 or cells.max() >= n_cells):
        raise ValueError(f"cells must index the {n_cells} cells of the grid, got {cells.min()}..{cells.max()}")
    if np.unique(cells).size != cells.size:
        raise ValueError("cells must not repeat")
    p = np.asarray(occupancy, dtype=np.float64)
    if p.shape != cells.shape or not np.all((p > 0) & (p < 1)):
        raise ValueError(f"occupancy must be probabilities in (0, 1) of shape {cells.shape}, got shape {p.shape}")
    return cells, p


def _revise_occupancy_inplace(state: NDArray[np.float32], cells: NDArray[np.intp], p: NDArray[np.float64]) -> None:
    if cells.size == 0:
        return
    flat = state.reshape(2, N_VELOCITIES, -1)
    v = flat[:, :, cells].astype(np.float64).sum(axis=0)  # eq. (9b): P(V = v), (7, N)
    v /= v.sum(axis=0)
    flat[0][:, cells] = ((1.0 - p) * v).astype(np.float32)
    flat[1][:, cells] = (p * v).astype(np.float32)


def step(state: NDArray, spec: GridSpec, *likelihoods: NDArray, config: FilterConfig | None = None,
         out: NDArray | None = None, backend: str = "numba") -> NDArray[np.float32]:
    """``update(predict(state), *likelihoods)``; the Numba path fuses both in one pass."""
    config = FilterConfig() if config is None else config
    _check_backend(backend)
    state = validate_state(state, spec)
    lik = combine_likelihoods(validate_likelihoods(likelihoods, spec.shape))
    out = _output(out, state.shape)
    if np.shares_memory(out, state):
        raise ValueError("step cannot work in place: pass an out array distinct from state")
    if backend == "numpy":
        out[...] = _update_numpy(_predict_numpy(state, spec, config), lik, config.likelihood_ratio_floor)
    else:
        _kernels.sweep_kernel(state.reshape(-1), out.reshape(-1), lik.reshape(-1), spec.shape,
                             spec.theta_wraps, config)
    return out


# ----------------------------------------------------------------------- the answers
def occupancy(state: NDArray) -> NDArray[np.float32]:
    """Eq. (9a): ``P(O = 1 | Z)`` per cell, shape ``spec.shape``."""
    return np.asarray(state)[1].sum(axis=0, dtype=np.float32)


def velocity(state: NDArray) -> NDArray[np.float32]:
    """Eq. (9b): ``P(V | Z)`` per cell, shape ``(7, *spec.shape)`` in :data:`VELOCITIES` order."""
    state = np.asarray(state)
    return (state[0] + state[1]).astype(np.float32, copy=False)


def entropy(state: NDArray, *, out: NDArray | None = None, backend: str = "numba") -> NDArray[np.float32]:
    """Eq. (12): joint entropy ``H(c) = -sum p log p`` over the 14 states, in nats."""
    _check_backend(backend)
    state = np.ascontiguousarray(state, dtype=np.float32)
    out = _output(out, state.shape[2:])
    if backend == "numpy":
        p = state.astype(np.float64)
        out[...] = -(p * np.log(p)).sum(axis=(0, 1))
    else:
        _kernels.entropy_kernel(state.reshape(-1), out.reshape(-1), out.size)
    return out


def entropy_at(state: NDArray, cells: NDArray) -> NDArray[np.float32]:
    """Eq. (12) at the flat cell indices ``cells`` ``(N,)`` only: ``(N,)`` nats (the map's own state, unchecked)."""
    p = np.asarray(state).reshape(2 * N_VELOCITIES, -1)[:, np.asarray(cells, dtype=np.intp)].astype(np.float64)
    with np.errstate(divide="ignore", invalid="ignore"):
        return (-np.where(p > 0, p * np.log(p), 0.0).sum(axis=0)).astype(np.float32)


def kl_at(new: NDArray, old: NDArray, cells: NDArray) -> NDArray[np.float64]:
    """:func:`kl_divergence` at the flat cell indices ``cells`` ``(N,)`` only: ``(N,)`` nats (unchecked states)."""
    idx = np.asarray(cells, dtype=np.intp)
    p = np.asarray(new).reshape(2 * N_VELOCITIES, -1)[:, idx].astype(np.float64)
    q = np.asarray(old).reshape(2 * N_VELOCITIES, -1)[:, idx].astype(np.float64)
    return np.maximum((p * (np.log(p) - np.log(q))).sum(axis=0), 0.0)


def entropy_gradient(H: NDArray, spec: GridSpec, *, out: NDArray | None = None,
                     backend: str = "numba") -> NDArray[np.float32]:
    """Eq. (13): backward differences ``[H(c) - H(c_rho-), H(c) - H(c_theta-), H(c) - H(c_phi-)]``.

    Unit cell edges in log-spherical space; returns ``(3, *spec.shape)`` (into ``out`` if
    given). Azimuth wraps on a full circle; the first distance and elevation layers (and
    the first azimuth column of a partial range) have no predecessor and get 0.
    """
    _check_backend(backend)
    H = np.ascontiguousarray(H, dtype=np.float32)
    if H.shape != spec.shape:
        raise ValueError(f"H must have shape spec.shape {spec.shape}, got {H.shape}")
    g = _output(out, (3, *spec.shape))
    if backend == "numba":
        _kernels.gradient_kernel(H.reshape(-1), g.reshape(-1), *spec.shape, bool(spec.theta_wraps))
        return g
    g[...] = 0.0
    np.subtract(H[1:], H[:-1], out=g[0, 1:])
    np.subtract(H[:, 1:], H[:, :-1], out=g[1, :, 1:])
    if spec.theta_wraps:
        np.subtract(H[:, 0], H[:, -1], out=g[1, :, 0])
    np.subtract(H[:, :, 1:], H[:, :, :-1], out=g[2, :, :, 1:])
    return g


def _check_pair(new: NDArray, old: NDArray) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    new = np.ascontiguousarray(new, dtype=np.float32)
    old = np.ascontiguousarray(old, dtype=np.float32)
    if new.shape != old.shape or new.ndim != 5 or new.shape[:2] != (2, N_VELOCITIES):
        raise ValueError(f"new and old must be states of one shape (2, 7, ...), got {new.shape}, {old.shape}")
    return new, old


def kl_divergence(new: NDArray, old: NDArray, *, out: NDArray | None = None,
                  backend: str = "numba") -> NDArray[np.float32]:
    """Per-cell ``KL(new || old) = sum_s new_s log(new_s / old_s)`` over the 14 states (nats)."""
    _check_backend(backend)
    new, old = _check_pair(new, old)
    out = _output(out, new.shape[2:])
    if backend == "numpy":
        p, q = new.astype(np.float64), old.astype(np.float64)
        out[...] = np.maximum((p * (np.log(p) - np.log(q))).sum(axis=(0, 1)), 0.0)
    else:
        _kernels.kl_kernel(new.reshape(-1), old.reshape(-1), out.reshape(-1), out.size)
    return out


def _gain_numpy(new: NDArray, old: NDArray, tol: float) -> tuple[float, int]:
    changed = np.abs(new.astype(np.float64) - old).max(axis=(0, 1)) > tol
    kl = kl_divergence(new, old, backend="numpy")
    return float(kl[changed].astype(np.float64).sum()), int(changed.sum())


def information_gain(new: NDArray, old: NDArray, *, tol: float = STATE_CHANGE_TOL,
                     backend: str = "numba") -> tuple[float, int]:
    """Mean ``KL(new || old)`` over the cells that changed, and their count.

    A cell changed when one of its 14 probabilities differs by more than ``tol`` (absolute).
    Returns ``(0.0, 0)`` when nothing changed. (docs/conventions.md section 7, Fig. 12's metric.)
    """
    _check_backend(backend)
    new, old = _check_pair(new, old)
    if backend == "numpy":
        total, count = _gain_numpy(new, old, tol)
    else:
        # The one-pass kernel with a scratch entropy: one compiled kernel serves this and
        # entropy_and_information_gain, so the two agree exactly.
        n_cells = new[0, 0].size
        total, count = _kernels.entropy_gain_kernel(new.reshape(-1), old.reshape(-1),
                                                    np.empty(n_cells, dtype=np.float32), n_cells, np.float32(tol))
    return (float(total) / count if count else 0.0), int(count)


def entropy_and_information_gain(new: NDArray, old: NDArray, *, tol: float = STATE_CHANGE_TOL,
                                 out: NDArray | None = None,
                                 backend: str = "numba") -> tuple[NDArray[np.float32], float, int]:
    """``(entropy(new), *information_gain(new, old))`` in one pass over both states.

    Eq. 12 for the gaze policy and the gain for the diagnostics, from two states at hand;
    the Numba path reads each state once and takes 14 + 14 logarithms per cell instead of
    14 + 28. (``BVM.step``/``BVM.predict`` with ``entropy_out`` compute the same inside
    the filter's own pass, which the perception loop uses.)
    """
    _check_backend(backend)
    new, old = _check_pair(new, old)
    H = _output(out, new.shape[2:])
    if backend == "numpy":
        entropy(new, out=H, backend="numpy")
        total, count = _gain_numpy(new, old, tol)
    else:
        total, count = _kernels.entropy_gain_kernel(new.reshape(-1), old.reshape(-1), H.reshape(-1), H.size,
                                                    np.float32(tol))
    return H, (float(total) / count if count else 0.0), int(count)


# -------------------------------------------------------------------------- egomotion
def shift_state(state: NDArray, spec: GridSpec, d_theta_cells: int, d_phi_cells: int,
                config: FilterConfig | None = None, *, out: NDArray | None = None) -> NDArray[np.float32]:
    """Index shift ``out[..., j, k] = state[..., j + d_theta_cells, k + d_phi_cells]``.

    Azimuth wraps on a full circle (exact); cells shifted in from outside the grid take the
    uninformed prior of ``config``.
    """
    config = FilterConfig() if config is None else config
    state = np.asarray(state, dtype=np.float32)
    res = np.empty_like(state) if out is None else out
    prior = _prior_joint(config).astype(np.float32)[:, :, None, None, None]
    res[...] = shift_grid(state, d_theta_cells, d_phi_cells, theta_wraps=spec.theta_wraps, fill=prior)
    return res


def shift_grid(x: NDArray, d_theta_cells: int, d_phi_cells: int, *, theta_wraps: bool,
               fill: ArrayLike) -> NDArray:
    """``out[..., j, k] = x[..., j + d_theta_cells, k + d_phi_cells]`` over the last two axes
    (azimuth, elevation) of any per-cell array: the map's rotation (:func:`shift_state`, and what
    the loop keeps beside the map). Azimuth wraps when ``theta_wraps``; cells shifted in from
    outside get ``fill`` (broadcast against ``x``). May return ``x`` itself when nothing moves."""
    tmp = np.roll(x, -d_theta_cells, axis=-2) if theta_wraps else _shift_fill(x, d_theta_cells, -2, fill)
    return _shift_fill(tmp, d_phi_cells, -1, fill)


def _shift_fill(x: NDArray, s: int, axis: int, fill: ArrayLike) -> NDArray:
    """``out[idx] = x[idx + s]`` along ``axis``; indices that fall outside get ``fill``."""
    if s == 0:
        return x
    out = np.empty_like(x)
    out[...] = fill
    n = x.shape[axis]
    if abs(s) < n:
        src = [slice(None)] * x.ndim
        dst = [slice(None)] * x.ndim
        if s > 0:
            src[axis], dst[axis] = slice(s, n), slice(0, n - s)
        else:
            src[axis], dst[axis] = slice(0, n + s), slice(-s, n)
        out[tuple(dst)] = x[tuple(src)]
    return out
