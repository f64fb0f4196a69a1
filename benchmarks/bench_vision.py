"""Benchmark of the stereovision pipeline: matching quality and speed, likelihood speed vs OctoMap.

Run: ``python benchmarks/bench_vision.py`` (``BVM_BENCH_QUICK=1`` for a short run).

1. **Disparity quality at matched density** on the six shipped Middlebury pairs (2014 quarter
   resolution, 2003). The confidence table was fitted on ArtL, tsukuba and venus ("tune"); the
   figures on Motorcycle, Teddy and teddy are held out. Bad = |d - gt| > 2 px on non-occluded
   pixels. Baseline: one plain OpenCV SGBM pass with the same settings at uniqueness ratios
   u = 20 (the matcher's) / 30 / 40 / 50 (higher ratio = sparser, cleaner). ``StereoMatcher``
   is one pass at ratio 20 whose pixels are kept in order of confidence down to the baseline's
   density.
2. **Reliability** of the confidence as ``P(correct)``: predicted vs observed share correct per
   bin and the expected calibration error (ECE), per scene; and the **map at equal density**:
   the same disparities into the vision model with the calibrated confidence vs a constant one
   (every pixel the scene's mean P), scored against the ground-truth column distances.
   The same in the simulator, along a fixed gaze path (the same views for every matcher, no
   policy feedback): the map after 18 (quick: 9) one-second fixations, scored against the
   scene's true occupancy (precision, surface recall, free-space accuracy of
   ``bvm.experiment.metrics.occupancy_scores``).
3. **Matching speed** at 640 x 480 (Teddy, scaled by 640/450 and cropped to 480 rows):
   ``StereoMatcher.compute`` (one SGBM pass + confidence) against one plain OpenCV SGBM pass
   measured in the same run.
4. **Likelihood speed**: that frame's disparity + confidence -> the likelihood over the paper's
   324,000-cell grid (:meth:`VisionSensorModel.likelihood`). Teddy's camera has a narrow field
   of view (f = 2133 px at 640 px: 17 x 13 deg, about 110 grid columns), so the frame is also
   re-interpreted with an IMPEP-like wide camera (f = 500 px: 65 x 51 deg, about 1,400 columns;
   disparities scaled by 500/2133 so that every pixel keeps its depth), the heavier and the
   representative case. Both are compared with (a) the same measurement
   computed with plain NumPy (eq. 11 points, ``GridSpec`` binning, argsort + median per column)
   and (b) inserting the same frame's 3-D points into an OctoMap (``pyoctomap``,
   ``insertPointCloud``: ray casting from the cyclopean point, 2.5 m reach) at 40 mm (the
   paper's Cartesian comparison) and 20 mm voxels. The log-spherical grid needs no ray casting:
   every pixel falls in exactly one line of sight, and a line of sight is N = 10 cells.
"""

from __future__ import annotations

import dataclasses
import math
import os
import statistics
import time

import cv2
import numpy as np

from bvm.grid import GridSpec, cartesian_to_spherical
from bvm.vision import MatcherConfig, StereoCamera, StereoMatcher, VisionSensorModel, reproject_cyclopean
from bvm.vision.calibration import sigma_min_from_reprojection
from bvm.vision.confidence import CORRECT_THRESHOLD_PX, reliability
from bvm.vision.middlebury import (
    MIDDLEBURY2003_SCENES,
    MIDDLEBURY2014_SCENES,
    bad_pixel_rate,
    bad_pixel_rate_at_density,
    load_middlebury2003,
    load_middlebury2014,
)
from bvm.vision.sensor_model import occlusion_likelihood, population_code

QUICK = os.environ.get("BVM_BENCH_QUICK", "") not in ("", "0")
REPEATS = 5 if QUICK else 20
OCTOMAP_REPEATS = 1 if QUICK else 3
WIDTH, HEIGHT = 640, 480
SIGMA_MIN_M = 0.05
PRIOR_OCCUPANCY = 0.1
OCTOMAP_RESOLUTIONS_M = (0.04, 0.02)


WIDE_FOCAL_PX = 500.0


def _median_wall_cpu(fn, repeats: int = REPEATS) -> tuple[float, float]:
    """Median wall-clock and CPU (this process) seconds per call; the machine is shared."""
    fn()  # warm-up (compilation, caches)
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), statistics.median(cpu)


