"""Vestibular filter: kernels vs slow references, model behaviours on synthetic input with analytic
answers (constant rotations at several sample rates, tilt, translation, centripetal acceleration,
shocks, saturation), and bad input."""

import math
import warnings

import numpy as np
import pytest
from scipy.stats import truncnorm

from bvm.vestibular import VestibularConfig, VestibularFilter
from bvm.vestibular import quaternion as Q
from bvm.vestibular.gaussian import eskf_step, eskf_step_reference
from bvm.vestibular.metrics import inclination_error_rad
from bvm.vestibular.model import omega_track, saturation_state, truncated_normal_moments
from bvm.vestibular.particle import (
    add_heading_variance,
    liu_west_coefficients,
    particle_propagate_weight,
    particle_resample,
    particle_step_reference,
    particle_summary,
)

G = 9.80665
METHODS = ["gaussian", "particle"]


def simulate(omega_body, a_world, dt, *, q0=Q.IDENTITY, gyro_std=0.0, accel_std=0.0, seed=0):
    """Exact IMU readings for piecewise-constant body rates ``omega_body (n,3)`` (sample k: the rate over
    the step ending at k) and world linear accelerations ``a_world (n,3)``: ``q_k = q_(k-1) exp(omega_k dt_k)``,
    gyro = omega + noise, accel = R_k^T (a_world + [0, 0, g]) + noise (+g up at rest). Returns (gyro, accel, t, q).
    """
    rng = np.random.default_rng(seed)
    n = omega_body.shape[0]
    dt = np.broadcast_to(np.asarray(dt, dtype=float), (n,))
    q = np.empty((n, 4))
    q[0] = q0
    for k in range(1, n):
        q[k] = Q.normalize(Q.multiply(q[k - 1], Q.from_rotvec(omega_body[k] * dt[k])))
    accel = Q.rotate_inverse(q, a_world + np.array([0.0, 0.0, G]))
    gyro = omega_body + gyro_std * rng.standard_normal((n, 3))
    accel = accel + accel_std * rng.standard_normal((n, 3))
    t = np.concatenate([[0.0], np.cumsum(dt[1:])])
    return gyro, accel, t, q


def quiet_run(cfg, method, gyro, accel, t, seed=0):
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # none of these inputs deserves a warning
        return VestibularFilter(cfg, method=method, seed=seed).run(gyro, accel, t)


# ---------------------------------------------------------------------------------- model pieces
def _omega_reference(gyro, dt, bias, *, sigma, tau, density, perceptual):
    """Slow float64 scalar Kalman filter per axis: OU prior (or the prior redrawn), gyro update."""
    m, p = np.zeros(3), np.full(3, sigma**2)
    out = []
    for k in range(gyro.shape[0]):
        phi = 0.0 if perceptual else math.exp(-dt[k] / tau)
        m, p = phi * m, phi**2 * p + sigma**2 * (1 - phi**2)
        if np.all(np.isfinite(gyro[k])):
            r = density**2 / dt[k]
            K = p / (p + r)
            m, p = m + K * (gyro[k] - bias - m), (1 - K) * p
        out.append(m.copy())
    return np.array(out)


@pytest.mark.parametrize("perceptual", [False, True])
def test_omega_process_matches_a_scalar_kalman_reference(perceptual):
    rng = np.random.default_rng(1)
    n = 300
    dt = rng.uniform(0.002, 0.02, n)
    gyro = np.column_stack([np.sin(np.cumsum(dt) * 3), 0.2 * np.ones(n), rng.normal(0, 0.5, n)])
    gyro[40] = np.nan
    bias = np.array([0.01, -0.02, 0.0])
    ok = np.all(np.isfinite(gyro), axis=1)
    m, p = np.zeros(3), np.full(3, 4.0)
    mean, _, flags = omega_track(m, p, saturation_state(None), np.where(ok[:, None], gyro, 0.0), ok, dt,
                                 np.tile(bias, (n, 1)), np.zeros((n, 3)), 0.05, 0.0, 0.0, 2.0, 0.3, perceptual,
                                 0.0, 4, 8.0)
    ref = _omega_reference(gyro, dt, bias, sigma=2.0, tau=0.3, density=0.05, perceptual=perceptual)
    assert np.allclose(mean, ref, rtol=1e-12, atol=1e-12)
    assert not flags.any()


