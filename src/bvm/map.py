"""``BVM``: the thin stateful class over the filter core :mod:`bvm.filter`.

The map owns three preallocated float32 state buffers. A prediction (or a fused
prediction + update, :meth:`BVM.step`) reads the front buffer and writes the back one,
then the two are swapped; a separate update writes a scratch buffer that is swapped with
the front. No step allocates a state-sized array, and the state before the last
prediction stays available for :meth:`BVM.information_gain`.

>>> import numpy as np
>>> from bvm.grid import GridSpec
>>> spec = GridSpec(n_rho=2, theta_range_deg=(-10.0, 10.0), d_theta_deg=10.0,
...                 phi_range_deg=(-4.0, 4.0), d_phi_deg=2.0)
>>> bvm = BVM(spec, eps=1e-3)
>>> L = np.ones((2, *spec.shape), np.float32); L[1, 0, 0, 0] = 3.0
>>> diag = bvm.step(L)
>>> diag.n_informative_cells, round(float(bvm.occupancy[0, 0, 0]), 3)
(1, 0.75)
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from bvm import _kernels
from bvm import filter as bof
from bvm.filter import STATE_CHANGE_TOL, FilterConfig
from bvm.grid import GridSpec

__all__ = ["BVM", "UpdateDiagnostics"]


@dataclass(frozen=True)
class UpdateDiagnostics:
    """What one :meth:`BVM.update` / :meth:`BVM.step` did.

    Attributes
    ----------
    n_likelihoods : int
        Number of likelihood arrays multiplied in (sensors); 0 for a prediction alone.
    n_informative_cells : int
        Cells whose combined likelihood pair is not uniform (``L[0] != L[1]``).
    information_gain : float or None
        Mean ``KL(state now || state before the last predict)`` in nats over the changed
        cells (see :meth:`BVM.information_gain`); None unless requested.
    n_changed_cells : int or None
        How many cells that mean is over; None unless requested.
    seconds : float
        Wall-clock time of the call.
    """

    n_likelihoods: int
    n_informative_cells: int
    information_gain: float | None
    n_changed_cells: int | None
    seconds: float


class BVM:
    """The Bayesian Volumetric Map: a log-spherical grid of Bayesian Occupancy Filter cells.

    Parameters
    ----------
    spec : GridSpec
        The grid.
    config : FilterConfig, optional
        Filter parameters; the defaults of :class:`bvm.filter.FilterConfig` if omitted.
    eps, eps_v, outside_prior, decay : float, optional
        Override the matching fields of ``config`` (see :class:`FilterConfig`).
    state : array, optional
        Initial joint ``P(O, V)`` of shape ``(2, 7, *spec.shape)`` (normalised, > 0);
        the uninformed prior (:func:`bvm.filter.uniform_state`) if omitted.
    """

    def __init__(self, spec: GridSpec, *, config: FilterConfig | None = None,
                 eps: float | None = None, eps_v: float | None = None,
                 outside_prior: float | None = None, decay: float | None = None,
                 state: NDArray | None = None) -> None:
        if not isinstance(spec, GridSpec):
            raise TypeError(f"spec must be a bvm.GridSpec, got {type(spec).__name__}")
        config = FilterConfig() if config is None else config
        if not isinstance(config, FilterConfig):
            raise TypeError(f"config must be a FilterConfig, got {type(config).__name__}")
        overrides = {k: v for k, v in (("eps", eps), ("eps_v", eps_v), ("outside_prior", outside_prior),
                                       ("decay", decay)) if v is not None}
        self._spec = spec
        self._config = dataclasses.replace(config, **overrides)
        initial = bof.uniform_state(spec, self._config) if state is None else bof.validate_state(state, spec)
        self._front = np.array(initial, dtype=np.float32, order="C", copy=True)
        self._back = self._front.copy()
        # Target of update(): the back buffer holds the state before the last predict.
        self._scratch = np.empty_like(self._front)
        self._H: NDArray[np.float32] | None = None  # entropy scratch of the one-pass metrics
        # Sub-cell egomotion not yet applied, in cells (azimuth, elevation).
        self._remainder = [0.0, 0.0]

    # ---------------------------------------------------------------- properties
    @property
    def spec(self) -> GridSpec:
        return self._spec

    @property
    def config(self) -> FilterConfig:
        return self._config

    @property
    def state(self) -> NDArray[np.float32]:
        """Read-only view of the joint ``P(O, V)``, shape ``(2, 7, *spec.shape)``."""
        view = self._front.view()
        view.flags.writeable = False
        return view

    @property
    def occupancy(self) -> NDArray[np.float32]:
        """Eq. (9a): ``P(O = 1)`` per cell, shape ``spec.shape`` (a new array)."""
        return bof.occupancy(self._front)

    @property
    def velocity(self) -> NDArray[np.float32]:
        """Eq. (9b): ``P(V)`` per cell, shape ``(7, *spec.shape)`` (a new array)."""
        return bof.velocity(self._front)

    @property
    def rotation_remainder_cells(self) -> tuple[float, float]:
        """Egomotion not yet applied, in cells (azimuth, elevation), each in [-0.5, 0.5]."""
        return (self._remainder[0], self._remainder[1])

    # ------------------------------------------------------------------- filter
    def _swap(self) -> None:
        self._front, self._back = self._back, self._front

    def _sweep(self, lik: NDArray | None, want_gain: bool, entropy_out: NDArray | None) -> tuple[float, int] | None:
        """Prediction (+ update with ``lik``) from the front into the back buffer, then swap;
        with metrics requested, the entropy and the gain come from the same pass."""
        H = None
        if want_gain or entropy_out is not None:
            H = self._entropy_buffer() if entropy_out is None else bof._output(entropy_out, self._spec.shape)
        total, count = _kernels.sweep_kernel(
            self._front.reshape(-1), self._back.reshape(-1), None if lik is None else lik.reshape(-1),
            self._spec.shape, self._spec.theta_wraps, self._config,
            H=None if H is None else H.reshape(-1), tol=STATE_CHANGE_TOL,
        )
        self._swap()
        return None if H is None else ((total / count if count else 0.0), count)

    def _entropy_buffer(self) -> NDArray[np.float32]:
        if self._H is None:
            self._H = np.empty(self._spec.shape, dtype=np.float32)
        return self._H

    def predict(self, *, information_gain: bool = False, entropy_out: NDArray | None = None) -> UpdateDiagnostics:
        """Prediction step, eq. (5) (plus decay); the previous state is kept for the gain.

        ``information_gain=True`` or an ``entropy_out`` array (C-contiguous float32,
        ``spec.shape``) also computes, in the same pass, the information gain (see
        :meth:`information_gain`) and the new state's entropy (eq. 12, into ``entropy_out``).
        """
        t0 = time.perf_counter()
        metrics = self._sweep(None, information_gain, entropy_out)
        return self._diagnostics(0, 0, metrics, False, t0)

    def update(self, *likelihoods: NDArray, information_gain: bool = False) -> UpdateDiagnostics:
        """Estimation step, eqs. (6)-(8), with one or more ``(2, *spec.shape)`` likelihoods.

        Bad likelihoods raise ValueError before anything changes.
        ``information_gain=True`` also computes :meth:`information_gain` (one more pass).
        """
        t0 = time.perf_counter()
        lik, n_informative = bof.prepare_likelihood(likelihoods, self._spec.shape)
        _kernels.update_kernel(self._front.reshape(-1), self._scratch.reshape(-1), lik.reshape(-1),
                               lik[0].size, np.float32(self._config.likelihood_ratio_floor))
        self._front, self._scratch = self._scratch, self._front
        return self._diagnostics(len(likelihoods), n_informative, None, information_gain, t0)

    def revise_occupancy(self, cells: NDArray, occupancy: NDArray) -> float:
        """Set ``P(O = 1)`` of the flat cell indices ``cells`` ``(N,)`` to ``occupancy`` ``(N,)``, keeping
        their velocity beliefs (:func:`bvm.filter.revise_occupancy`), in place; the cost is ``O(N)``.
        Returns how much it changed the summed ``KL(state now || state before the last predict)``
        of those cells (nats), so that a caller can keep the step's information gain whole.
        Bad input raises ValueError before anything changes."""
        cells, p = bof._check_cells(cells, occupancy, self._front[0, 0].size)
        before = bof.kl_at(self._front, self._back, cells).sum()
        bof._revise_occupancy_inplace(self._front, cells, p)
        return float(bof.kl_at(self._front, self._back, cells).sum() - before)

    def step(self, *likelihoods: NDArray, information_gain: bool = False,
             entropy_out: NDArray | None = None) -> UpdateDiagnostics:
        """Predict then update in one fused pass (same result as ``predict(); update(...)``).

        ``information_gain`` / ``entropy_out``: as for :meth:`predict`, in the same pass
        (what the perception loop uses: the state is read once per step).
        """
        t0 = time.perf_counter()
        lik, n_informative = bof.prepare_likelihood(likelihoods, self._spec.shape)
        metrics = self._sweep(lik, information_gain, entropy_out)
        return self._diagnostics(len(likelihoods), n_informative, metrics, False, t0)

    def _diagnostics(self, n_lik: int, n_informative: int, metrics: tuple[float, int] | None,
                     want_gain: bool, t0: float) -> UpdateDiagnostics:
        if metrics is None and want_gain:
            metrics = self.information_gain()
        gain, n_changed = (None, None) if metrics is None else metrics
        return UpdateDiagnostics(n_likelihoods=n_lik, n_informative_cells=n_informative,
                                 information_gain=gain, n_changed_cells=n_changed,
                                 seconds=time.perf_counter() - t0)

    # ------------------------------------------------------------ exploration
    def entropy(self) -> NDArray[np.float32]:
        """Eq. (12): joint entropy per cell over the 14 states, nats, shape ``spec.shape``."""
        return bof.entropy(self._front)

    def entropy_gradient(self, H: NDArray | None = None) -> NDArray[np.float32]:
        """Eq. (13): ``(3, *spec.shape)`` backward differences of ``H`` (default: :meth:`entropy`)."""
        return bof.entropy_gradient(self.entropy() if H is None else H, self._spec)

    def information_gain(self, *, tol: float = STATE_CHANGE_TOL) -> tuple[float, int]:
        """Mean ``KL(state now || state before the last predict)`` (nats) over changed cells.

        A cell changed when one of its 14 probabilities moved by more than ``tol``.
        Returns ``(mean, n_changed)``; ``(0.0, 0)`` before any prediction.
        """
        return bof.information_gain(self._front, self._back, tol=tol)

    def entropy_and_information_gain(self, *, out: NDArray | None = None,
                                     tol: float = STATE_CHANGE_TOL) -> tuple[NDArray[np.float32], float, int]:
        """:meth:`entropy` and :meth:`information_gain` in one pass: ``(H, mean, n_changed)``.

        ``out``: an optional C-contiguous float32 ``spec.shape`` array to write ``H`` into.
        """
        return bof.entropy_and_information_gain(self._front, self._back, tol=tol, out=out)

    # --------------------------------------------------------------- egomotion
    def rotate(self, d_theta: float, d_phi: float = 0.0) -> tuple[int, int]:
        """Compensate a rotation of the head by an index shift (paper section II-B.2).

        ``d_theta`` (radians, positive to the right) and ``d_phi`` (radians, positive up)
        are the head's rotation relative to the world since the last call (e.g. from the
        vestibular estimate). A static object then appears at ``theta - d_theta``,
        ``phi - d_phi``, so the map content moves by minus that, in whole cells; the
        sub-cell remainder is accumulated (rounded to the nearest cell, so the map is never
        off by more than half a cell) and applied once it reaches a cell.

        Azimuth shifts are exact on a full circle (the content wraps; on a partial range
        cells shifted in take the prior). An elevation shift is exact only for a pure tilt
        seen at azimuth 0: a rotation about the horizontal X axis moves points at other
        azimuths along great circles, not along constant-azimuth lines, so the shift
        approximates it to first order near the line of sight, and it is wrong near the
        poles. Elevation cells shifted in from beyond the range take the prior.
        Returns the applied whole-cell shifts (azimuth, elevation) in cells.
        """
        for name, value in (("d_theta", d_theta), ("d_phi", d_phi)):
            if not math.isfinite(value):
                raise ValueError(f"{name} must be a finite angle in radians, got {value}")
        self._remainder[0] += d_theta / self._spec.d_theta
        self._remainder[1] += d_phi / self._spec.d_phi
        shifts = [int(round(r)) for r in self._remainder]
        self._remainder = [r - round(r) for r in self._remainder]
        if shifts != [0, 0]:
            for buf in (self._front, self._back):
                bof.shift_state(buf, self._spec, shifts[0], shifts[1], self._config, out=buf)
        return shifts[0], shifts[1]

    # ------------------------------------------------------------- persistence
    def save(self, path: str | os.PathLike) -> None:
        """Write the map to an HDF5 file atomically (see :mod:`bvm.persistence`)."""
        from bvm.persistence import save_state

        save_state(path, self._front, self._spec, self._config, self.rotation_remainder_cells)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "BVM":
        """Read a map written by :meth:`save`; ValueError for foreign or damaged files."""
        from bvm.persistence import load_state

        state, spec, config, remainder = load_state(path)
        bvm = cls(spec, config=config, state=state)
        bvm._remainder = [remainder[0], remainder[1]]
        return bvm

    def __repr__(self) -> str:
        return f"BVM(shape={self._spec.shape}, config={self._config})"