def _num_disparities(max_disparity_px: float) -> int:
    return int(math.ceil(max_disparity_px / 16.0) * 16)


#: Scenes the confidence table was fitted on (the rest are held out).
TUNE_SCENES = ("ArtL", "tsukuba", "venus")
#: Uniqueness ratios of the plain-SGBM baseline, above the matcher's own (percent).
UNIQUENESS_STEPS = (0, 10, 20, 30)


def _scenes():
    out = [("2014q/" + s, load_middlebury2014(s)) for s in MIDDLEBURY2014_SCENES]
    return out + [("2003/" + s, load_middlebury2003(s)) for s in MIDDLEBURY2003_SCENES]


def _split(sc) -> str:
    return "tune" if sc.name in TUNE_SCENES else "held-out"


def plain_sgbm(cfg: MatcherConfig, channels: int, uniqueness: int) -> cv2.StereoSGBM:
    """One OpenCV SGBM pass with the matcher's settings (the baseline)."""
    area = channels * cfg.block_size**2
    return cv2.StereoSGBM_create(
        minDisparity=cfg.min_disparity_px, numDisparities=cfg.num_disparities, blockSize=cfg.block_size,
        P1=cfg.p1_factor * area, P2=cfg.p2_factor * area, disp12MaxDiff=-1, preFilterCap=cfg.pre_filter_cap,
        uniquenessRatio=uniqueness, speckleWindowSize=cfg.speckle_window_px, speckleRange=cfg.speckle_range_px,
        mode=cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    )


def _plain_disparity(cfg, left, right, uniqueness):
    raw = plain_sgbm(cfg, left.shape[2] if left.ndim == 3 else 1, uniqueness).compute(left, right)
    return np.where(raw > (cfg.min_disparity_px - 1) * 16, raw / 16.0, np.nan).astype(np.float32)


def quality_table(scenes) -> dict:
    print("\n## Disparity quality at matched density (bad = |d - gt| > 2 px on non-occluded pixels)")
    print(f"baseline: one plain SGBM pass at uniqueness ratio u; ours: StereoMatcher (one pass, "
          f"u = {MatcherConfig().uniqueness_ratio}) keeping its most confident pixels down to the baseline's density")
    print(f"{'scene':<20}{'split':>9}{'u':>4}{'density':>9}{'plain bad':>11}{'ours bad':>10}{'ours/plain':>12}")
    matched = {}
    worst = 0.0
    for name, sc in scenes:
        cfg = MatcherConfig(num_disparities=_num_disparities(sc.max_disparity_px))
        d, conf = StereoMatcher(config=cfg).compute(sc.left, sc.right)
        matched[name] = (sc, d, conf)
        for u in (cfg.uniqueness_ratio + du for du in UNIQUENESS_STEPS):
            r = bad_pixel_rate(_plain_disparity(cfg, sc.left, sc.right, u), sc.gt_disparity_px, sc.nonoccluded)
            own = bad_pixel_rate(d, sc.gt_disparity_px, sc.nonoccluded)["density"]
            dens = min(r["density"], own)
            ours = bad_pixel_rate_at_density(d, conf, sc.gt_disparity_px, sc.nonoccluded, density=dens)
            ratio = ours / r["bad_valid"] if r["bad_valid"] > 0 else float("nan")
            worst = max(worst, ratio)
            print(f"{name:<20}{_split(sc):>9}{u:>4}{r['density']:>9.3f}{r['bad_valid']:>11.4f}{ours:>10.4f}{ratio:>12.3f}")
    print(f"(largest ours/plain ratio: {worst:.3f}; the confidence table was fitted on {', '.join(TUNE_SCENES)})")
    return matched


