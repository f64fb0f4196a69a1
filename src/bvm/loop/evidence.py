"""Explaining away audition's evidence by vision's ranging (a departure from the paper, docs/design.md).

Audition says *that* a source lies in a direction, not how far (a horizontal-plane calibration at
one distance has no range cue): question 1 of Fig. 6, taken cell by cell, raises every distance
cell of the directions a block points to. Vision then ranges the surface that holds the source,
but the filter's cells are independent (eqs. 6-8), so nothing revises the raises already given
to the other cells of the column: behind the talker they are occluded and never observed again,
in front of it the free-space evidence of every frame is fought by every new block. Under the
sensor model's own assumption that a source sits on matter, once a ranging sensor has found the
surface of a column, the auditory evidence of that column is explained by it.

The loop therefore keeps a *ledger* ``A`` ``(n_rho, n_theta, n_phi)`` of the log-ratio audition
has given each cell, ``A_c = sum_blocks log(P(Z|O_c=1) / P(Z|O_c=0))``, and after each step in
which a vision frame ranges a surface at distance index ``k*`` of a column, it takes the raise
back from every other cell ``c`` of that column: the cell's occupancy log-odds ``l_c`` (after the
step) become ``l_c - r_c`` (:func:`bvm.filter.revise_occupancy`, which keeps the cell's velocity
belief), with

    r_c = min(A_c, max(l_c, 0)),   A_c <- A_c - r_c                        (retraction)

Taking ``r_c`` off the log-odds is what the ratio ``exp(-r_c)`` would do to the occupancy; it is
not applied as a sensor update because under the joint prediction that would also revive the
velocity belief of the "empty" hypothesis, which the evidence had all but ruled out (the cell
would regain most of its raise at the next prediction). The bound is what the ledger cannot know (the
prediction's motion hypotheses and the state's saturation mean that ``A_c`` overstates the raise
a cell still holds): a cell is never taken below even odds by it, so evidence of emptiness is
never made up, and what is not taken back now stays in the ledger for the next frame. The
surface cell ``k*`` keeps its evidence (that is where the source is), cells with ``A_c <= 0``
are left alone, and directions vision does not range keep audition's raise: the burst from an
empty direction stays until the camera sees that direction empty (vision's free-space evidence
then removes it, as in the paper). Limitation: a source hidden behind a visible surface of the
same direction is attributed to that surface.

The same explanation holds for the blocks still to come: the ledger remembers, per direction,
what vision last found there, ``K`` ``(n_theta, n_phi)``: the index of the ranged surface, *free*
(seen empty to the map's reach: a source there lies beyond the map) or *unknown*. An auditory
likelihood is fused only at the cells that explanation leaves open: in a direction with a
surface, at the surface alone; in a direction seen free, nowhere; in an unknown one, at every
cell as before (:meth:`AuditoryLedger.explain`). A direction seen free also has the raises it
holds taken back (to even odds at most, vision's own free-space evidence does the rest). ``K``
is what the camera saw last, not what is there now: a source that walks into a direction seen
free is not heard into the map until the camera sees it (the map then follows vision). With
several frames in one step, each direction takes the newest frame's finding.

A surface is *ranged* in a column when the largest likelihood ratio of a vision frame along it is
at least :data:`RANGED_MIN_RATIO` (the cell holding the measured distance); a column is *seen free*
when a frame informs it and every ratio along it is below 1; an unseen column is ``(1, 1)``.

>>> import numpy as np
>>> from bvm.grid import GridSpec
>>> from bvm.map import BVM
>>> spec = GridSpec(n_rho=3, d_theta_deg=90.0, d_phi_deg=90.0)
>>> m, ledger = BVM(spec), AuditoryLedger(spec.shape)
>>> aud = np.ones((2, *spec.shape), np.float32); aud[1, :, 0, 0] = 4.0   # audition raises a column
>>> _ = m.step(*ledger.explain([aud]))
>>> vis = np.ones((2, *spec.shape), np.float32); vis[1, 1, 0, 0] = 10.0  # vision ranges its cell 1
>>> _ = m.step(vis)
>>> cells, p = ledger.take_back([vis], m.state)
>>> _ = m.revise_occupancy(cells, p)
>>> [round(float(p), 2) for p in m.occupancy[:, 0, 0]]   # cells 0 and 2 lose the raise, the surface keeps it
[0.5, 0.98, 0.5]
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numba import njit
from numpy.typing import NDArray

from bvm.filter import shift_grid


__all__ = ["RANGED_MIN_RATIO", "UNKNOWN", "FREE", "ranged_surface", "frame_findings", "newest_finding",
           "AuditoryLedger"]

#: Smallest likelihood ratio P(Z|O=1) / P(Z|O=0) of a vision frame's cell that counts as a ranged
#: surface (dimensionless; a stereo reading's measured cell is far above it, its free cells below 1).
RANGED_MIN_RATIO = 2.0
#: :func:`ranged_surface` codes besides a distance index: nothing found (column unseen, or seen
#: without a clear surface) and seen free to the map's reach.
UNKNOWN = -1
FREE = -2
#: Occupancy clip before the log-odds (keeps ``l`` finite for a saturated state).
_P_CLIP = 1e-6
_OPTS = dict(cache=True, error_model="numpy", fastmath={"nsz", "arcp", "contract"})


@njit(**_OPTS)
def _find_kernel(lik, min_ratio, out, informed):  # pragma: no cover - compiled; tested against a loop
    two, n_rho, n_t, n_p = lik.shape
    for j in range(n_t):
        for k in range(n_p):
            best, arg = -1.0, 0
            seen = False
            for i in range(n_rho):
                r = lik[1, i, j, k] / lik[0, i, j, k] if lik[0, i, j, k] > 0 else np.inf
                seen = seen or lik[1, i, j, k] != lik[0, i, j, k]
                if r > best:
                    best, arg = r, i
            out[j, k] = arg if best >= min_ratio else (FREE if best < 1.0 else UNKNOWN)
            informed[j, k] = seen


def ranged_surface(likelihood: NDArray[np.floating], *, min_ratio: float = RANGED_MIN_RATIO) -> NDArray[np.intp]:
    """What a ranging frame found in each column, ``(n_theta, n_phi)``: the distance index ``k*`` of the
    surface (the cell of largest ratio ``L[1] / L[0]``, if at least ``min_ratio``), :data:`FREE` where
    every cell's ratio is below 1, :data:`UNKNOWN` elsewhere (unseen, or no clear surface)."""
    return frame_findings(likelihood, min_ratio=min_ratio)[0]


