"""The matcher's confidence: local consistency, its calibration into P(correct), matched density.

Unit tests against slow obvious references and synthetic data with a known P(correct); the
real-data checks (the shipped table against a refit on the tuning scenes, reliability and
matched-density comparisons on the held-out scenes) are in test_vision_middlebury.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from bvm.vision import MatcherConfig, StereoMatcher
from bvm.vision.confidence import ConfidenceCalibration, local_consistency, reliability
from bvm.vision.matcher import CONFIDENCE_KNOTS
from bvm.vision.middlebury import bad_pixel_rate_at_density


def _slow_local_consistency(d, window, scale):
    h, w = d.shape
    r = window // 2
    out = np.zeros((h, w))
    for y in range(h):
        for x in range(w):
            if not np.isfinite(d[y, x]):
                continue
            patch = d[max(0, y - r):y + r + 1, max(0, x - r):x + r + 1]
            v = patch[np.isfinite(patch)].astype(np.float64)
            out[y, x] = (v.size / window**2) / (1.0 + v.var() / scale**2)
    return out


def test_local_consistency_against_loops():
    rng = np.random.default_rng(4)
    d = (20 + rng.normal(0, 1.5, (23, 31))).astype(np.float32)
    d[rng.random(d.shape) < 0.2] = np.nan
    d[5:12, 10:20] += 8.0  # a depth edge
    fast = local_consistency(d, window_px=5, smoothness_scale_px=1.0)
    np.testing.assert_allclose(fast, _slow_local_consistency(d, 5, 1.0), atol=2e-4)
    assert np.all(fast[np.isnan(d)] == 0) and np.all(fast[np.isfinite(d)] > 0)


def test_calibration_fit_recovers_a_known_probability():
    rng = np.random.default_rng(0)
    score = rng.random(200000)
    truth = lambda s: 0.55 + 0.44 * s**2  # noqa: E731 - the known P(correct | score)
    correct = rng.random(score.size) < truth(score)
    cal = ConfidenceCalibration.fit(score, correct, knots=CONFIDENCE_KNOTS)
    k = np.array(CONFIDENCE_KNOTS)
    # The end bins straddle their knot by half a bin: the curvature shifts their mean a little.
    np.testing.assert_allclose(cal.probability[1:-1], truth(k[1:-1]), atol=0.02)
    p = cal(score.astype(np.float32))
    _, _, _, ece = reliability(p, correct)
    assert ece < 0.01
    assert np.all(np.diff(cal.probability) >= 0)


def test_calibration_validation_and_invalid_pixels():
    with pytest.raises(ValueError, match="non-decreasing"):
        ConfidenceCalibration(knots=(0.0, 1.0), probability=(0.9, 0.5))
    with pytest.raises(ValueError, match="knots must increase"):
        ConfidenceCalibration(knots=(0.1, 1.0), probability=(0.5, 0.9))
    with pytest.raises(ValueError, match="give 11 values"):
        MatcherConfig(confidence_probability=(0.5, 0.9))
    cal = MatcherConfig().calibration
    assert cal(np.zeros(3, np.float32)).tolist() == [0.0, 0.0, 0.0]  # invalid stays 0
    with pytest.raises(ValueError, match="too few pixels"):
        ConfidenceCalibration.fit(np.array([0.5] * 10), np.ones(10, bool), knots=CONFIDENCE_KNOTS)


def test_reliability_by_hand():
    p = np.array([0.05, 0.15, 0.15, 0.95, 0.95, 0.95, 0.95])
    y = np.array([False, False, True, True, True, True, False])
    pred, obs, n, ece = reliability(p, y, n_bins=10)
    assert n.tolist() == [1, 2, 0, 0, 0, 0, 0, 0, 0, 4]
    assert obs[1] == 0.5 and obs[9] == 0.75 and np.isnan(obs[2])
    assert ece == pytest.approx((1 * 0.05 + 2 * 0.35 + 4 * 0.2) / 7)


def test_bad_pixel_rate_at_density_against_sorting_by_hand():
    gt = np.array([[10.0, 10, 10, 10], [10, 10, 10, np.nan]])
    d = np.array([[10.0, 15, 10, 14], [10, np.nan, 10, 10]])
    conf = np.array([[0.9, 0.1, 0.8, 0.95], [0.7, 0.0, 0.3, 0.99]])
    mask = np.ones_like(gt, bool)
    # 7 pixels with ground truth; density 3/7 keeps conf 0.95 (bad), 0.9, 0.8 -> 1/3 bad.
    assert bad_pixel_rate_at_density(d, conf, gt, mask, density=3 / 7) == pytest.approx(1 / 3)
    assert bad_pixel_rate_at_density(d, conf, gt, mask, density=6 / 7) == pytest.approx(2 / 6)
    with pytest.raises(ValueError, match="outside"):
        bad_pixel_rate_at_density(d, conf, gt, mask, density=1.0)


def test_matcher_confidence_is_the_calibrated_score():
    rng = np.random.default_rng(2)
    right = (rng.random((48, 120)) * 255).astype(np.uint8)
    left = np.roll(right, 9, axis=1)
    m = StereoMatcher(config=MatcherConfig(num_disparities=32))
    d, p = m.compute(left, right)
    d_raw, s = m.compute(left, right, calibrated=False)
    np.testing.assert_array_equal(np.isnan(d), np.isnan(d_raw))
    np.testing.assert_allclose(p, m.config.calibration(s))
    valid = np.isfinite(d)
    assert np.all(p[valid] >= m.config.confidence_probability[0]) and np.all(p[~valid] == 0)
    assert np.nanmedian(d[:, 40:]) == pytest.approx(9.0, abs=0.1)