def reliability_and_map_tables(matched) -> None:
    print("\n## Reliability of the confidence as P(correct) (predicted / observed share correct per bin)")
    print(f"{'scene':<20}{'split':>9}{'ECE':>7}  bins 0.6-0.7 / 0.7-0.8 / 0.8-0.9 / 0.9-1.0 (pixels)")
    for name, (sc, d, conf) in matched.items():
        m = sc.nonoccluded & np.isfinite(sc.gt_disparity_px) & np.isfinite(d)
        pred, obs, n, ece = reliability(conf[m], np.abs(d[m] - sc.gt_disparity_px[m]) <= CORRECT_THRESHOLD_PX)
        cells = "  ".join(f"{pred[b]:.2f}/{obs[b]:.2f} ({n[b]})" for b in range(6, 10) if n[b])
        print(f"{name:<20}{_split(sc):>9}{ece:>7.3f}  {cells}")
    print("\n## Map at equal density: calibrated confidence vs a constant one (same pixels, one update)")
    print("within1 = share of ground-truth columns whose most occupied cell is within one cell of the truth")
    print(f"{'scene':<20}{'split':>9}{'columns':>9}{'within1 P':>11}{'within1 const':>15}")
    for name, (sc, d, conf) in matched.items():
        if sc.camera is None or sc.name not in MAP_GRIDS:
            continue
        rmin, rmax, n = MAP_GRIDS[sc.name]
        spec = GridSpec(n_rho=n, rho_min=rmin, rho_max=rmax, theta_range_deg=(-30, 30), d_theta_deg=1.0,
                        phi_range_deg=(-20, 20), d_phi_deg=1.0)
        sigma = sigma_min_from_reprojection(sc.camera, MAP_REPROJECTION_ERROR_PX, rho_m=rmax)
        model = VisionSensorModel(spec, sc.camera, sigma_min_m=sigma, prior_occupancy=PRIOR_OCCUPANCY)
        gt_cell = gt_column_cells(sc, spec)
        const = np.where(conf > 0, np.float32(conf[conf > 0].mean()), 0).astype(np.float32)
        scores = []
        for c in (conf, const):
            L = model.likelihood(d, c)
            occ = L[1] * PRIOR_OCCUPANCY / (L[1] * PRIOR_OCCUPANCY + L[0] * (1 - PRIOR_OCCUPANCY))
            cols = (gt_cell >= 0) & np.any(L[0] != L[1], axis=0)
            scores.append((int(cols.sum()), float(np.mean(np.abs(np.argmax(occ, 0) - gt_cell)[cols] <= 1))))
        print(f"{name:<20}{_split(sc):>9}{scores[0][0]:>9}{scores[0][1]:>11.3f}{scores[1][1]:>15.3f}")


#: Grids (rho_min, rho_max m, N) that cover the metric scenes' depths.
MAP_GRIDS = {"ArtL": (0.8, 2.5, 12), "Motorcycle": (0.8, 5.0, 20), "Teddy": (0.8, 2.5, 12)}
#: Corner error assumed for the Middlebury pairs (they ship no calibration residuals), px.
MAP_REPROJECTION_ERROR_PX = 0.5


def gt_column_cells(sc, spec: GridSpec, min_pixels: int = 5):
    """Ground-truth distance cell of each grid column (median GT distance of its pixels), -1 if none."""
    pts = reproject_cyclopean(sc.gt_disparity_px, sc.camera).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    rho, theta, phi = cartesian_to_spherical(pts)
    idx, inside = spec.spherical_to_index(np.full_like(rho, spec.rho_centers[0]), theta, phi)
    col = idx[inside, 1] * spec.n_phi + idx[inside, 2]
    rho = rho[inside]
    order = np.argsort(col, kind="stable")
    cols, starts = np.unique(col[order], return_index=True)
    gt_rho = np.full(spec.n_theta * spec.n_phi, np.nan)
    for c, seg in zip(cols, np.split(rho[order], starts[1:])):
        if seg.size >= min_pixels:
            gt_rho[c] = np.median(seg)
    finite = np.isfinite(gt_rho)
    cell, ok = spec.spherical_to_index(np.where(finite, gt_rho, 0.0), 0.0, 0.0)
    return np.where(ok & finite, cell[:, 0], -1).reshape(spec.n_theta, spec.n_phi)


#: Fixed gaze path of the simulator comparison: pan (deg) x tilt (deg), one second each.
PATH_PAN_DEG = (-60.0, -45.0, -30.0, -15.0, 0.0, 15.0, 30.0, 45.0, 60.0)
PATH_TILT_DEG = (-10.0,) if QUICK else (-10.0, 10.0)