def frame_findings(likelihood: NDArray[np.floating], *, min_ratio: float = RANGED_MIN_RATIO
                   ) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
    """:func:`ranged_surface` and the columns the frame informs at all (some cell's pair unequal)."""
    lik = np.ascontiguousarray(likelihood, dtype=np.float32)
    if lik.ndim != 4 or lik.shape[0] != 2:
        raise ValueError(f"a likelihood has shape (2, n_rho, n_theta, n_phi), got {lik.shape}")
    out = np.empty(lik.shape[2:], dtype=np.intp)
    informed = np.empty(lik.shape[2:], dtype=np.bool_)
    _find_kernel(lik, np.float32(min_ratio), out, informed)
    return out, informed


def newest_finding(findings: Sequence[NDArray[np.intp]]) -> NDArray[np.intp]:
    """One finding per column from a step's frames in time order: the newest that is not unknown."""
    out = findings[0].copy()
    for f in findings[1:]:
        out = np.where(f != UNKNOWN, f, out)
    return out


@njit(**_OPTS)
def _explain_kernel(lik, K, A, out):  # pragma: no cover - compiled; tested against a loop
    """out = lik with the explained cells at (1, 1); A += log(out[1] / out[0]); True if any explained."""
    two, n_rho, n_t, n_p = lik.shape
    any_explained = False
    for i in range(n_rho):
        for j in range(n_t):
            for k in range(n_p):
                f = K[j, k]
                if (f >= 0 and i != f) or f == FREE:
                    out[0, i, j, k] = 1.0
                    out[1, i, j, k] = 1.0
                    any_explained = True
                else:
                    l0, l1 = lik[0, i, j, k], lik[1, i, j, k]
                    out[0, i, j, k] = l0
                    out[1, i, j, k] = l1
                    if l0 != l1:
                        A[i, j, k] += math.log(l1 / l0)
    return any_explained


@njit(**_OPTS)
def _take_back_kernel(found, A, occ_state, p_clip, cells, p_new):  # pragma: no cover - compiled
    """Retraction at the explained cells with A > 0 of the found columns; returns the count written."""
    two, n_v, n_rho, n_t, n_p = occ_state.shape
    n = 0
    for j in range(n_t):
        for k in range(n_p):
            f = found[j, k]
            if f == UNKNOWN:
                continue
            for i in range(n_rho):
                if i == f or A[i, j, k] <= 0.0:
                    continue
                p = 0.0
                for v in range(n_v):
                    p += occ_state[1, v, i, j, k]
                p = min(max(p, p_clip), 1.0 - p_clip)
                l = math.log(p) - math.log(1.0 - p)
                r = min(A[i, j, k], max(l, 0.0))  # r = min(A, max(l, 0))
                if r <= 0.0:
                    continue
                A[i, j, k] -= r
                cells[n] = (i * n_t + j) * n_p + k
                p_new[n] = 1.0 / (1.0 + math.exp(r - l))  # log-odds l - r
                n += 1
    return n