@pytest.mark.parametrize("mu,var,bound,lower", [(0.0, 1.0, 0.5, True), (3.0, 0.25, 2.0, True),
                                                (1.0, 4.0, 12.0, True), (0.0, 1.0, -0.3, False),
                                                (-2.0, 0.5, -8.0, False), (0.0, 1.0, 35.0, True)])
def test_truncated_normal_moments_against_scipy(mu, var, bound, lower):
    s = math.sqrt(var)
    a, b = ((bound - mu) / s, np.inf) if lower else (-np.inf, (bound - mu) / s)
    m_ref, v_ref = truncnorm.stats(a, b, loc=mu, scale=s, moments="mv")
    m, v = truncated_normal_moments(mu, var, bound, lower)
    assert m == pytest.approx(float(m_ref), rel=1e-9, abs=1e-12)
    assert v == pytest.approx(float(v_ref), rel=1e-4)  # the far-tail series (bound at 35 sigma) to 3e-5


@pytest.mark.parametrize("accel_ok,rest", [(True, False), (False, False), (True, True)])
def test_eskf_kernel_matches_numpy_reference(accel_ok, rest):
    rng = np.random.default_rng(4)
    q = Q.normalize(Q.from_rotvec([0.3, -0.2, 1.0]))
    v = np.array([0.3, -0.1, 0.2])
    A = rng.normal(size=(6, 6))
    P = A @ A.T * 1e-3 + np.eye(6) * 1e-4
    om, ov = np.array([0.5, -1.0, 2.0]), np.array([1e-4, 2e-4, 3e-4])
    accel = np.array([1.0, -2.0, 9.0])
    args = (om, ov, 0.01, accel, accel_ok, rest, G, 0.05, 0.2, 0.01)
    q_ref, v_ref, P_ref = eskf_step_reference(q, v, P, *args)
    qk, vk, Pk = q.copy(), v.copy(), P.copy()
    eskf_step(qk, vk, Pk, *args, np.empty(3), np.empty((3, 3)))
    assert np.allclose(qk, q_ref, atol=1e-13) and np.allclose(vk, v_ref, atol=1e-13)
    assert np.allclose(Pk, P_ref, rtol=1e-9, atol=1e-15)


def test_particle_kernel_matches_numpy_reference():
    n = 64
    rng_a, rng_b = np.random.default_rng(3), np.random.default_rng(3)
    q0 = Q.multiply(Q.from_rotvec([0.2, -0.1, 0.3]), Q.from_rotvec(0.05 * np.random.default_rng(1).normal(size=(n, 3))))
    w0 = np.full(n, 1.0 / n)
    om, ov = np.array([0.5, -0.2, 1.0]), np.array([1e-3, 2e-3, 1e-3])
    accel = np.array([0.5, 0.3, 9.7])
    a, h = liu_west_coefficients(0.7)
    for spread in (1e-3, 1.0):  # flat weights (no resampling), peaked weights (resampling)
        v0 = spread * np.random.default_rng(2).normal(size=(n, 3))
        q, w, omega, vel, pv = q0.copy(), w0.copy(), np.zeros((n, 3)), v0.copy(), np.array([1e-3, 1e-4])
        ref = Q.IDENTITY
        ess = particle_propagate_weight(q, w, omega, vel, pv, om, ov, 0.01, accel, True, False, G, 0.05, 0.02,
                                        0.01, rng_a.standard_normal((n, 3)))
        mean, cov = np.empty(4), np.empty((3, 3))
        particle_summary(q, w, omega, accel, True, G, ref, mean, cov, np.empty(3), np.empty((3, 3)), np.empty(3))
        rs = ess < 0.5 * n
        if rs:
            particle_resample(q, w, omega, vel, mean, cov, a, h, rng_a.random(), rng_a.standard_normal((n, 3)))
        add_heading_variance(cov, mean, pv[1])
        qr, wr, omr, velr, pvr, essr, rsr, meanr, covr = particle_step_reference(
            q0, w0, v0, np.array([1e-3, 1e-4]), om, ov, 0.01, accel, True, False, G, 0.05, 0.02, 0.01, 0.5, a, h, ref,
            rng_b)
        assert np.allclose(mean, meanr, atol=1e-12) and np.allclose(cov, covr, rtol=1e-9, atol=1e-16)
        assert rs == rsr and ess == pytest.approx(essr, rel=1e-10)
        assert np.allclose(q, qr, atol=1e-12) and np.allclose(w, wr, atol=1e-12) and np.allclose(omega, omr)
        assert np.allclose(vel, velr, atol=1e-12) and np.allclose(pv, pvr, rtol=1e-12)
    assert rs  # the peaked case did resample