class _ConstantConfidence:
    """A matcher's disparities with one confidence for every valid pixel (equal density)."""

    def __init__(self, matcher, value: float) -> None:
        self.matcher, self.value = matcher, np.float32(value)

    def compute(self, left, right):
        d, c = self.matcher.compute(left, right)
        return d, np.where(c > 0, self.value, np.float32(0.0)).astype(np.float32)


class _PlainSgbm:
    """One plain OpenCV SGBM pass at ``uniqueness`` with a constant confidence."""

    def __init__(self, cfg: MatcherConfig, uniqueness: int, value: float) -> None:
        self.cfg, self.u, self.value = cfg, uniqueness, np.float32(value)

    def compute(self, left, right):
        d = _plain_disparity(self.cfg, left, right, self.u)
        return d, np.where(np.isfinite(d), self.value, np.float32(0.0)).astype(np.float32)


def simulated_map_table() -> None:
    from bvm.exploration import observed_columns
    from bvm.experiment import ExperimentConfig
    from bvm.experiment.metrics import OCCUPIED_THRESHOLD, occupancy_scores
    from bvm.experiment.models import matcher_config, vision_config
    from bvm.experiment.runner import resolve_scenario
    from bvm.map import BVM
    from bvm.sim.simulator import Simulator

    scenario = resolve_scenario("single_speaker")
    ecfg = ExperimentConfig()
    camera = scenario.sim.camera.with_resolution(ecfg.image_width_px, ecfg.image_height_px)
    spec = GridSpec()
    steps_per_fixation = int(round(ecfg.rate_hz))
    vision_every = int(round(ecfg.rate_hz / ecfg.vision_rate_hz))

    def run(make):
        sim = Simulator(scenario, seed=ecfg.seed, camera=camera)
        mcfg = matcher_config(spec, sim.stereo_camera)
        matcher = make(mcfg)
        model = VisionSensorModel.from_config(spec, sim.stereo_camera, vision_config(spec, sim.stereo_camera))
        bvm_map, seen = BVM(spec), np.zeros((spec.n_theta, spec.n_phi), bool)
        for tilt in PATH_TILT_DEG:
            for pan in PATH_PAN_DEG:
                sim.command_gaze(math.radians(pan), math.radians(tilt))
                for k in range(steps_per_fixation):
                    sim.advance(1.0 / ecfg.rate_hz)
                    if k % vision_every:
                        bvm_map.predict()
                        continue
                    left, right, _ = sim.render_stereo()
                    L = model.likelihood(*matcher.compute(left, right), R_EH=sim.R_EH)
                    seen |= observed_columns(L, spec)
                    bvm_map.step(L)
        return occupancy_scores(bvm_map.occupancy, sim.ground_truth_occupancy(spec), seen,
                                occupied_threshold=OCCUPIED_THRESHOLD)

    n_fix = len(PATH_PAN_DEG) * len(PATH_TILT_DEG)
    print(f"\n## Simulated map along a fixed gaze path ({n_fix} fixations of 1 s, single_speaker, "
          f"{camera.width_px}x{camera.height_px}, vision {ecfg.vision_rate_hz:g} Hz, map {ecfg.rate_hz:g} Hz)")
    print(f"{'matcher':<60}{'precision':>10}{'recall':>8}{'free acc':>10}{'columns':>9}")
    p_mean = float(np.mean(MatcherConfig().confidence_probability[-3:]))
    rows = [
        ("StereoMatcher, P(correct)", lambda c: StereoMatcher(config=c)),
        (f"StereoMatcher, constant confidence {p_mean:.2f} (equal density)",
         lambda c: _ConstantConfidence(StereoMatcher(config=c), p_mean)),
        (f"plain SGBM u=10 (denser), constant {p_mean:.2f} (baseline)", lambda c: _PlainSgbm(c, 10, p_mean)),
    ]
    for name, make in rows:
        s = run(make)
        print(f"{name:<60}{s['precision']:>10.3f}{s['surface_recall']:>8.3f}{s['free_accuracy']:>10.3f}"
              f"{int(s['n_observed_columns']):>9}")