class AuditoryLedger:
    """The ledger ``A`` of the module docstring, kept by :class:`bvm.loop.PerceptionLoop`."""

    def __init__(self, shape: tuple[int, int, int], *, min_ratio: float = RANGED_MIN_RATIO) -> None:
        if len(shape) != 3 or min(shape) < 1:
            raise ValueError(f"shape must be the grid's (n_rho, n_theta, n_phi), got {shape}")
        if not min_ratio > 1.0:
            raise ValueError(f"min_ratio must be a likelihood ratio > 1, got {min_ratio}")
        self.shape = tuple(int(n) for n in shape)
        self.min_ratio = float(min_ratio)
        self.A = np.zeros(self.shape, dtype=np.float32)
        self.K = np.full(self.shape[1:], UNKNOWN, dtype=np.intp)  # what vision last found, per direction
        self.seen = np.zeros(self.shape[1:], dtype=bool)  # directions some vision frame has informed
        self.empty = True  # nothing recorded yet: take_back has nothing to do

    def explain(self, audition: Sequence[NDArray[np.floating]]) -> list[NDArray[np.float32]]:
        """This step's auditory likelihoods ``(2, *shape)`` with the cells the directions' last findings
        explain set to ``(1, 1)`` (new arrays; the caller's are not modified); the log-ratios left
        are added to the ledger."""
        out = []
        for lik in audition:
            lik = np.ascontiguousarray(lik, dtype=np.float32)
            if lik.shape != (2, *self.shape):
                raise ValueError(f"an auditory likelihood has shape {(2, *self.shape)}, got {lik.shape}")
            res = np.empty_like(lik)
            _explain_kernel(lik, self.K, self.A, res)
            out.append(res)
            self.empty = False
        return out

    def take_back(self, vision: Sequence[NDArray[np.floating]], state: NDArray[np.float32]
                  ) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
        """The retraction after a step: flat cell indices ``(N,)`` and their new occupancy ``(N,)``
        (log-odds ``l - r``, ``r > 0``), for this step's vision likelihoods (in time order; each
        direction takes the newest frame's finding) and the map's ``state`` after the step; ``A`` is
        debited by ``r`` and the directions' findings ``K`` are updated."""
        if not vision:
            return np.zeros(0, np.intp), np.zeros(0, np.float64)
        frames = [frame_findings(lik, min_ratio=self.min_ratio) for lik in vision]
        found = newest_finding([f for f, _ in frames])
        self.K = newest_finding([self.K, found])
        for _, informed in frames:
            self.seen |= informed
        if self.empty:
            return np.zeros(0, np.intp), np.zeros(0, np.float64)
        n_max = int(np.count_nonzero(found != UNKNOWN)) * self.shape[0]
        cells = np.empty(n_max, dtype=np.intp)
        p_new = np.empty(n_max, dtype=np.float64)
        n = _take_back_kernel(found, self.A, np.asarray(state), _P_CLIP, cells, p_new)
        return cells[:n], p_new[:n]

    def shift(self, d_theta_cells: int, d_phi_cells: int, *, theta_wraps: bool) -> None:
        """Follow the map's rotation (:meth:`bvm.map.BVM.rotate`'s whole-cell shifts); directions shifted
        in from outside the grid are unknown."""
        if (d_theta_cells, d_phi_cells) == (0, 0):
            return
        self.A = shift_grid(self.A, d_theta_cells, d_phi_cells, theta_wraps=theta_wraps, fill=0.0)
        self.K = shift_grid(self.K, d_theta_cells, d_phi_cells, theta_wraps=theta_wraps, fill=UNKNOWN)
        self.seen = shift_grid(self.seen, d_theta_cells, d_phi_cells, theta_wraps=theta_wraps, fill=False)

    def mark_looked_at(self, near: NDArray[np.bool_]) -> None:
        """Count the directions ``near`` ``(n_theta, n_phi)`` as seen: the head has turned to verify
        them, whether or not the camera could range anything there (a textureless wall, say)."""
        self.seen |= near

    def unseen_heard(self, min_log_ratio: float) -> tuple[int, int, float] | None:
        """The direction ``(j_theta, k_phi, A)`` that audition has raised most, by its most raised
        cell ``A = max_i A[i, j, k]`` (nats), among those no vision frame has informed, if
        ``A >= min_log_ratio``; else None. What the loop's ``verify_heard`` looks at."""
        top = np.where(self.seen, -np.inf, self.A.max(axis=0))
        j, k = np.unravel_index(int(np.argmax(top)), top.shape)
        a = float(top[j, k])
        return (int(j), int(k), a) if a >= min_log_ratio else None