@pytest.mark.parametrize("method", METHODS)
def test_streaming_and_chunks_equal_batch_with_irregular_steps_and_nans(method):
    rng = np.random.default_rng(5)
    n = 400
    dt = rng.uniform(0.003, 0.02, n)
    om = np.column_stack([0.3 * np.sin(np.arange(n) / 30), 0.2 * np.ones(n), np.zeros(n)])
    gyro, accel, t, _ = simulate(om, np.zeros((n, 3)), dt, gyro_std=0.002, accel_std=0.05)
    gyro[50] = np.nan
    accel[80:90] = np.nan
    accel[0] = np.nan  # initialisation waits for the first usable sample
    cfg = VestibularConfig(n_particles=64)
    batch = VestibularFilter(cfg, method=method, seed=11).run(gyro, accel, t)
    f = VestibularFilter(cfg, method=method, seed=11)
    stream = [f.update(gyro[k], accel[k], t[k] - t[k - 1] if k else 0.01) for k in range(n)]
    q = np.array([e.orientation for e in stream])
    assert np.all(np.isnan(q[0])) and not stream[0].initialized
    # same random draws, same arithmetic up to floating-point contraction in the compiled loops
    assert np.allclose(q[1:], batch.orientation[1:], rtol=0, atol=1e-9)
    cov = np.array([e.orientation_cov_rad2 for e in stream])
    assert np.allclose(cov[1:], batch.orientation_cov_rad2[1:], rtol=1e-6, atol=1e-10)
    assert np.array_equal([e.accel_used for e in stream], batch.accel_used)
    assert not batch.accel_used[85] and batch.accel_used[100]
    f = VestibularFilter(cfg, method=method, seed=11)
    d = np.concatenate([[0.01], np.diff(t)])
    chunks = [f.update_batch(gyro[a:b], accel[a:b], d[a:b]).orientation for a, b in ((0, 7), (7, 150), (150, n))]
    assert np.allclose(np.concatenate(chunks)[1:], batch.orientation[1:], rtol=0, atol=1e-9)


# ---------------------------------------------------------------------------------- rate independence
RATES_RAD_S = (1.0, 2.0, 5.0, 10.0, 15.0, 20.0)
SAMPLE_RATES_HZ = (100.0, 285.714, 1000.0)


def _constant_yaw(rate, fs, secs=1.0):
    n = int(round(fs * secs)) + 1
    gyro = np.tile([0.0, 0.0, rate], (n, 1))
    return gyro, np.tile([0.0, 0.0, G], (n, 1)), np.arange(n) / fs


def _heading_error_deg(q, rate, t):
    heading = 2.0 * math.atan2(q[3], q[0])
    return math.degrees(math.remainder(heading - rate * (t[-1] - t[0]), 2 * math.pi))


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("fs", SAMPLE_RATES_HZ)
def test_constant_rotation_heading_does_not_depend_on_the_sample_rate(method, fs):
    """Exact constant yaw for 1 s: the heading is rate * 1 s at any sample rate (target < 0.5 deg)."""
    for rate in RATES_RAD_S:
        gyro, accel, t = _constant_yaw(rate, fs)
        r = quiet_run(VestibularConfig(n_particles=64), method, gyro, accel, t)
        assert abs(_heading_error_deg(r.orientation[-1], rate, t)) < 0.5, (rate, fs)
        assert not r.gyro_saturated.any()  # a constant reading is not a saturation plateau


def test_perceptual_prior_shrinks_rotation_as_laurens_droulez_per_step():
    """The literal per-step prior: Omega_hat = k Phi, k = s^2 / (s^2 + sigma_g^2 / dt), so the heading
    falls short by (1 - k) rate T, more at higher sample rates (the analytic answer)."""
    cfg = VestibularConfig(omega_model="perceptual", gyro_noise_density_rad_s_sqrt_hz=0.05)
    errs = []
    for fs in SAMPLE_RATES_HZ:
        gyro, accel, t = _constant_yaw(10.0, fs)
        r = quiet_run(cfg, "gaussian", gyro, accel, t)
        k = cfg.omega_prior_std_rad_s**2 / (cfg.omega_prior_std_rad_s**2 + cfg.gyro_noise_density_rad_s_sqrt_hz**2 * fs)
        expected = -math.degrees((1 - k) * 10.0 * (t[-1] - t[0]))
        errs.append(_heading_error_deg(r.orientation[-1], 10.0, t))
        assert errs[-1] == pytest.approx(expected, rel=1e-3)
    assert errs[0] > errs[1] > errs[2]  # more shrinkage at higher rates


