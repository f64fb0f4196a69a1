"""Vestibular sensing: the head's rotation from a gyroscope and an accelerometer (paper Fig. 7).

The Bayesian model of Laurens & Droulez (2007) adapted to inertial sensors (docs/conventions.md section 6):
state (orientation Theta, angular velocity Omega, linear acceleration A) with zero-mean normal
priors on Omega and A; the gyro measures Omega (+ bias + noise), the accelerometer the specific
force ``A - G(Theta)`` (+g upward at rest). Inference by a particle filter on quaternions
(:mod:`~bvm.vestibular.particle`) or its Gaussian approximation (:mod:`~bvm.vestibular.gaussian`);
the gyro bias by a stillness-driven Kalman filter (:mod:`~bvm.vestibular.bias`).
:mod:`~bvm.vestibular.bridge` turns orientations into the map's ``BVM.rotate(d_theta, d_phi)``
increments; :mod:`~bvm.vestibular.broad` loads the BROAD benchmark trials and
:mod:`~bvm.vestibular.metrics` scores estimates against ground truth.
"""

from bvm.vestibular.bridge import R_HEAD_IMU_FLU, head_in_world, head_orientation_relative, rotation_increment
from bvm.vestibular.config import STANDARD_GRAVITY_M_S2, VestibularConfig
from bvm.vestibular.filter import METHODS, VestibularEstimate, VestibularFilter, VestibularTrack

__all__ = [
    "VestibularConfig",
    "VestibularFilter",
    "VestibularEstimate",
    "VestibularTrack",
    "METHODS",
    "STANDARD_GRAVITY_M_S2",
    "rotation_increment",
    "head_in_world",
    "R_HEAD_IMU_FLU",
    "head_orientation_relative",
]
