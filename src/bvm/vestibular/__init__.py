"""Vestibular sensing: the head's rotation from a gyroscope and an accelerometer (paper Fig. 7).

The Bayesian model of Laurens & Droulez (2007) adapted to inertial sensors and written in
continuous time (docs/conventions.md section 6; :mod:`~bvm.vestibular.model` lists the departures): state
(orientation Theta, angular velocity Omega, velocity V) with an Ornstein-Uhlenbeck prior on
Omega and a zero-mean prior on V; the gyro measures Omega (+ bias + noise), the accelerometer
the specific force ``dV/dt - G(Theta)`` (+g upward at rest). Inference by an error-state Kalman
filter (:mod:`~bvm.vestibular.gaussian`, the default) or a particle filter on quaternions
Rao-Blackwellised in V (:mod:`~bvm.vestibular.particle`); the gyro bias by a stillness-driven
Kalman filter (:mod:`~bvm.vestibular.bias`) or, for an IMU above pan/tilt joints, from the gyro
minus the joint-encoder rate (:mod:`~bvm.vestibular.base`, which also says when the base moves).
:mod:`~bvm.vestibular.bridge` turns orientations into the map's ``BVM.rotate(d_theta, d_phi)``
increments; :mod:`~bvm.vestibular.broad` loads BROAD benchmark trials,
:mod:`~bvm.vestibular.metrics` scores estimates against ground truth and
:mod:`~bvm.vestibular.peers` runs the peer filters the benchmark compares with.
"""

from bvm.vestibular.bridge import (
    R_HEAD_IMU_FLU,
    head_in_world,
    head_orientation_relative,
    increment_from_rotation,
    rotation_increment,
)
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
    "increment_from_rotation",
    "head_in_world",
    "R_HEAD_IMU_FLU",
    "head_orientation_relative",
]