# ---------------------------------------------------------------------------------- behaviours
@pytest.mark.parametrize("method", METHODS)
def test_sustained_constant_rotation_about_a_tilted_axis_is_tracked(method):
    rate, fs, secs = 1.0, 200.0, 6.0
    n = int(fs * secs)
    om = np.tile([0.3 * rate, 0.0, rate], (n, 1))  # about a tilted axis: heading and tilt change
    gyro, accel, t, q_true = simulate(om, np.zeros((n, 3)), 1 / fs, gyro_std=0.003, accel_std=0.03, seed=2)
    r = VestibularFilter(VestibularConfig(n_particles=128), method=method, seed=0).run(gyro, accel, t)
    err = np.degrees(Q.relative_angle(r.orientation[-1], q_true[-1]))
    assert err < 0.5  # 6 rad turned about a tilted axis
    w_est = r.angular_velocity_rad_s[n // 2:]
    assert np.allclose(np.mean(w_est, axis=0), om[0], atol=2e-3)


QUIET = dict(initial_bias_std_rad_s=1e-7, bias_walk_density_rad_s_sqrt_s=0.0, n_particles=256)


def _final_inclination_deg(r, q_true):
    return math.degrees(float(inclination_error_rad(r.orientation[-1][None], q_true[-1][None])[0]))


@pytest.mark.parametrize("method", METHODS)
def test_static_tilt_is_recovered_from_the_accelerometer(method):
    fs, secs, tilt = 100.0, 20.0, math.radians(6.0)
    n = int(fs * secs)
    cfg = VestibularConfig(**QUIET, initial_tilt_std_rad=math.radians(3.0))
    q_true = Q.from_rotvec([tilt, 0.0, 0.0])
    accel = np.tile(Q.rotate_inverse(q_true, [0.0, 0.0, G]), (n, 1))
    accel[0] = [0.0, 0.0, G]  # first sample says "level": the filter starts 6 deg off
    t = np.arange(n) / fs
    r = quiet_run(cfg, method, np.zeros((n, 3)), accel, t)
    err = inclination_error_rad(r.orientation, np.tile(q_true, (n, 1)))
    assert math.degrees(err[0]) == pytest.approx(6.0, abs=1e-6)
    assert math.degrees(err[-1]) < 0.2
    assert math.degrees(err[int(2 * fs)]) < 3.0  # most of it within 2 s (rest: the zero-velocity update)


@pytest.mark.parametrize("method", METHODS)
def test_back_and_forth_translation_does_not_tilt_but_a_sustained_push_does(method):
    """A linear acceleration integrates to a bounded velocity, gravity does not (the model's velocity prior)."""
    fs = 200.0
    cfg = VestibularConfig(**QUIET, initial_tilt_std_rad=math.radians(0.5))
    n = int(fs * 20)
    k = np.arange(n) / fs
    aw = np.zeros((n, 3))
    aw[:, 0] = 3.0 * np.sin(2 * np.pi * 1.0 * k)  # +-3 m/s^2 at 1 Hz: a naive tilt error of 17 deg
    gyro, accel, t, q_true = simulate(np.zeros((n, 3)), aw, 1 / fs)
    r = quiet_run(cfg, method, gyro, accel, t)
    incl = np.degrees(inclination_error_rad(r.orientation, q_true))
    assert np.sqrt(np.mean(incl**2)) < 0.5 and incl.max() < 1.2
    n = int(fs * 60)
    aw = np.zeros((n, 3))
    aw[1:, 0] = 1.0  # 1 m/s^2 for a minute: 60 m/s, not a plausible head; the model reads tilt
    gyro, accel, t, q_true = simulate(np.zeros((n, 3)), aw, 1 / fs)
    r = quiet_run(cfg, method, gyro, accel, t)
    assert _final_inclination_deg(r, q_true) > 0.8 * math.degrees(math.atan2(1.0, G))


@pytest.mark.parametrize("method", METHODS)
def test_centripetal_acceleration_of_a_fast_rotation_off_centre_does_not_tilt(method):
    """The IMU 10 cm off a vertical axis turning at 10 rad/s (10 m/s^2 centripetal, fixed in the body
    frame, where it looks like a 45 deg tilt), with a tilt wobble: the inclination stays right."""
    fs, secs, lever = 285.714, 8.0, np.array([0.1, 0.0, 0.0])
    n = int(fs * secs)
    k = np.arange(n) / fs
    spin = 10.0 * np.clip(k / 1.0, 0, 1)  # spin up over 1 s, then steady
    om = np.column_stack([0.3 * np.sin(3 * k), np.zeros(n), spin])
    # exact specific force of a point at `lever` (body frame) on a body turning about a fixed centre
    q = np.empty((n, 4))
    q[0] = Q.IDENTITY
    for i in range(1, n):
        q[i] = Q.normalize(Q.multiply(q[i - 1], Q.from_rotvec(om[i] / fs)))
    p = Q.rotate(q, lever)
    a_world = np.gradient(np.gradient(p, 1 / fs, axis=0), 1 / fs, axis=0)
    accel = Q.rotate_inverse(q, a_world + [0.0, 0.0, G])
    gyro = om + 0.003 * np.random.default_rng(3).standard_normal((n, 3))  # a real gyro is never flat
    r = quiet_run(VestibularConfig(**QUIET), method, gyro, accel, k)
    incl = np.degrees(inclination_error_rad(r.orientation, q))
    assert np.sqrt(np.mean(incl[n // 4:] ** 2)) < 1.0


def _taps(fs, n, every, amplitude_m_s2, width_s=0.003):
    """World accelerations of a still IMU tapped every `every` samples: the second derivative of a
    Gaussian displacement bump (no net velocity or displacement: the IMU does not move away),
    averaged over each sample interval (the velocity change over the step / dt)."""
    t = np.arange(n) / fs
    vel = np.zeros(n)
    for t0 in t[every // 2::every]:
        u = (t - t0) / width_s
        # x = x0 exp(-u^2 / 2), peak acceleration x0 / width^2 = amplitude
        vel += -amplitude_m_s2 * width_s * u * np.exp(-0.5 * u * u)
    a = np.zeros((n, 3))
    a[1:, 0] = np.diff(vel) * fs
    a[1:, 2] = 0.5 * np.diff(vel) * fs
    return a


@pytest.mark.parametrize("method", METHODS)
def test_shocks_do_not_tilt(method):
    fs, n = 285.714, 2858  # 10 s still, tapped every half second (peaks of 80-90 m/s^2 as sampled)
    aw = _taps(fs, n, 143, 200.0)
    gyro, accel, t, q_true = simulate(np.zeros((n, 3)), aw, 1 / fs, gyro_std=1e-3, accel_std=0.02, seed=4)
    assert np.abs(np.linalg.norm(accel, axis=1) - G).max() > 50
    r = quiet_run(VestibularConfig(**QUIET), method, gyro, accel, t)
    incl = np.degrees(inclination_error_rad(r.orientation, q_true))
    assert incl.max() < 0.5


def test_nan_gyro_continues_the_rotation_under_the_process_prior():
    f = VestibularFilter(method="gaussian")
    for _ in range(50):
        e0 = f.update([0.0, 0.0, 1.0], [0.0, 0.0, G], 0.01)
    e1 = f.update([np.nan, np.nan, np.nan], [0.0, 0.0, G], 0.01)
    # the rotation goes on at the last rate, decaying by exp(-dt / tau)
    turned = 2 * math.atan2(e1.orientation[3], e1.orientation[0]) - 2 * math.atan2(e0.orientation[3], e0.orientation[0])
    assert turned == pytest.approx(0.01 * math.exp(-0.01 / f.config.omega_time_constant_s), rel=1e-3)
    assert e1.orientation_cov_rad2[2, 2] > e0.orientation_cov_rad2[2, 2]
    f = VestibularFilter(VestibularConfig(omega_model="perceptual"), method="gaussian")
    for _ in range(20):
        e0 = f.update([0.0, 0.0, 0.2], [0.0, 0.0, G], 0.01)
    e1 = f.update([np.nan, 0.0, 0.0], [0.0, 0.0, G], 0.01)
    assert Q.relative_angle(e0.orientation, e1.orientation) < 1e-9  # the prior's mean: no rotation


def _clipped_spin(fs=285.714, peak=40.0, clip=34.9, secs=2.0):
    """A yaw ramp to `peak` rad/s and back (1 s each way), read by a gyro clipped at `clip`."""
    n = int(fs * secs)
    k = np.arange(n) / fs
    rate = peak * np.clip(1 - np.abs(k - 1.0), 0, 1)
    gyro = np.column_stack([np.zeros(n), np.zeros(n), rate])
    gyro[:, 1] = 1e-3 * np.random.default_rng(0).standard_normal(n)  # a live axis
    truth = np.cumsum(rate) / fs
    return np.clip(gyro, -clip, clip), np.tile([0.0, 0.0, G], (n, 1)), k, truth


@pytest.mark.parametrize("known", [True, False])
def test_saturation_is_detected_and_treated_as_a_bound(known):
    gyro, accel, t, truth = _clipped_spin()
    cfg = VestibularConfig(gyro_range_rad_s=34.9 if known else None)
    with pytest.warns(UserWarning, match="saturat"):
        r = VestibularFilter(cfg, method="gaussian").run(gyro, accel, t)
    assert r.gyro_saturated.any()
    heading = 2 * np.unwrap(np.arctan2(r.orientation[:, 3], r.orientation[:, 0]))
    clipped = np.cumsum(gyro[:, 2]) / 285.714
    err, naive = abs(heading[-1] - truth[-1]), abs(clipped[-1] - truth[-1])
    assert err < 0.6 * naive  # the censored update recovers part of what clipping lost...
    assert err < 3 * math.sqrt(r.orientation_cov_rad2[-1, 2, 2])  # ...and says how unsure it is


def test_plateaus_that_are_no_saturation_are_not_taken_for_one():
    """Identical readings at a slow extremum of the rate, below the smallest range learnt by default."""
    n = 600
    gyro = np.zeros((n, 3))
    gyro[100:106, 0] = 2.03  # as in BROAD trial 24 (six identical readings)
    gyro[300:304, 2] = 6.01  # as in BROAD trial 06, at 344 deg/s
    r = quiet_run(VestibularConfig(), "gaussian", gyro, np.tile([0.0, 0.0, G], (n, 1)), np.arange(n) / 285.714)
    assert not r.gyro_saturated.any()


# ---------------------------------------------------------------------------------- bad input
def test_bad_shapes_types_and_steps():
    f = VestibularFilter(method="gaussian")
    with pytest.raises(ValueError, match=r"shape \(3,\)"):
        f.update(np.zeros(4), np.zeros(3), 0.01)
    with pytest.raises(ValueError, match="dt_s"):
        f.update(np.zeros(3), [0, 0, G], 0.0)
    with pytest.raises(ValueError, match="dt_s"):
        f.update(np.zeros(3), [0, 0, G], float("nan"))
    with pytest.raises(TypeError, match="dt_s"):
        f.update(np.zeros(3), [0, 0, G], "0.01")
    with pytest.raises(ValueError, match="both"):
        f.update(np.zeros(3), [0, 0, G], 0.01, gyro_bias_rad_s=np.zeros(3))
    with pytest.raises(ValueError, match=">= 0"):
        f.update(np.zeros(3), [0, 0, G], 0.01, gyro_bias_rad_s=np.zeros(3), gyro_bias_var_rad2_s2=-np.ones(3))
    with pytest.raises(ValueError, match=r"\(n, 3\)"):
        f.run(np.zeros((5, 2)), np.zeros((5, 3)), np.arange(5.0))
    with pytest.raises(ValueError, match="same"):
        f.run(np.zeros((5, 3)), np.zeros((5, 3)), np.arange(4.0))
    with pytest.raises(ValueError, match="same"):
        f.update_batch(np.zeros((5, 3)), np.zeros((5, 3)), np.ones(4))
    acc = np.tile([0, 0, G], (5, 1))
    with pytest.raises(ValueError, match=r"strictly increasing: t\[2\]"):
        f.run(np.zeros((5, 3)), acc, np.array([0.0, 0.01, 0.01, 0.02, 0.03]))  # duplicate
    with pytest.raises(ValueError, match=r"strictly increasing: t\[3\]"):
        f.run(np.zeros((5, 3)), acc, np.array([0.0, 0.01, 0.02, 0.015, 0.03]))  # out of order
    with pytest.raises(ValueError, match="method"):
        VestibularFilter(method="kalman")
    with pytest.raises(ValueError, match="rng or seed"):
        VestibularFilter(rng=np.random.default_rng(0), seed=1)
    with pytest.raises(ValueError, match="n_particles"):
        VestibularConfig(n_particles=1)
    with pytest.raises(ValueError, match="omega_model"):
        VestibularConfig(omega_model="human")
    with pytest.raises(ValueError, match="unknown"):
        VestibularConfig.from_dict({"n_particle": 3})


def test_unit_mistakes_are_reported_once_from_robust_statistics():
    n = 600
    t = np.arange(n) / 100.0
    acc = np.tile([0.0, 0.0, G], (n, 1))
    gyro = np.zeros((n, 3))
    gyro[100:103, 2] = 90.0  # three readings of 90 "rad/s" in one window: deg/s
    with pytest.warns(UserWarning, match="deg/s"):
        VestibularFilter(method="gaussian").run(gyro, acc, t)
    gyro[101:103, 2] = 0.0  # a single glitch is no evidence
    quiet_run(VestibularConfig(), "gaussian", gyro, acc, t)
    with pytest.raises(ValueError, match="in g"):
        VestibularFilter(method="gaussian").run(np.zeros((n, 3)), acc / G, t)
    f = VestibularFilter(method="gaussian")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        f.update(np.zeros(3), [0.0, 0.0, 1.0], 0.01)  # one sample near 1 m/s^2: not yet evidence
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(600):
            f.update(np.zeros(3), [0.0, 0.0, 1.0], 0.01)
    assert sum("in g" in str(w.message) for w in caught) == 1  # once


def test_dead_accelerometer_and_free_fall_are_reported():
    n = 300
    t = np.arange(n) / 100.0
    with pytest.warns(UserWarning) as caught:
        r = VestibularFilter(method="gaussian").run(np.zeros((n, 3)), np.zeros((n, 3)), t)
    text = " ".join(str(w.message) for w in caught)
    assert "free fall, or a dead / all-zero accelerometer" in text and "never initialised" in text
    assert np.all(np.isnan(r.orientation))
    acc = np.tile([0.0, 0.0, G], (n, 1))
    acc[100:140] = 0.0  # dropped for 0.4 s
    gyro = np.zeros((n, 3))
    gyro[100:140, 0] = 1.0  # tumbling while it falls
    with pytest.warns(UserWarning, match=r"from t = 1\.000 s: a free fall"):
        r = VestibularFilter(method="gaussian").run(gyro, acc, t)
    assert np.all(np.isfinite(r.orientation))


def test_gap_warns_and_is_integrated():
    n = 30
    t = np.arange(n) * 0.01
    t[15:] += 0.5
    gyro = np.tile([0.0, 0.0, 0.1], (n, 1))
    acc = np.tile([0.0, 0.0, G], (n, 1))
    with pytest.warns(UserWarning, match="gap"):
        r = VestibularFilter(method="gaussian").run(gyro, acc, t)
    heading = 2 * np.arctan2(r.orientation[-1, 3], r.orientation[-1, 0])
    assert heading == pytest.approx(0.1 * (t[-1] - t[0]), rel=1e-3)


def test_bias_is_learnt_at_rest():
    fs, n = 100.0, 1500
    bias = np.array([0.01, -0.02, 0.015])
    gyro = bias + 0.002 * np.random.default_rng(0).standard_normal((n, 3))
    acc = np.tile([0.0, 0.0, G], (n, 1))
    r = quiet_run(VestibularConfig(), "gaussian", gyro, acc, np.arange(n) / fs)
    assert np.allclose(r.gyro_bias_rad_s[-1], bias, atol=1e-3)
    assert r.still[-1] and not r.still[10]
    # the heading barely drifts although the raw gyro says 0.015 rad/s * 15 s = 12.9 deg
    assert np.degrees(Q.angle(r.orientation[-1])) < 2.0


def test_an_external_bias_replaces_the_stillness_estimate():
    f = VestibularFilter(method="gaussian")
    b = np.array([0.0, 0.0, 0.05])
    for _ in range(100):
        e = f.update(b, [0.0, 0.0, G], 0.01, gyro_bias_rad_s=b, gyro_bias_var_rad2_s2=np.full(3, 1e-8))
    assert np.array_equal(e.gyro_bias_rad_s, b)
    assert np.degrees(Q.angle(e.orientation)) < 1e-6  # the biased gyro, corrected: no rotation
