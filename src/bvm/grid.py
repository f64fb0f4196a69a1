"""The egocentric log-spherical grid of the BVM (paper eqs. 1-2, docs/conventions.md section 2).

The grid is a pure description of space: it knows its edges, centres, volumes and
how to convert between Cartesian points, spherical coordinates and cell indices.
It holds no probabilities; sensor models produce arrays in its index space and the
filter (``bvm.filter``) consumes them.

Frame (docs/conventions.md section 1): X right, Y down, Z forward, origin at the cyclopean point.
Azimuth ``theta = atan2(X, Z)`` (positive to the right), elevation
``phi = atan2(-Y, hypot(X, Z))`` (positive up), distance ``rho = |(X, Y, Z)|``.

Arrays are laid out ``(rho, theta, phi)``; indices are zero-based. Cell ``(i, j, k)``
is the half-open box ``]rho_edges[i], rho_edges[i+1]] x ]theta_edges[j],
theta_edges[j+1]] x ]phi_edges[k], phi_edges[k+1]]``; the paper names a cell by its
far corner ``(log_b rho_edges[i+1], theta_edges[j+1], phi_edges[k+1])``.

>>> spec = GridSpec()
>>> spec.shape, spec.n_cells
((10, 360, 90), 324000)
>>> round(spec.b ** spec.n_rho, 6)  # b = (rho_max / rho_min)^(1/N)
2.5
>>> idx, inside = spec.points_to_index([[0.0, 0.0, 1.5]])  # 1.5 m straight ahead
>>> idx.tolist(), inside.tolist()
([[4, 179, 44]], [True])
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvm._config_io import checked_kwargs
from bvm.geometry import angles_to_direction

__all__ = ["GridSpec", "column_directions", "cartesian_cell_count", "cell_count_comparison", "MAX_CELLS"]

#: Tolerance (in units of one angular step) for "the step divides the range".
_DIVIDE_TOL = 1e-9
#: Largest grid accepted, cells: 100 times the paper's 324,000. A BVM holds three state
#: buffers of 14 float32 per cell (:data:`BVM_BYTES_PER_CELL`), 5.1 GiB at this size.
MAX_CELLS = 32_400_000
#: Bytes per cell of a :class:`bvm.map.BVM` (3 buffers x 2 x 7 float32).
BVM_BYTES_PER_CELL = 3 * 14 * 4


def _as_points(points: ArrayLike, name: str = "points") -> NDArray[np.float64]:
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim == 1 and arr.shape[0] == 3:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3) (X, Y, Z in metres); got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite coordinates")
    return arr


@dataclass(frozen=True)
class GridSpec:
    """Geometry of a log-spherical grid (paper eqs. 1-2).

    Parameters
    ----------
    n_rho : int
        Number N of log-distance partitions (>= 1).
    rho_min, rho_max : float
        Egocentric gap and reach in metres, ``0 < rho_min < rho_max``.
    theta_range_deg : (float, float)
        Azimuth range in degrees, a sub-interval of [-180, 180]; the full circle wraps.
    d_theta_deg : float
        Azimuth step in degrees; must divide the range.
    phi_range_deg : (float, float)
        Elevation range in degrees, a sub-interval of [-90, 90].
    d_phi_deg : float
        Elevation step in degrees; must divide the range.

    The log base is ``b = (rho_max / rho_min) ** (1 / n_rho)`` (docs/conventions.md section 2 explains
    why the paper's printed formula must be read this way), so that every cell has unit
    length in log-b space: ``log_b rho_max - log_b rho_min = N``.
    """

    n_rho: int = 10
    rho_min: float = 1.0
    rho_max: float = 2.5
    theta_range_deg: tuple[float, float] = (-180.0, 180.0)
    d_theta_deg: float = 1.0
    phi_range_deg: tuple[float, float] = (-90.0, 90.0)
    d_phi_deg: float = 2.0
    # Derived values, resolved once in __post_init__.
    n_theta: int = field(init=False, repr=False)
    n_phi: int = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if isinstance(self.n_rho, bool) or not isinstance(self.n_rho, (int, np.integer)):
            raise TypeError(f"n_rho must be an integer, got {self.n_rho!r}")
        if self.n_rho < 1:
            raise ValueError(f"n_rho must be >= 1, got {self.n_rho}")
        for name in ("rho_min", "rho_max", "d_theta_deg", "d_phi_deg"):
            value = getattr(self, name)
            if not np.isfinite(value):
                raise ValueError(f"{name} must be finite, got {value}")
        if self.rho_min <= 0:
            raise ValueError(f"rho_min must be > 0 metres (the egocentric gap), got {self.rho_min}")
        if self.rho_max <= self.rho_min:
            raise ValueError(f"rho_max ({self.rho_max} m) must exceed rho_min ({self.rho_min} m)")
        object.__setattr__(self, "theta_range_deg", tuple(float(v) for v in self.theta_range_deg))
        object.__setattr__(self, "phi_range_deg", tuple(float(v) for v in self.phi_range_deg))
        n_theta = self._count("theta", self.theta_range_deg, self.d_theta_deg, 180.0)
        n_phi = self._count("phi", self.phi_range_deg, self.d_phi_deg, 90.0)
        object.__setattr__(self, "n_rho", int(self.n_rho))
        object.__setattr__(self, "n_theta", n_theta)
        object.__setattr__(self, "n_phi", n_phi)
        n_cells = self.n_rho * n_theta * n_phi
        if n_cells > MAX_CELLS:
            raise ValueError(
                f"grid of {self.n_rho} x {n_theta:,} x {n_phi:,} = {n_cells:,} cells is too big: a BVM on it "
                f"needs {n_cells * BVM_BYTES_PER_CELL / 2**30:,.1f} GiB; the limit is {MAX_CELLS:,} cells "
                f"({MAX_CELLS * BVM_BYTES_PER_CELL / 2**30:.1f} GiB); use larger steps or fewer partitions"
            )

    @staticmethod
    def _count(name: str, rng: tuple[float, ...], step: float, limit: float) -> int:
        if len(rng) != 2:
            raise ValueError(f"{name}_range_deg must be a pair (min, max) in degrees, got {rng}")
        lo, hi = rng
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise ValueError(f"{name}_range_deg must be finite, got {rng}")
        if lo < -limit or hi > limit or hi <= lo:
            raise ValueError(
                f"{name}_range_deg must satisfy -{limit:g} <= min < max <= {limit:g}, got {rng}"
            )
        if step <= 0:
            raise ValueError(f"d_{name}_deg must be > 0 degrees, got {step}")
        ratio = (hi - lo) / step
        count = round(ratio)
        if count < 1 or abs(ratio - count) > _DIVIDE_TOL * max(1.0, ratio):
            raise ValueError(
                f"d_{name}_deg = {step:g} does not divide {name}_range_deg {rng} "
                f"(range / step = {ratio:g}); choose a step that divides the range"
            )
        return int(count)

    # ------------------------------------------------------------------ sizes
    @property
    def shape(self) -> tuple[int, int, int]:
        """Array shape ``(n_rho, n_theta, n_phi)``."""
        return (self.n_rho, self.n_theta, self.n_phi)

    @property
    def n_cells(self) -> int:
        return self.n_rho * self.n_theta * self.n_phi

    @property
    def b(self) -> float:
        """Log-distance base ``b = (rho_max / rho_min)^(1/N)``."""
        return (self.rho_max / self.rho_min) ** (1.0 / self.n_rho)

    @property
    def theta_min(self) -> float:
        return math.radians(self.theta_range_deg[0])

    @property
    def theta_max(self) -> float:
        return math.radians(self.theta_range_deg[1])

    @property
    def phi_min(self) -> float:
        return math.radians(self.phi_range_deg[0])

    @property
    def phi_max(self) -> float:
        return math.radians(self.phi_range_deg[1])

    @property
    def d_theta(self) -> float:
        """Azimuth step in radians."""
        return math.radians(self.d_theta_deg)

    @property
    def d_phi(self) -> float:
        """Elevation step in radians."""
        return math.radians(self.d_phi_deg)

    @property
    def theta_wraps(self) -> bool:
        """True when the azimuth range is the full circle (the grid wraps in theta)."""
        return abs((self.theta_range_deg[1] - self.theta_range_deg[0]) - 360.0) < 1e-9

    # ------------------------------------------------------------ edges/centres
    @property
    def rho_edges(self) -> NDArray[np.float64]:
        """``(n_rho + 1,)`` distance edges in metres: ``rho_min * b**i``."""
        return self.rho_min * self.b ** np.arange(self.n_rho + 1, dtype=np.float64)

    @property
    def theta_edges(self) -> NDArray[np.float64]:
        """``(n_theta + 1,)`` azimuth edges in radians."""
        return self.theta_min + self.d_theta * np.arange(self.n_theta + 1, dtype=np.float64)

    @property
    def phi_edges(self) -> NDArray[np.float64]:
        """``(n_phi + 1,)`` elevation edges in radians."""
        return self.phi_min + self.d_phi * np.arange(self.n_phi + 1, dtype=np.float64)

    @property
    def rho_centers(self) -> NDArray[np.float64]:
        """``(n_rho,)`` cell centres in log space: ``rho_min * b**(i + 1/2)`` metres."""
        return self.rho_min * self.b ** (np.arange(self.n_rho, dtype=np.float64) + 0.5)

    @property
    def theta_centers(self) -> NDArray[np.float64]:
        e = self.theta_edges
        return 0.5 * (e[:-1] + e[1:])

    @property
    def phi_centers(self) -> NDArray[np.float64]:
        e = self.phi_edges
        return 0.5 * (e[:-1] + e[1:])

    @property
    def far_corners(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """The paper's cell index C = (log_b rho_max, theta_max, phi_max) per axis."""
        log_rho = np.log(self.rho_edges[1:]) / np.log(self.b)
        return log_rho, self.theta_edges[1:], self.phi_edges[1:]

    def cell_volumes(self) -> NDArray[np.float64]:
        """``(n_rho, n_theta, n_phi)`` cell volumes in cubic metres.

        ``V = (rho_hi^3 - rho_lo^3) / 3 * d_theta * (sin phi_hi - sin phi_lo)``.
        """
        r = self.rho_edges
        radial = (r[1:] ** 3 - r[:-1] ** 3) / 3.0
        p = self.phi_edges
        polar = np.sin(p[1:]) - np.sin(p[:-1])
        vol = radial[:, None, None] * self.d_theta * polar[None, None, :]
        return np.broadcast_to(vol, self.shape).copy()

    def cell_centers_cartesian(self) -> NDArray[np.float64]:
        """``(3, n_rho, n_theta, n_phi)`` Cartesian cell centres (X, Y, Z) in metres."""
        rho, theta, phi = np.meshgrid(
            self.rho_centers, self.theta_centers, self.phi_centers, indexing="ij"
        )
        return np.stack(spherical_to_cartesian(rho, theta, phi))

    # -------------------------------------------------------------- conversion
    def wrap_theta(self, theta: ArrayLike) -> NDArray[np.float64]:
        """Wrap azimuths (radians) into ``]theta_min, theta_min + 2 pi]``."""
        t = np.asarray(theta, dtype=np.float64)
        two_pi = 2.0 * math.pi
        return self.theta_min + two_pi - np.mod(self.theta_min - t, two_pi)

    def spherical_to_index(
        self, rho: ArrayLike, theta: ArrayLike, phi: ArrayLike
    ) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        """Cell indices of spherical coordinates (metres, radians).

        Returns ``(idx, inside)``: ``idx`` has shape ``(n, 3)`` (rho, theta, phi indices);
        rows where ``inside`` is False lie outside the grid and hold ``-1``. Nothing is
        clamped silently.
        """
        rho = np.atleast_1d(np.asarray(rho, dtype=np.float64))
        theta = np.atleast_1d(np.asarray(theta, dtype=np.float64))
        phi = np.atleast_1d(np.asarray(phi, dtype=np.float64))
        rho, theta, phi = np.broadcast_arrays(rho, theta, phi)
        rho, theta, phi = rho.ravel(), theta.ravel(), phi.ravel()
        if not (np.all(np.isfinite(rho)) and np.all(np.isfinite(theta)) and np.all(np.isfinite(phi))):
            raise ValueError("spherical coordinates contain NaN or infinite values")
        with np.errstate(divide="ignore", invalid="ignore"):
            # Half-open ]lo, hi]: index = ceil((x - lo) / step) - 1.
            i = np.ceil(np.log(np.maximum(rho, 1e-300) / self.rho_min) / math.log(self.b)) - 1
        if self.theta_wraps:
            theta = self.wrap_theta(theta)
        j = np.ceil((theta - self.theta_min) / self.d_theta) - 1
        k = np.ceil((phi - self.phi_min) / self.d_phi) - 1
        # Points exactly on the lower boundary of a non-wrapping axis belong to no cell
        # (the interval is open there), except elevation -90 deg, the pole, kept in cell 0.
        if self.phi_range_deg[0] == -90.0:
            k = np.where(phi <= self.phi_min, 0, k)
        inside = (
            (rho > self.rho_min) & (rho <= self.rho_max)
            & (i >= 0) & (i < self.n_rho)
            & (j >= 0) & (j < self.n_theta)
            & (k >= 0) & (k < self.n_phi)
        )
        idx = np.stack([i, j, k], axis=1)
        idx = np.where(inside[:, None], idx, -1).astype(np.int64)
        return idx, inside

    def points_to_index(self, points: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.bool_]]:
        """Cell indices of Cartesian points ``(n, 3)`` in metres; see :meth:`spherical_to_index`."""
        rho, theta, phi = cartesian_to_spherical(_as_points(points))
        return self.spherical_to_index(rho, theta, phi)

    def index_to_spherical(
        self, idx: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Centres ``(rho, theta, phi)`` of cells given as an ``(n, 3)`` integer array."""
        idx = np.asarray(idx)
        if idx.ndim == 1:
            idx = idx[None, :]
        if idx.ndim != 2 or idx.shape[1] != 3 or not np.issubdtype(idx.dtype, np.integer):
            raise ValueError(f"idx must be an (n, 3) integer array, got {idx.shape} {idx.dtype}")
        for axis, n in enumerate(self.shape):
            if np.any((idx[:, axis] < 0) | (idx[:, axis] >= n)):
                raise ValueError(f"idx axis {axis} out of range [0, {n})")
        return (
            self.rho_centers[idx[:, 0]],
            self.theta_centers[idx[:, 1]],
            self.phi_centers[idx[:, 2]],
        )

    def to_dict(self) -> dict[str, object]:
        """The constructor arguments, for saving next to results."""
        return {
            "n_rho": self.n_rho,
            "rho_min": self.rho_min,
            "rho_max": self.rho_max,
            "theta_range_deg": list(self.theta_range_deg),
            "d_theta_deg": self.d_theta_deg,
            "phi_range_deg": list(self.phi_range_deg),
            "d_phi_deg": self.d_phi_deg,
        }

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> "GridSpec":
        """Inverse of :meth:`to_dict`; unknown or missing keys and wrong types are named."""
        return cls(**checked_kwargs(cls, d))


def cartesian_to_spherical(
    points: ArrayLike,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(n, 3)`` points (X right, Y down, Z forward; metres) to ``(rho, theta, phi)``.

    >>> r, t, p = cartesian_to_spherical([[1.0, 0.0, 1.0]])
    >>> round(float(r[0]), 4), round(math.degrees(float(t[0])), 4), float(p[0])
    (1.4142, 45.0, 0.0)
    """
    pts = _as_points(points)
    x, y, z = pts[:, 0], pts[:, 1], pts[:, 2]
    rho = np.sqrt(x * x + y * y + z * z)
    theta = np.arctan2(x, z)
    # atan2 gives -pi for (x = -0, z < 0); the azimuth interval is (-pi, pi].
    theta = np.where(theta <= -math.pi, math.pi, theta)
    phi = np.arctan2(-y, np.hypot(x, z)) + 0.0  # + 0.0 turns -0.0 into 0.0
    return rho, theta, phi


def spherical_to_cartesian(
    rho: ArrayLike, theta: ArrayLike, phi: ArrayLike
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Inverse of :func:`cartesian_to_spherical`; returns ``(X, Y, Z)`` arrays in metres."""
    rho = np.asarray(rho, dtype=np.float64)
    theta = np.asarray(theta, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    cos_phi = np.cos(phi)
    return rho * cos_phi * np.sin(theta), -rho * np.sin(phi), rho * cos_phi * np.cos(theta)


@lru_cache(maxsize=8)
def column_directions(spec: GridSpec) -> NDArray[np.float64]:
    """``(n_theta, n_phi, 3)`` unit vectors of the grid's column centres (map frame; cached per
    grid, read-only)."""
    d = angles_to_direction(*np.meshgrid(spec.theta_centers, spec.phi_centers, indexing="ij"))
    d.flags.writeable = False
    return d


def cartesian_cell_count(spec: GridSpec, *, cell_size_m: float = 0.04) -> dict[str, int]:
    """Cells of regular Cartesian grids covering the region of a full-sphere ``spec``.

    Returns two counts for cubic cells of side ``cell_size_m``:

    - ``"bounding_cube"``: the paper's arithmetic (section IV-B), the cube of side
      ``2 rho_max`` enclosing the map minus a cube of side ``rho_min`` for the egocentric
      gap, ``((2 rho_max)^3 - rho_min^3) / s^3``; for the paper's grid and 40 mm cells it
      gives exactly the quoted 1,937,500.
    - ``"spherical_shell"``: the tightest count, the shell's volume over the cell volume,
      ``4/3 pi (rho_max^3 - rho_min^3) / s^3``.
    """
    if not cell_size_m > 0:
        raise ValueError(f"cell_size_m must be > 0 metres, got {cell_size_m}")
    s3 = cell_size_m**3
    cube = ((2.0 * spec.rho_max) ** 3 - spec.rho_min**3) / s3
    shell = 4.0 / 3.0 * math.pi * (spec.rho_max**3 - spec.rho_min**3) / s3
    return {"bounding_cube": int(round(cube)), "spherical_shell": int(round(shell))}


def cell_count_comparison(spec: GridSpec | None = None, *, cell_size_m: float = 0.04) -> dict[str, float]:
    """Reproduce the paper's efficiency claim (section IV-B): BVM cells vs. a Cartesian grid.

    >>> c = cell_count_comparison()
    >>> int(c["bvm_cells"]), int(c["cartesian_bounding_cube"]), round(c["reduction"], 2)
    (324000, 1937500, 5.98)
    """
    spec = GridSpec() if spec is None else spec
    counts = cartesian_cell_count(spec, cell_size_m=cell_size_m)
    return {
        "bvm_cells": float(spec.n_cells),
        "cartesian_bounding_cube": float(counts["bounding_cube"]),
        "cartesian_spherical_shell": float(counts["spherical_shell"]),
        "reduction": counts["bounding_cube"] / spec.n_cells,
    }
