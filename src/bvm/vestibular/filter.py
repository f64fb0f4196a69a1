"""``VestibularFilter``: the thin stateful class over the vestibular kernels.

Inputs are the IMU's raw readings: gyro ``(3,)`` in rad/s, accelerometer ``(3,)`` specific
force in m/s^2 (**+g upward at rest**: an IMU lying flat and still reads ``[0, 0, +9.81]``),
time steps in seconds. Outputs are in the gravity-aligned world frame (``+z`` up, heading
zero at the first usable sample). See :mod:`bvm.vestibular.model` for the model.

Handling of bad input (documented, never silent):

- wrong shapes, non-finite or non-positive ``dt``, timestamps that are not strictly increasing
  (duplicates, out of order): ``ValueError`` naming the first bad index;
- a NaN in a gyro sample: Omega follows its prior for that step (with the ``"process"`` prior
  the rotation goes on at the last estimated rate, decaying with ``omega_time_constant_s``); a
  NaN in an accelerometer sample: no velocity evidence from it (the velocity's variance grows
  by ``(g dt)^2``); before the first accelerometer sample within ``accel_gate_m_s2`` of g the
  estimate is NaN (``initialized`` False);
- saturated gyro components (at the known ``gyro_range_rad_s``, or at a range learnt from a
  plateau): a censored update, and a warning once;
- units and dead sensors, each reported once from robust statistics
  (:mod:`bvm.vestibular.checks`): an accelerometer in g (``run`` raises), a gyro in deg/s, a
  free fall or an all-zero accelerometer;
- steps longer than ``max_gap_s``: integrated with a warning.

>>> import numpy as np
>>> f = VestibularFilter(method="gaussian")
>>> est = None
>>> for _ in range(100):
...     est = f.update([0.0, 0.0, 0.5], [0.0, 0.0, 9.80665], 0.01)
>>> round(float(np.degrees(2 * np.arctan2(est.orientation[3], est.orientation[0]))), 1)  # 99 steps * 0.005 rad
28.4
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from bvm.vestibular import quaternion as Q
from bvm.vestibular.bias import bias_track
from bvm.vestibular.checks import CHECK_WINDOW_SAMPLES, G_UNITS_NORM_RANGE, InputMonitor
from bvm.vestibular.config import VestibularConfig
from bvm.vestibular.gaussian import eskf_init, eskf_run
from bvm.vestibular.model import SAT_CLIPPED, SAT_LEARNT, omega_track, saturation_state
from bvm.vestibular.particle import liu_west_coefficients, particle_init, particle_run

__all__ = ["VestibularFilter", "VestibularEstimate", "VestibularTrack", "METHODS"]

#: Inference methods: the error-state Kalman filter and the (Rao-Blackwellised) particle filter.
METHODS = ("gaussian", "particle")


@dataclass(frozen=True)
class VestibularEstimate:
    """The filter's answer after one sample (all in SI units).

    orientation : (4,) body-to-world quaternion ``[w, x, y, z]`` of the IMU in the gravity-aligned world.
    orientation_cov_rad2 : (3, 3) covariance of the rotation error ``log(q_hat^-1 q)`` (IMU frame).
    angular_velocity_rad_s : (3,) and angular_velocity_cov_rad2_s2 : (3, 3), IMU frame.
    linear_acceleration_m_s2 : (3,) ``A = Upsilon - Theta^-1 [0, 0, g]`` (IMU frame); NaN without
        an accelerometer sample.
    gyro_bias_rad_s, gyro_bias_std_rad_s : (3,) the bias estimate subtracted from the gyro.
    accel_used : whether the accelerometer sample entered the update (finite, after initialisation).
    still : whether the sample counts as rest (bias evidence, zero-velocity update).
    initialized : False until the first usable accelerometer sample (then everything above is NaN).
    ess : effective sample size after the update (particle filter; NaN for the Gaussian method).
    gyro_saturated : whether a gyro component was treated as saturated.
    """

    orientation: NDArray[np.float64]
    orientation_cov_rad2: NDArray[np.float64]
    angular_velocity_rad_s: NDArray[np.float64]
    angular_velocity_cov_rad2_s2: NDArray[np.float64]
    linear_acceleration_m_s2: NDArray[np.float64]
    gyro_bias_rad_s: NDArray[np.float64]
    gyro_bias_std_rad_s: NDArray[np.float64]
    accel_used: bool
    still: bool
    initialized: bool
    ess: float
    gyro_saturated: bool = False

    @property
    def rotation_matrix(self) -> NDArray[np.float64]:
        """(3, 3) body-to-world rotation of :attr:`orientation`."""
        return Q.quat_to_matrix(self.orientation)

    @property
    def orientation_std_rad(self) -> NDArray[np.float64]:
        """(3,) per-axis std (rad) of the rotation error, IMU frame."""
        return np.sqrt(np.diag(self.orientation_cov_rad2))


@dataclass(frozen=True)
class VestibularTrack:
    """Batch output of :meth:`VestibularFilter.run`: the fields of :class:`VestibularEstimate`
    stacked over ``n`` samples (leading axis), plus ``t_s``. Rows before the first usable
    accelerometer sample are NaN.
    """

    t_s: NDArray[np.float64]
    orientation: NDArray[np.float64]
    orientation_cov_rad2: NDArray[np.float64]
    angular_velocity_rad_s: NDArray[np.float64]
    angular_velocity_cov_rad2_s2: NDArray[np.float64]
    linear_acceleration_m_s2: NDArray[np.float64]
    gyro_bias_rad_s: NDArray[np.float64]
    gyro_bias_std_rad_s: NDArray[np.float64]
    accel_used: NDArray[np.bool_]
    still: NDArray[np.bool_]
    ess: NDArray[np.float64]
    gyro_saturated: NDArray[np.bool_]


def _vec3(x: ArrayLike, name: str) -> NDArray[np.float64]:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a numeric array of shape (3,); got {type(x).__name__}") from exc
    if a.shape != (3,):
        raise ValueError(f"{name} must have shape (3,) (x, y, z); got {a.shape}")
    return a


def _arr_n3(x: ArrayLike, name: str) -> NDArray[np.float64]:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{name} must be a numeric array of shape (n, 3)") from exc
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"{name} must have shape (n, 3) (one x, y, z row per sample); got {a.shape}")
    return np.ascontiguousarray(a)


class VestibularFilter:
    """Bayesian head-rotation estimate from a gyroscope and an accelerometer (paper Fig. 7).

    Parameters
    ----------
    config : VestibularConfig
    method : {"gaussian", "particle"}
        ``"gaussian"``: the error-state Kalman filter (the default: accurate and fast);
        ``"particle"``: the particle filter on quaternions, Rao-Blackwellised in the velocity
        (``config.n_particles``, systematic resampling on low ESS with a Liu-West kernel move),
        the model's sampling-based reference.
    rng : numpy.random.Generator, optional
        Randomness of the particle filter. Give ``rng`` or ``seed``, not both.
    seed : int, optional
        Seed for a fresh ``numpy.random.default_rng``; default 0 (deterministic).
    """

    def __init__(self, config: VestibularConfig | None = None, *, method: str = "gaussian",
                 rng: np.random.Generator | None = None, seed: int | None = None) -> None:
        if config is None:
            config = VestibularConfig()
        if not isinstance(config, VestibularConfig):
            raise TypeError(f"config must be a VestibularConfig; got {type(config).__name__}")
        if method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}; got {method!r}")
        if rng is not None and seed is not None:
            raise ValueError("give rng or seed, not both")
        if rng is not None and not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator; got {type(rng).__name__}")
        self.config = config
        self.method = method
        self._rng = rng if rng is not None else np.random.default_rng(0 if seed is None else seed)
        self._warned: set[str] = set()
        self.reset()

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget everything (the next usable sample initialises the orientation)."""
        c = self.config
        self._bias = np.zeros(3)
        self._bias_var = np.full(3, c.initial_bias_std_rad_s**2)
        self._still_timer = np.zeros(1)
        self._om_m = np.zeros(3)
        self._om_p = np.full(3, c.omega_prior_std_rad_s**2)
        self._sat = saturation_state(c.gyro_range_rad_s)
        self._monitor = InputMonitor(c)
        self._initialized = False
        self._q_est = Q.IDENTITY.copy()
        self._q = self._w = self._omega = self._vel = self._pv = None
        self._v = self._P = None

    @property
    def initialized(self) -> bool:
        """True once a usable accelerometer sample has set the initial tilt."""
        return self._initialized

    def _warn(self, key: str, message: str) -> None:
        if key not in self._warned:
            self._warned.add(key)
            warnings.warn(message, UserWarning, stacklevel=3)

    def _omega_args(self) -> tuple:
        c = self.config
        return (c.gyro_noise_density_rad_s_sqrt_hz, c.gyro_scale_noise_density_sqrt_s,
                c.orientation_random_walk_rad_sqrt_s, c.omega_prior_std_rad_s,
                c.omega_time_constant_s, c.omega_model == "perceptual",
                c.gyro_range_rad_s if c.gyro_range_rad_s is not None else 0.0,
                c.saturation_plateau_samples, c.saturation_min_rate_rad_s)

    def _velocity_args(self) -> tuple:
        c = self.config
        return (c.gravity_m_s2, c.accel_noise_density_m_s2_sqrt_hz, c.velocity_density_m_s_sqrt_s,
                c.rest_velocity_density_m_s_sqrt_s)

    def _saturation_warnings(self, flags: NDArray[np.int64]) -> None:
        if not flags.any():
            return
        c = self.config
        if np.any(flags & SAT_LEARNT):
            self._warn("saturation_learnt", f"gyro saturation detected: {c.saturation_plateau_samples} identical "
                       f"readings at {self._sat[0]:.4g} rad/s; readings at >= 99.9 % of it are treated as bounds "
                       f"(censored update) from now on. Set VestibularConfig.gyro_range_rad_s if the range is known")
        if c.gyro_range_rad_s is not None and np.any(flags & SAT_CLIPPED):
            self._warn("saturation", f"{int(np.count_nonzero(flags & SAT_CLIPPED))} gyro sample(s) at >= 99.9 % "
                       f"of gyro_range_rad_s={c.gyro_range_rad_s}: treated as saturated (censored update)")

    def _report(self, findings: dict[str, str]) -> None:
        for key, msg in findings.items():
            self._warn(key, msg)

    def _initialize(self, accel: NDArray) -> None:
        c = self.config
        q0 = Q.tilt_quaternion(accel)
        if self.method == "particle":
            self._q, self._w, self._omega, self._vel, self._pv = particle_init(
                q0, c.initial_tilt_std_rad, c.initial_velocity_std_m_s, c.n_particles, self._rng)
        else:
            self._q, self._v, self._P = eskf_init(q0, c.initial_tilt_std_rad, c.initial_velocity_std_m_s)
        self._q_est = q0.copy()
        self._initialized = True

    # ------------------------------------------------------------------ the one processing path
    def _process(self, gyro: NDArray[np.float64], accel: NDArray[np.float64], dt: NDArray[np.float64],
                 bias_ext: NDArray[np.float64] | None, bias_var_ext: NDArray[np.float64] | None
                 ) -> VestibularTrack:
        """Continue the stream with ``n`` validated samples; returns the track (``t_s`` = cumulative
        ``dt`` from 0)."""
        c = self.config
        n = gyro.shape[0]
        self._report(self._monitor.push(gyro, accel, dt))
        gyro_ok = np.all(np.isfinite(gyro), axis=1)
        accel_ok = np.all(np.isfinite(accel), axis=1)
        acc = np.ascontiguousarray(np.where(accel_ok[:, None], accel, 0.0))
        a_norm = np.sqrt(np.sum(acc * acc, axis=1))
        gyro0 = np.ascontiguousarray(np.where(gyro_ok[:, None], gyro, 0.0))
        if bias_ext is not None:
            self._bias, self._bias_var = bias_ext.copy(), bias_var_ext.copy()
        b, bv, still = bias_track(self._bias, self._bias_var, self._still_timer, gyro0, gyro_ok, a_norm, accel_ok, dt,
                                  c.gravity_m_s2, c.bias_walk_density_rad_s_sqrt_s, c.gyro_noise_density_rad_s_sqrt_hz,
                                  c.rest_motion_std_rad_s, c.rest_gyro_threshold_rad_s, c.rest_accel_threshold_m_s2,
                                  c.rest_min_duration_s, bias_ext is None)
        self._bias, self._bias_var = b[-1].copy(), bv[-1].copy()
        om, ov, flags = omega_track(self._om_m, self._om_p, self._sat, gyro0, gyro_ok, dt, b, bv,
                                    *self._omega_args())
        self._saturation_warnings(flags)
        out_q = np.full((n, 4), np.nan)
        out_cov = np.full((n, 3, 3), np.nan)
        out_o = np.full((n, 3), np.nan)
        out_ocov = np.full((n, 3, 3), np.nan)
        out_a = np.full((n, 3), np.nan)
        out_ess = np.full(n, np.nan)
        used = accel_ok.copy()
        k0 = 0
        if not self._initialized:
            usable = np.flatnonzero(accel_ok & (np.abs(a_norm - c.gravity_m_s2) <= c.accel_gate_m_s2))
            k0 = int(usable[0]) if usable.size else n
            used[:k0] = False
            if k0 < n:
                self._initialize(accel[k0])
                R = Q.quat_to_matrix(self._q_est)
                if self.method == "particle":
                    d = Q.multiply(Q.conj(self._q_est)[None], self._q)
                    e = 2.0 * np.where(d[:, :1] >= 0, 1.0, -1.0) * d[:, 1:]  # first-order log, as the kernel
                    out_cov[k0], out_ess[k0] = e.T @ e / e.shape[0], float(c.n_particles)
                else:
                    out_cov[k0] = R.T @ self._P[:3, :3] @ R
                out_q[k0], out_a[k0] = self._q_est, accel[k0] - R[2] * c.gravity_m_s2
                out_o[k0], out_ocov[k0] = om[k0], np.diag(ov[k0])
                k0 += 1
        s = slice(k0, n)
        if k0 < n:
            args = (om[s], ov[s], dt[s], acc[s], accel_ok[s], still[s], *self._velocity_args())
            if self.method == "particle":
                lw_a, lw_h = liu_west_coefficients(c.jitter_discount)
                res = particle_run(self._q, self._w, self._omega, self._vel, self._pv, self._q_est, *args,
                                   c.resample_ess_fraction, lw_a, lw_h, self._rng)
                out_q[s], out_cov[s], out_o[s], out_ocov[s], out_a[s], out_ess[s] = res[:6]
            else:
                out_q[s], out_cov[s], out_a[s] = eskf_run(self._q, self._v, self._P, *args)
                out_o[s] = om[s]
                out_ocov[s] = ov[s][:, :, None] * np.eye(3)[None]
            self._q_est = out_q[n - 1].copy()
        t = np.cumsum(dt) - dt[0]
        return VestibularTrack(t, out_q, out_cov, out_o, out_ocov, out_a, b, np.sqrt(bv), used, still, out_ess,
                               (flags & SAT_CLIPPED).astype(bool))

    @staticmethod
    def _check_dt(dt: NDArray[np.float64]) -> None:
        bad = np.flatnonzero(~(np.isfinite(dt) & (dt > 0)))
        if bad.size:
            raise ValueError(f"dt_s must be finite and > 0 seconds (duplicate or out-of-order sample?); got "
                             f"{dt[bad[0]]!r} at index {int(bad[0])}")

    def _check_external_bias(self, bias: ArrayLike | None, var: ArrayLike | None):
        if (bias is None) != (var is None):
            raise ValueError("give both gyro_bias_rad_s and gyro_bias_var_rad2_s2, or neither")
        if bias is None:
            return None, None
        b = _vec3(bias, "gyro_bias_rad_s")
        v = _vec3(var, "gyro_bias_var_rad2_s2")
        if not (np.all(np.isfinite(b)) and np.all(np.isfinite(v)) and np.all(v >= 0)):
            raise ValueError("gyro_bias_rad_s must be finite and gyro_bias_var_rad2_s2 finite and >= 0 ((rad/s)^2)")
        return b, v

    def _gap_warning(self, dt: NDArray[np.float64]) -> None:
        big = np.flatnonzero(dt > self.config.max_gap_s)
        if big.size:
            warnings.warn(f"{big.size} gap(s) > max_gap_s={self.config.max_gap_s} s (largest {dt.max():.3g} s at "
                          f"index {int(big[0])}): gyro held over the gaps", UserWarning, stacklevel=3)

    # ------------------------------------------------------------------ streaming
    def update(self, gyro_rad_s: ArrayLike, accel_m_s2: ArrayLike, dt_s: float, *,
               gyro_bias_rad_s: ArrayLike | None = None,
               gyro_bias_var_rad2_s2: ArrayLike | None = None) -> VestibularEstimate:
        """Process one sample taken ``dt_s`` seconds after the previous one.

        The first usable sample initialises the tilt from the accelerometer (its ``dt_s`` and
        gyro reading move nothing); heading starts at 0. ``gyro_bias_rad_s`` (3,) and
        ``gyro_bias_var_rad2_s2`` (3,): a bias estimated elsewhere (e.g. from the joint encoders,
        :class:`bvm.vestibular.base.BaseMotion`), used instead of the filter's own stillness estimate.
        """
        gyro = _vec3(gyro_rad_s, "gyro_rad_s")
        accel = _vec3(accel_m_s2, "accel_m_s2")
        if isinstance(dt_s, (bool, np.bool_)) or not isinstance(dt_s, (int, float, np.integer, np.floating)):
            raise TypeError(f"dt_s must be a number of seconds; got {type(dt_s).__name__}")
        dt = np.array([float(dt_s)])
        self._check_dt(dt)
        b, v = self._check_external_bias(gyro_bias_rad_s, gyro_bias_var_rad2_s2)
        self._gap_warning(dt)
        tr = self._process(gyro[None], accel[None], dt, b, v)
        return VestibularEstimate(tr.orientation[0], tr.orientation_cov_rad2[0], tr.angular_velocity_rad_s[0],
                                  tr.angular_velocity_cov_rad2_s2[0], tr.linear_acceleration_m_s2[0],
                                  tr.gyro_bias_rad_s[0], tr.gyro_bias_std_rad_s[0], bool(tr.accel_used[0]),
                                  bool(tr.still[0]), self._initialized, float(tr.ess[0]),
                                  bool(tr.gyro_saturated[0]))

    def update_batch(self, gyro_rad_s: ArrayLike, accel_m_s2: ArrayLike, dt_s: ArrayLike, *,
                     gyro_bias_rad_s: ArrayLike | None = None,
                     gyro_bias_var_rad2_s2: ArrayLike | None = None) -> VestibularTrack:
        """Continue the stream with ``n`` samples at once: the same as ``n`` calls of :meth:`update`
        (``dt_s`` (n,) the step before each sample), but the kernels run over the whole chunk.
        An external bias holds for the whole chunk. The track's ``t_s`` is the cumulative ``dt_s``
        from 0.
        """
        gyro = _arr_n3(gyro_rad_s, "gyro_rad_s")
        accel = _arr_n3(accel_m_s2, "accel_m_s2")
        dt = np.asarray(dt_s, dtype=np.float64)
        n = gyro.shape[0]
        if dt.shape != (n,) or accel.shape[0] != n:
            raise ValueError(f"gyro {gyro.shape}, accel {accel.shape} and dt_s {dt.shape} must have the same "
                             f"number of rows n (shapes (n,3), (n,3), (n,))")
        if n == 0:
            raise ValueError("empty input: need at least one sample")
        self._check_dt(dt)
        b, v = self._check_external_bias(gyro_bias_rad_s, gyro_bias_var_rad2_s2)
        self._gap_warning(dt)
        return self._process(gyro, accel, dt, b, v)

    # ------------------------------------------------------------------ batch
    def run(self, gyro_rad_s: ArrayLike, accel_m_s2: ArrayLike, t_s: ArrayLike) -> VestibularTrack:
        """Process a whole recording from a fresh state (calls :meth:`reset`); afterwards the filter
        holds the final state, so :meth:`update` can continue.

        ``gyro_rad_s`` (n, 3), ``accel_m_s2`` (n, 3), ``t_s`` (n,) strictly increasing seconds
        (irregular steps are fine). Same results as calling :meth:`update` per sample, except
        that an accelerometer whose median norm says "g" raises here, and that findings about a
        recording shorter than one check window are reported.
        """
        c = self.config
        gyro = _arr_n3(gyro_rad_s, "gyro_rad_s")
        accel = _arr_n3(accel_m_s2, "accel_m_s2")
        t = np.asarray(t_s, dtype=np.float64)
        n = gyro.shape[0]
        if t.ndim != 1 or t.shape[0] != n or accel.shape[0] != n:
            raise ValueError(f"gyro {gyro.shape}, accel {accel.shape} and t_s {t.shape} must have the same "
                             f"number of rows n (shapes (n,3), (n,3), (n,))")
        if n == 0:
            raise ValueError("empty input: need at least one sample")
        if not np.all(np.isfinite(t)):
            raise ValueError(f"t_s has non-finite timestamps (first at index {int(np.flatnonzero(~np.isfinite(t))[0])})")
        dt = np.empty(n)
        dt[1:] = np.diff(t)
        bad = np.flatnonzero(dt[1:] <= 0)
        if bad.size:
            i = int(bad[0]) + 1
            raise ValueError(f"t_s must be strictly increasing: t[{i}]={t[i]!r} <= t[{i - 1}]={t[i - 1]!r} "
                             f"({bad.size} such step(s)); drop duplicates / sort (np.unique) first")
        dt[0] = dt[1] if n > 1 else 1.0  # unused: the first usable sample only initialises
        self._gap_warning(dt)
        accel_ok = np.all(np.isfinite(accel), axis=1)
        if accel_ok.any():
            med = float(np.median(np.linalg.norm(accel[accel_ok], axis=1)))
            lo, hi = G_UNITS_NORM_RANGE
            if lo < med < hi:
                raise ValueError(f"median accelerometer norm is {med:.3g}: the accelerometer looks like it is in g; "
                                 f"pass m/s^2 (multiply by {c.gravity_m_s2})")
        self.reset()
        track = self._process(gyro, accel, dt, None, None)
        self._report(self._monitor.flush() if n < CHECK_WINDOW_SAMPLES else {})
        if not self._initialized:
            self._warn("no_init", f"no accelerometer sample within accel_gate_m_s2={c.accel_gate_m_s2} of g: "
                       f"the orientation is never initialised (all NaN)")
        return dataclasses.replace(track, t_s=t)
