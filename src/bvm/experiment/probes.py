"""Unit-level probes of the map as a short-term memory: does static evidence persist, is motion found?

Two synthetic set-ups on a small grid, with the likelihood ratios of a confident stereo reading
(``RATIO`` for the surface, ``1 / RATIO`` for the free cells in front of it), used to choose and
check :class:`bvm.filter.FilterConfig` (docs/design.md, "Departures from the printed equations";
``benchmarks/bench_memory.py`` prints the table over ``p_still``, ``prediction`` and ``eps``):

- :func:`static_object_persistence`: a block of cells seen for a while, then out of view while
  the surroundings are seen free; the smallest occupancy left in the block.
- :func:`moving_blob_tracking`: a blob moving one azimuth cell per step with everything else
  in view seen free; per step, the smallest ``P(V = +theta)`` and ``P(O = 1)`` over the blob.

>>> from bvm.filter import FilterConfig
>>> round(static_object_persistence(FilterConfig(), seconds_unseen=10.0), 2)
0.94
>>> p_move, _ = moving_blob_tracking(FilterConfig(), n_steps=10)
>>> int((p_move > 0.8).argmax()) + 1      # steps until the motion is found
6
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from bvm.filter import FilterConfig
from bvm.grid import GridSpec
from bvm.map import BVM

__all__ = ["static_object_persistence", "free_space_in_front", "moving_blob_tracking", "PROBE_RATE_HZ", "RATIO"]

#: Steps per second of the probes (the experiments' map rate).
PROBE_RATE_HZ = 10.0
#: Likelihood ratio of a confident stereo reading: ``RATIO`` at the surface, ``1 / RATIO`` in front.
RATIO = 10.0
_STATIC_GRID = GridSpec(n_rho=10, theta_range_deg=(-180.0, 180.0), d_theta_deg=10.0,
                        phi_range_deg=(-20.0, 20.0), d_phi_deg=4.0)
#: The static block: distance cells 4-5, azimuth columns 16-18, elevation cells 4-5.
_OBJECT = (slice(4, 6), slice(16, 19), slice(4, 6))
_IN_FRONT = (slice(0, 4), slice(16, 19), slice(4, 6))
_BLOB_GRID = GridSpec(n_rho=10, theta_range_deg=(-180.0, 180.0), d_theta_deg=5.0,
                      phi_range_deg=(-20.0, 20.0), d_phi_deg=4.0)


def _seen_object() -> NDArray[np.float32]:
    L = np.ones((2, *_STATIC_GRID.shape), np.float32)
    L[1][_OBJECT] = RATIO
    L[1][_IN_FRONT] = 1.0 / RATIO
    return L


def _view_elsewhere() -> NDArray[np.float32]:
    """The gaze has left: the surroundings (azimuth columns 10-24) seen free, the object's columns out of view."""
    L = np.ones((2, *_STATIC_GRID.shape), np.float32)
    L[1][:, 10:25, :] = 1.0 / RATIO
    L[:, :, 16:19, 4:6] = 1.0
    return L


def static_object_persistence(config: FilterConfig, *, seconds_seen: float = 2.0, seconds_unseen: float,
                              surroundings_seen: bool = True) -> float:
    """The smallest ``P(O = 1)`` in a static block seen for ``seconds_seen`` (s), then out of view for
    ``seconds_unseen`` (s) while its surroundings are seen free (``surroundings_seen``) or nothing
    is observed (predictions only)."""
    m = BVM(_STATIC_GRID, config=config)
    seen = _seen_object()
    for _ in range(int(round(seconds_seen * PROBE_RATE_HZ))):
        m.step(seen)
    elsewhere = _view_elsewhere()
    for _ in range(int(round(seconds_unseen * PROBE_RATE_HZ))):
        if surroundings_seen:
            m.step(elsewhere)
        else:
            m.predict()
    return float(m.occupancy[_OBJECT].min())


def free_space_in_front(config: FilterConfig, *, seconds_unseen: float) -> float:
    """The largest ``P(O = 1)`` of the free cells in front of the block of :func:`static_object_persistence`."""
    m = BVM(_STATIC_GRID, config=config)
    seen, elsewhere = _seen_object(), _view_elsewhere()
    for _ in range(int(round(2.0 * PROBE_RATE_HZ))):
        m.step(seen)
    for _ in range(int(round(seconds_unseen * PROBE_RATE_HZ))):
        m.step(elsewhere)
    return float(m.occupancy[_IN_FRONT].max())


def moving_blob_tracking(config: FilterConfig, *, n_steps: int, ratio: float = RATIO
                         ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A 2 x 2 x 2 blob moving +1 azimuth cell per step, everything else in view seen free.

    Returns per step the smallest ``P(V = +theta)`` and the smallest ``P(O = 1)`` over the blob's cells.
    """
    m = BVM(_BLOB_GRID, config=config)
    p_move, occ = [], []
    for k in range(n_steps):
        L = np.ones((2, *_BLOB_GRID.shape), np.float32)
        L[1] = 1.0 / ratio
        blob = (slice(4, 6), slice(20 + k, 22 + k), slice(4, 6))
        L[1][blob] = ratio
        m.step(L)
        p_move.append(float(m.velocity[3][blob].min()))  # VELOCITIES[3] = +theta
        occ.append(float(m.occupancy[blob].min()))
    return np.array(p_move), np.array(occ)