def teddy_640x480():
    """Teddy (2014 quarter) scaled to 640 px wide and cropped to 480 rows: images, GT, camera."""
    sc = load_middlebury2014("Teddy")
    s = WIDTH / sc.left.shape[1]
    size = (WIDTH, round(sc.left.shape[0] * s))
    top = (size[1] - HEIGHT) // 2
    crop = slice(top, top + HEIGHT)
    left = cv2.resize(sc.left, size, interpolation=cv2.INTER_LINEAR)[crop]
    right = cv2.resize(sc.right, size, interpolation=cv2.INTER_LINEAR)[crop]
    gt = cv2.resize(sc.gt_disparity_px, size, interpolation=cv2.INTER_NEAREST)[crop] * np.float32(s)
    cam = sc.camera.scaled(s)
    cam = dataclasses.replace(cam, cy_px=cam.cy_px - top, height_px=HEIGHT)
    return left, right, gt, cam, _num_disparities(sc.max_disparity_px * s)


def numpy_column_measurements(disp, conf, cam: StereoCamera, spec: GridSpec):
    """Reference NumPy path of the per-column median distance and agreeing confidence."""
    pts = reproject_cyclopean(disp, cam).reshape(-1, 3)
    c = conf.ravel()
    ok = np.all(np.isfinite(pts), axis=1) & (c > 0)
    rho, theta, phi = cartesian_to_spherical(pts[ok])
    idx, inside = spec.spherical_to_index(np.full_like(rho, spec.rho_centers[0]), theta, phi)
    col = idx[inside, 1] * spec.n_phi + idx[inside, 2]
    rho, cc = rho[inside], c[ok][inside]
    order = np.argsort(col, kind="stable")
    col, rho, cc = col[order], rho[order], cc[order]
    cols, starts, counts = np.unique(col, return_index=True, return_counts=True)
    half = 0.5 * math.log(spec.b)
    rho_hat = np.empty(cols.size)
    lam = np.empty(cols.size)
    for i, (a, n) in enumerate(zip(starts, counts)):
        r = rho[a:a + n]
        med = np.median(r)
        rho_hat[i] = med
        lam[i] = cc[a:a + n][np.abs(np.log(r / med)) <= half].sum() / n
    return cols, rho_hat, lam


def numpy_likelihood(disp, conf, cam, spec):
    cols, rho_hat, lam = numpy_column_measurements(disp, conf, cam, spec)
    keep = (lam > 0) & (rho_hat > spec.rho_min)
    L = np.ones((2, spec.n_rho, spec.n_theta * spec.n_phi), np.float32)
    P = population_code(rho_hat[keep], lam[keep], spec.rho_edges, sigma_min_m=SIGMA_MIN_M, outlier_floor=0.01)
    Lm = occlusion_likelihood(P, prior_occupancy=PRIOR_OCCUPANCY)
    L[:, :, cols[keep]] = (Lm / Lm.max(axis=(0, 2), keepdims=True)).transpose(0, 2, 1)
    return L.reshape(2, *spec.shape)


