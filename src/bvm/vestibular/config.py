"""``VestibularConfig``: every parameter of the vestibular model, with units, defined once.

Noise levels are given as white-noise *densities* so that the model is the same at any
sample rate and under irregular time steps: over a step ``dt`` the gyro's averaging error
has variance ``gyro_noise_density**2 / dt`` ((rad/s)^2) and the orientation diffuses by
``gyro_noise_density**2 * dt`` (rad^2); likewise the accelerometer and the zero-mean prior
on the linear acceleration A have per-step variances ``density**2 / dt``.

>>> cfg = VestibularConfig(n_particles=256)
>>> VestibularConfig.from_dict(cfg.to_dict()) == cfg
True
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from bvm._config_io import checked_kwargs

__all__ = ["VestibularConfig", "STANDARD_GRAVITY_M_S2"]

#: Standard gravity (m/s^2), the default magnitude of G.
STANDARD_GRAVITY_M_S2 = 9.80665


@dataclass(frozen=True)
class VestibularConfig:
    """Parameters of the Bayesian vestibular model (docs/conventions.md section 6, paper Fig. 7).

    Model priors and noises
    -----------------------
    omega_prior_std_rad_s : float
        Std of the zero-mean normal prior on each component of the angular velocity Omega.
    accel_prior_density_m_s2_sqrt_hz : float
        Density of the zero-mean normal prior on each component of the linear acceleration A
        (per-step std ``density / sqrt(dt)``). It sets how much of a measured deviation from
        gravity is explained as linear acceleration rather than tilt (the tilt-translation
        trade-off): larger trusts the accelerometer's tilt information less.
    gyro_noise_density_rad_s_sqrt_hz : float
        Gyro white noise (angle random walk) density. Includes model error (scale, axis
        misalignment), so it is set above a data sheet's figure.
    gyro_scale_noise_density_sqrt_s : float
        Rate-proportional gyro error (scale factor, axis misalignment, g-sensitivity): adds
        ``(density * |Phi - b|)^2 / dt`` to the gyro's measurement variance, so the orientation
        diffuses faster while the head turns and the accelerometer's tilt information then
        weighs more (units: sqrt(s), rad^2 of diffusion per (rad/s)^2 of rate per second).
    accel_norm_scale_m_s2 : float or None
        Scale-mixture (heavy-tailed) A prior: a step whose accelerometer norm deviates from g by
        ``d`` gets its accelerometer variance (noise + A prior) widened by ``1 + (d / scale)^2`` (a large ``|Upsilon| - g`` is
        evidence of a large A, so that sample says less about tilt). None: plain normal prior.
    accel_noise_density_m_s2_sqrt_hz : float
        Accelerometer white noise density.
    gravity_m_s2 : float
        Magnitude g of gravity.

    Gyro bias (estimated outside the particle state, during detected stillness)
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
        first accelerometer sample (initial heading is 0 by definition).

    Bad-input handling
    ------------------
    accel_gate_m_s2 : float
        Accelerometer samples with ``| |accel| - g |`` above this are not used (gyro-only step):
        shocks and free fall carry no usable tilt information under the A prior.
    max_plausible_rate_rad_s : float
        A gyro component above this (2000 deg/s, the largest common MEMS range) is taken as
        deg/s passed where rad/s is expected: a warning once per filter.
    gyro_range_rad_s : float or None
        Full-scale range of the gyro if known; components at >= 99.9 % of it are treated as
        saturated (reading is a lower bound) and get ``saturation_std_fraction * range`` of
        extra std for that step, with a warning once per filter. None: no saturation check.
    saturation_std_fraction : float
        See ``gyro_range_rad_s``.
    max_gap_s : float
        Steps longer than this are integrated (zero-order hold of the gyro) with a warning.
    """

    omega_prior_std_rad_s: float = 2.0 * math.pi
    accel_prior_density_m_s2_sqrt_hz: float = 0.2
    gyro_noise_density_rad_s_sqrt_hz: float = 1.0e-3
    gyro_scale_noise_density_sqrt_s: float = 0.004
    accel_norm_scale_m_s2: float | None = 0.2
    accel_noise_density_m_s2_sqrt_hz: float = 3.0e-3
    gravity_m_s2: float = STANDARD_GRAVITY_M_S2
    initial_bias_std_rad_s: float = 0.02
    bias_walk_density_rad_s_sqrt_s: float = 1.0e-4
    rest_gyro_threshold_rad_s: float = 0.05
    rest_accel_threshold_m_s2: float = 0.3
    rest_min_duration_s: float = 0.5
    rest_motion_std_rad_s: float = 0.01
    n_particles: int = 256
    resample_ess_fraction: float = 0.5
    jitter_discount: float = 0.7
    initial_tilt_std_rad: float = math.radians(2.0)
    accel_gate_m_s2: float = 4.0
    max_plausible_rate_rad_s: float = math.radians(2000.0)
    gyro_range_rad_s: float | None = None
    saturation_std_fraction: float = 0.5
    max_gap_s: float = 0.1

    def __post_init__(self) -> None:
        positive = [
            "omega_prior_std_rad_s", "accel_prior_density_m_s2_sqrt_hz",
            "gyro_noise_density_rad_s_sqrt_hz", "accel_noise_density_m_s2_sqrt_hz",
            "gravity_m_s2", "initial_bias_std_rad_s", "rest_gyro_threshold_rad_s",
            "rest_accel_threshold_m_s2", "rest_motion_std_rad_s", "accel_gate_m_s2",
            "max_plausible_rate_rad_s", "saturation_std_fraction", "max_gap_s",
        ]
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"VestibularConfig.{name} must be a finite number > 0; got {v!r}")
        for name in ["bias_walk_density_rad_s_sqrt_s", "gyro_scale_noise_density_sqrt_s", "rest_min_duration_s", "initial_tilt_std_rad"]:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"VestibularConfig.{name} must be a finite number >= 0; got {v!r}")
        if not (isinstance(self.n_particles, int) and self.n_particles >= 2):
            raise ValueError(f"VestibularConfig.n_particles must be an int >= 2; got {self.n_particles!r}")
        if not (0 < self.resample_ess_fraction <= 1):
            raise ValueError(
                f"VestibularConfig.resample_ess_fraction must be in (0, 1]; got {self.resample_ess_fraction!r}"
            )
        s = self.accel_norm_scale_m_s2
        if s is not None and not (isinstance(s, (int, float)) and math.isfinite(s) and s > 0):
            raise ValueError(f"VestibularConfig.accel_norm_scale_m_s2 must be None or > 0 (m/s^2); got {s!r}")
        if not (0.5 < self.jitter_discount <= 1):
            raise ValueError(f"VestibularConfig.jitter_discount must be in (0.5, 1]; got {self.jitter_discount!r}")
        r = self.gyro_range_rad_s
        if r is not None and not (isinstance(r, (int, float)) and math.isfinite(r) and r > 0):
            raise ValueError(f"VestibularConfig.gyro_range_rad_s must be None or > 0 (rad/s); got {r!r}")

    def to_dict(self) -> dict[str, object]:
        """The fields as a JSON-ready dict."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> "VestibularConfig":
        """Inverse of :meth:`to_dict`; unknown keys and wrong types are named (``bvm._config_io``)."""
        return cls(**checked_kwargs(cls, d))
