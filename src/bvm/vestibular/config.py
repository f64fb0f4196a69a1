"""``VestibularConfig``: every parameter of the vestibular model, with units, defined once.

The model is written in continuous time (docs/conventions.md section 6, with the departures listed in
:mod:`bvm.vestibular.model`): noises are white-noise *densities* and priors are processes with
time constants, so the estimate does not depend on the sample rate and irregular time steps
are fine. Over a step ``dt`` a sensor's averaging error has variance ``density**2 / dt`` and
a process diffuses by ``density**2 * dt``.

>>> cfg = VestibularConfig(n_particles=256)
>>> VestibularConfig.from_dict(cfg.to_dict()) == cfg
True
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from bvm._config_io import checked_kwargs

__all__ = ["VestibularConfig", "STANDARD_GRAVITY_M_S2", "OMEGA_MODELS"]

#: Standard gravity (m/s^2), the default magnitude of G.
STANDARD_GRAVITY_M_S2 = 9.80665

#: Priors on the angular velocity Omega: ``"process"`` (an Ornstein-Uhlenbeck process, the
#: same estimate at any sample rate) or ``"perceptual"`` (Laurens & Droulez's prior redrawn at
#: every step: a human-like underestimation of sustained rotation that grows with the rate).
OMEGA_MODELS = ("process", "perceptual")


@dataclass(frozen=True)
class VestibularConfig:
    """Parameters of the Bayesian vestibular model (docs/conventions.md section 6, paper Fig. 7).

    Angular velocity Omega
    ----------------------
    omega_model : {"process", "perceptual"}
        See :data:`OMEGA_MODELS`. ``"process"``: ``dOmega = -Omega / tau dt + sigma sqrt(2 / tau) dW``
        per axis, stationary ``N(0, sigma^2)``; ``"perceptual"``: ``Omega ~ N(0, sigma^2)`` afresh
        at each step (the estimate then depends on the sample rate).
    omega_prior_std_rad_s : float
        ``sigma``: stationary std of each component of Omega.
    omega_time_constant_s : float
        ``tau`` of the ``"process"`` prior (how long a rotation persists when the gyro is silent:
        a missing or saturated sample).
    gyro_noise_density_rad_s_sqrt_hz : float
        The gyro's white noise (angle random walk) density, as on a data sheet: it weighs the
        reading against Omega's prior and sets the bias and base-motion tests.
    orientation_random_walk_rad_sqrt_s : float
        Extra diffusion of the integrated orientation (rad^2 per second: ``density**2 * dt``) for
        the gyro's systematic errors (bias instability, scale, misalignment, timing), which are
        not white and so do not discount a reading.
    gyro_scale_noise_density_sqrt_s : float
        Rate-proportional gyro error (scale factor, axis misalignment, g-sensitivity): the
        orientation diffuses by a further ``(density * |Phi - b|)^2 dt`` while the head turns.

    Linear motion (the tilt / translation separation)
    -------------------------------------------------
    accel_noise_density_m_s2_sqrt_hz : float
        Accelerometer white noise density, model error (vibration, scale) included: the velocity
        integrated from the specific force diffuses by ``density**2 * dt`` (m/s)^2.
    velocity_density_m_s_sqrt_s : float
        The prior on the head's velocity ``V`` (world frame): zero mean, short correlation
        time, density ``sigma_V`` (m/s sqrt(s)): the velocity averaged over ``T`` seconds has std
        ``sigma_V / sqrt(T)``. This is what tells gravity from linear acceleration: ``A = dV/dt``
        integrates to a bounded velocity, gravity does not.
    rest_velocity_density_m_s_sqrt_s : float
        Velocity prior density while the IMU is detected at rest (see ``rest_*``): a
        zero-velocity update that levels the estimate quickly after each movement.
    initial_velocity_std_m_s : float
        Std of each component of the initial velocity (mean zero).
    gravity_m_s2 : float
        Magnitude g of gravity.

    Gyro bias (estimated outside the filter's state, during detected stillness)
    --------------------------------------------------------------------------
    initial_bias_std_rad_s : float
        Prior std of each gyro bias component (initial bias zero).
    bias_walk_density_rad_s_sqrt_s : float
        Bias random-walk density (bias variance grows by ``density**2 * dt``).
    rest_gyro_threshold_rad_s : float
        Stillness when the bias-corrected gyro norm stays below this...
    rest_accel_threshold_m_s2 : float
        ...and ``| |accel| - g |`` stays below this...
    rest_min_duration_s : float
        ...for at least this long.
    rest_motion_std_rad_s : float
        Residual angular velocity assumed during detected stillness (the noise of the
        zero-angular-velocity measurement of the bias).

    Base motion (an IMU on a head above pan/tilt joints; :class:`bvm.vestibular.base.BaseMotion`)
    ---------------------------------------------------------------------------------------
    base_window_s : float
        Length of the windows over which the gyro minus the joint-encoder rate is tested for
        base motion and, when the base is still, averaged into the bias estimate.
    base_model_std_rad_s : float
        Std of the error of the joint-derived rate averaged over a window (encoder quantisation
        and timing), added to the test's variance and to the bias measurement's.
    base_motion_chi2 : float
        A window whose residual has ``chi^2`` (3 dof) above this is evidence of base motion;
        two such windows in a row start a base movement...
    base_motion_sure_chi2 : float
        ...and one window above this starts it at once.
    base_still_confirm_s : float
        A base movement ends after this long of windows consistent with a still base.

    Inference
    ---------
    n_particles : int
        Particle count of the particle filter (method ``"particle"``).
    resample_ess_fraction : float
        Systematic resampling when the effective sample size ``1 / sum w^2`` drops below
        this fraction of ``n_particles``; in ``(0, 1]``.
    jitter_discount : float
        Liu & West (2001) discount ``delta`` in (0.5, 1] of the kernel move after resampling
        (shrinkage ``a = (3 delta - 1) / (2 delta)``, kernel ``h^2 = 1 - a^2``); 1 disables it.
    initial_tilt_std_rad : float
        Std of the initial tilt about each horizontal world axis around the tilt read from the
        first usable accelerometer sample (initial heading is 0 by definition).

    Bad input
    ---------
    accel_gate_m_s2 : float
        The first usable accelerometer sample (the one that sets the initial tilt) must have
        ``| |accel| - g |`` below this.
    free_fall_accel_m_s2 : float, free_fall_min_s : float
        ``|accel|`` below ``free_fall_accel_m_s2`` for ``free_fall_min_s`` in a row is reported
        (once) as a free fall or a dead accelerometer.
    max_plausible_rate_rad_s : float
        Gyro readings above this (2000 deg/s, the largest common MEMS range) in at least three
        samples of a check window are reported (once) as deg/s passed where rad/s is expected.
    gyro_range_rad_s : float or None
        Full-scale range of the gyro if known: components at >= 99.9 % of it are saturated.
        None: the range is learnt from the first plateau (see ``saturation_*``).
    saturation_plateau_samples : int, saturation_min_rate_rad_s : float
        With ``gyro_range_rad_s=None``: ``saturation_plateau_samples`` identical readings in a
        row of one component, at ``|reading| >= saturation_min_rate_rad_s`` and at least the
        largest reading so far, reveal the range (reported once). A later larger reading
        withdraws it. A saturated reading is a lower bound: Omega's update is censored
        (truncated normal).
    max_gap_s : float
        Steps longer than this are integrated (the gyro held over the gap) with a warning.
    """

    omega_model: str = "process"
    omega_prior_std_rad_s: float = 2.0 * math.pi
    omega_time_constant_s: float = 0.5
    gyro_noise_density_rad_s_sqrt_hz: float = 1.0e-3
    orientation_random_walk_rad_sqrt_s: float = 0.005
    gyro_scale_noise_density_sqrt_s: float = 0.0
    accel_noise_density_m_s2_sqrt_hz: float = 0.02
    velocity_density_m_s_sqrt_s: float = 0.1
    rest_velocity_density_m_s_sqrt_s: float = 0.01
    initial_velocity_std_m_s: float = 0.1
    gravity_m_s2: float = STANDARD_GRAVITY_M_S2
    initial_bias_std_rad_s: float = 0.02
    bias_walk_density_rad_s_sqrt_s: float = 1.0e-4
    rest_gyro_threshold_rad_s: float = 0.05
    rest_accel_threshold_m_s2: float = 0.3
    rest_min_duration_s: float = 0.5
    rest_motion_std_rad_s: float = 0.01
    base_window_s: float = 0.1
    base_model_std_rad_s: float = 2.0e-3
    base_motion_chi2: float = 21.1
    base_motion_sure_chi2: float = 100.0
    base_still_confirm_s: float = 0.5
    n_particles: int = 256
    resample_ess_fraction: float = 0.5
    jitter_discount: float = 0.7
    initial_tilt_std_rad: float = math.radians(2.0)
    accel_gate_m_s2: float = 4.0
    free_fall_accel_m_s2: float = 0.5
    free_fall_min_s: float = 0.1
    max_plausible_rate_rad_s: float = math.radians(2000.0)
    gyro_range_rad_s: float | None = None
    saturation_plateau_samples: int = 4
    saturation_min_rate_rad_s: float = 8.0
    max_gap_s: float = 0.1

    def __post_init__(self) -> None:
        if self.omega_model not in OMEGA_MODELS:
            raise ValueError(f"VestibularConfig.omega_model must be one of {OMEGA_MODELS}; got {self.omega_model!r}")
        positive = [
            "omega_prior_std_rad_s", "omega_time_constant_s", "gyro_noise_density_rad_s_sqrt_hz",
            "accel_noise_density_m_s2_sqrt_hz", "velocity_density_m_s_sqrt_s",
            "rest_velocity_density_m_s_sqrt_s", "initial_velocity_std_m_s", "gravity_m_s2",
            "initial_bias_std_rad_s", "rest_gyro_threshold_rad_s", "rest_accel_threshold_m_s2",
            "rest_motion_std_rad_s", "base_window_s", "base_motion_chi2", "base_motion_sure_chi2",
            "accel_gate_m_s2", "free_fall_accel_m_s2", "free_fall_min_s", "max_plausible_rate_rad_s",
            "saturation_min_rate_rad_s", "max_gap_s",
        ]
        for name in positive:
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"VestibularConfig.{name} must be a finite number > 0; got {v!r}")
        for name in ["bias_walk_density_rad_s_sqrt_s", "gyro_scale_noise_density_sqrt_s",
                     "orientation_random_walk_rad_sqrt_s", "rest_min_duration_s",
                     "initial_tilt_std_rad", "base_model_std_rad_s", "base_still_confirm_s"]:
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"VestibularConfig.{name} must be a finite number >= 0; got {v!r}")
        for name, low in (("n_particles", 2), ("saturation_plateau_samples", 2)):
            v = getattr(self, name)
            if isinstance(v, bool) or not (isinstance(v, int) and v >= low):
                raise ValueError(f"VestibularConfig.{name} must be an int >= {low}; got {v!r}")
        if not (0 < self.resample_ess_fraction <= 1):
            raise ValueError(
                f"VestibularConfig.resample_ess_fraction must be in (0, 1]; got {self.resample_ess_fraction!r}"
            )
        if not (0.5 < self.jitter_discount <= 1):
            raise ValueError(f"VestibularConfig.jitter_discount must be in (0.5, 1]; got {self.jitter_discount!r}")
        if self.base_motion_sure_chi2 < self.base_motion_chi2:
            raise ValueError("VestibularConfig.base_motion_sure_chi2 must be >= base_motion_chi2; got "
                             f"{self.base_motion_sure_chi2!r} < {self.base_motion_chi2!r}")
        r = self.gyro_range_rad_s
        if r is not None and (isinstance(r, bool) or not (isinstance(r, (int, float)) and math.isfinite(r) and r > 0)):
            raise ValueError(f"VestibularConfig.gyro_range_rad_s must be None or > 0 (rad/s); got {r!r}")

    def to_dict(self) -> dict[str, object]:
        """The fields as a JSON-ready dict."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> "VestibularConfig":
        """Inverse of :meth:`to_dict`; unknown keys and wrong types are named (``bvm._config_io``)."""
        return cls(**checked_kwargs(cls, d))