def speed_tables() -> None:
    left, right, gt, cam, ndisp = teddy_640x480()
    cfg = MatcherConfig(num_disparities=ndisp)
    matcher = StereoMatcher(config=cfg)
    plain = plain_sgbm(cfg, 3, cfg.uniqueness_ratio)
    t_ours, c_ours = _median_wall_cpu(lambda: matcher.compute(left, right), max(3, REPEATS // 4))
    t_plain, c_plain = _median_wall_cpu(lambda: plain.compute(left, right), max(3, REPEATS // 4))
    disp, conf = matcher.compute(left, right)
    valid = np.isfinite(disp)
    bad = np.mean(np.abs(disp - gt)[valid & np.isfinite(gt)] > 2.0)
    print(f"\n## Stereo matching at {WIDTH}x{HEIGHT} (Teddy scaled, {ndisp} disparities, "
          f"density {valid.mean():.2f}, bad {bad:.3f})")
    print("(OpenCV may use several threads: cpu can exceed wall)")
    print(f"{'method':<46}{'ms wall':>9}{'ms cpu':>9}{'1/s wall':>9}{'x wall':>8}{'x cpu':>8}")
    print(f"{'OpenCV SGBM, one pass (baseline)':<46}{t_plain * 1e3:>9.1f}{c_plain * 1e3:>9.1f}"
          f"{1 / t_plain:>9.1f}{1.0:>8.2f}{1.0:>8.2f}")
    print(f"{'StereoMatcher.compute (1 pass + confidence)':<46}{t_ours * 1e3:>9.1f}{c_ours * 1e3:>9.1f}"
          f"{1 / t_ours:>9.1f}{t_ours / t_plain:>8.2f}{c_ours / c_plain:>8.2f}")

    spec = GridSpec()
    s = WIDE_FOCAL_PX / cam.focal_px
    wide = dataclasses.replace(cam, focal_px=WIDE_FOCAL_PX, doffs_px=cam.doffs_px * s,
                               cx_px=(WIDTH - 1) / 2, cy_px=(HEIGHT - 1) / 2)
    for label, camera, d in (("Teddy camera, f = %.0f px" % cam.focal_px, cam, disp),
                             ("wide camera, f = %.0f px" % WIDE_FOCAL_PX, wide, (disp * s).astype(np.float32))):
        _likelihood_table(label, camera, spec, d, conf)


def _likelihood_table(label, cam, spec, disp, conf) -> None:
    model = VisionSensorModel(spec, cam, sigma_min_m=SIGMA_MIN_M, prior_occupancy=PRIOR_OCCUPANCY)
    out = np.empty((2, *spec.shape), np.float32)
    L = model.likelihood(disp, conf)
    L_ref = numpy_likelihood(disp, conf, cam, spec)
    agree = np.mean(np.isclose(L, L_ref, rtol=1e-3, atol=1e-6))
    t_model, c_model = _median_wall_cpu(lambda: model.likelihood(disp, conf))
    rows = [("VisionSensorModel.likelihood (Numba)", t_model, c_model),
            ("  same, into a reused out= array", *_median_wall_cpu(lambda: model.likelihood(disp, conf, out=out))),
            ("  of which column_measurements", *_median_wall_cpu(lambda: model.column_measurements(disp, conf))),
            ("same, plain NumPy (baseline)", *_median_wall_cpu(lambda: numpy_likelihood(disp, conf, cam, spec),
                                                              max(3, REPEATS // 4)))]
    valid = np.isfinite(disp)
    measured = int(np.any(L[0] != L[1], axis=0).sum())
    fov = cam.fov_deg
    print(f"\n## Disparity -> likelihood over the paper grid {spec.shape} ({spec.n_cells:,} cells), {label} "
          f"({fov[0]:.0f} x {fov[1]:.0f} deg)")
    print(f"{int(valid.sum()):,} valid pixels, {measured} measured columns = {measured * spec.n_rho:,} cells; "
          f"the NumPy path agrees on {agree:.4f} of the cells")

    points = reproject_cyclopean(disp, cam).reshape(-1, 3)
    points = points[np.all(np.isfinite(points), axis=1)].astype(np.float64)
    try:
        import pyoctomap
    except ImportError:  # pragma: no cover - peer not installed
        pyoctomap = None
        print("(pyoctomap is not installed: OctoMap comparison skipped)")
    if pyoctomap is not None:
        origin = np.zeros(3)
        for res in OCTOMAP_RESOLUTIONS_M:
            for discretize in (False, True):
                def insert(res=res, discretize=discretize):
                    tree = pyoctomap.OcTree(res)
                    tree.insertPointCloud(points, origin, max_range=spec.rho_max, discretize=discretize)
                    return tree
                t, c = _median_wall_cpu(insert, OCTOMAP_REPEATS)
                leaves = insert().getNumLeafNodes()
                name = f"OctoMap {res * 1000:.0f} mm{', discretize' if discretize else ''} ({leaves:,} leaves)"
                rows.append((name, t, c))
    print("(cpu = this process's CPU time: on a shared machine the wall clock includes waiting for a core)")
    print(f"{'method':<52}{'ms wall':>9}{'ms cpu':>9}{'1/s wall':>9}{'1/s cpu':>9}{'x wall':>8}{'x cpu':>8}")
    for name, t, c in rows:
        print(f"{name:<52}{t * 1e3:>9.1f}{c * 1e3:>9.1f}{1 / t:>9.1f}{1 / max(c, 1e-9):>9.1f}"
              f"{t / t_model:>8.1f}{c / c_model:>8.1f}")


def main() -> None:
    print(f"bvm stereovision benchmark{' (quick)' if QUICK else ''}")
    matched = quality_table(_scenes())
    reliability_and_map_tables(matched)
    simulated_map_table()
    speed_tables()


if __name__ == "__main__":
    main()
