"""Vision teaching audition in the loop (bvm.loop.crossmodal): the visual label against a direct sum
of head-frame directions, its refusals, the adapter against known answers, and the closed loop on a
head the model was not calibrated on, scored against the simulator's ground truth."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from test_audition_adaptation import _cues, _synthetic_model, fabian_blocks

from bvm.audition import AdaptationConfig, BinauralSensorModel, adapt_model, fit_adaptation
from bvm.datasets import data_path
from bvm.experiment import ExperimentConfig, run_experiment
from bvm.geometry import angles_to_direction, direction_to_angles, head_rotation
from bvm.grid import GridSpec
from bvm.loop import CrossModalAdapter, CrossModalConfig, visual_label
from bvm.loop.crossmodal import LOOP_ADAPTATION
from bvm.loop.evidence import FREE, UNKNOWN

SPEC = GridSpec(n_rho=6, d_theta_deg=2.0, d_phi_deg=4.0)
IN_VIEW = np.ones(SPEC.shape[1:], bool)


def _frame(centre_deg: float, *, half_width_deg: float = 5.0, depth: int = 2, R_EH: np.ndarray | None = None,
           background: int = FREE) -> np.ndarray:
    """Findings: ``background`` everywhere, a blob ranged at ``depth`` within ``half_width_deg`` of
    head-frame azimuth ``centre_deg`` and within 10 deg of the head's horizontal plane."""
    R = np.eye(3) if R_EH is None else R_EH
    th, ph = np.meshgrid(SPEC.theta_centers, SPEC.phi_centers, indexing="ij")
    th_h, ph_h = direction_to_angles(angles_to_direction(th, ph) @ R)
    found = np.full(SPEC.shape[1:], background, dtype=np.intp)
    blob = (np.abs(np.degrees(np.angle(np.exp(1j * (th_h - math.radians(centre_deg)))))) <= half_width_deg) \
        & (np.abs(np.degrees(ph_h)) <= 10.0)
    found[blob] = depth
    return found


def _reference_label(found: np.ndarray, depth: int, R_EH: np.ndarray) -> float:
    """The azimuth of the sum of the blob columns' head-frame unit vectors, column by column in float64."""
    total = np.zeros(3)
    for j, th in enumerate(SPEC.theta_centers):
        for k, ph in enumerate(SPEC.phi_centers):
            if found[j, k] == depth:
                total += R_EH.T @ angles_to_direction(float(th), float(ph))  # d_H = R_EH^T d_E
    return float(direction_to_angles(total)[0])


def test_label_is_the_blobs_mean_head_frame_direction_for_a_turned_head():
    R = head_rotation(math.radians(25.0), math.radians(-12.0))
    found = _frame(7.0, R_EH=R)
    got = visual_label(found, IN_VIEW, SPEC, R, heard_azimuth_rad=math.radians(-4.0))
    assert got is not None
    assert abs(got - _reference_label(found, 2, R)) <= 1e-9
    assert abs(math.degrees(got) - 7.0) <= 0.6  # the blob's centre, to the grid's quantisation


def test_label_takes_the_foreground_in_front_of_a_wall_and_not_what_is_behind():
    """A talker (depth 2) in front of a wall ranged at depth 5 everywhere else: the label is the
    talker's, the wall (three cells behind, beyond the depth margin) is not merged into it."""
    found = _frame(-13.0, background=5)  # -13 deg: a column centre, so the blob is symmetric about it
    got = visual_label(found, IN_VIEW, SPEC, np.eye(3), heard_azimuth_rad=math.radians(-3.0))
    assert got is not None and abs(math.degrees(got) + 13.0) <= 1e-6
    # with the depth margin reaching the wall, blob and wall are one surface: far too wide, refused
    wide = CrossModalConfig(depth_margin_cells=3)
    assert visual_label(found, IN_VIEW, SPEC, np.eye(3), heard_azimuth_rad=math.radians(-3.0), config=wide) is None


def test_label_seed_by_angle_takes_the_talker_and_not_a_nearer_object_beside_it():
    """A talker (depth 3, at -1 deg) in front of a wall (depth 5), and a nearer object (depth 1, at
    +13 deg) inside the 20-deg search cone: seeded by depth the label is the object's; seeded by
    angle, from the heard +1 deg, it is the talker's. Heard beside the talker, on the wall, the
    angle seed refuses (the wall is far too wide) rather than label the object."""
    found = _frame(-1.0, depth=3, background=5)
    nearer = _frame(13.0, half_width_deg=3.0, depth=1)
    found[nearer == 1] = 1
    heard = math.radians(1.0)
    by_depth = visual_label(found, IN_VIEW, SPEC, np.eye(3), heard_azimuth_rad=heard)
    assert by_depth is not None and abs(math.degrees(by_depth) - 13.0) <= 1e-6
    angle = CrossModalConfig(label_seed="angle")
    by_angle = visual_label(found, IN_VIEW, SPEC, np.eye(3), heard_azimuth_rad=heard, config=angle)
    assert by_angle is not None and abs(by_angle - _reference_label(found, 3, np.eye(3))) <= 1e-9
    assert abs(math.degrees(by_angle) + 1.0) <= 1e-6
    assert visual_label(found, IN_VIEW, SPEC, np.eye(3), heard_azimuth_rad=math.radians(-12.0), config=angle) is None
    # a lone blob: both seeds give the same label
    lone = _frame(7.0)
    assert visual_label(lone, IN_VIEW, SPEC, np.eye(3), heard_azimuth_rad=math.radians(4.0), config=angle) == \
        visual_label(lone, IN_VIEW, SPEC, np.eye(3), heard_azimuth_rad=math.radians(4.0))
    with pytest.raises(ValueError, match="label_seed must be one of"):
        CrossModalConfig(label_seed="nearest")


def test_label_seed_angle_then_depth_falls_back_to_the_depth_seed_only_where_the_angle_seed_refuses():
    """The frame of the test above. Heard at +1 deg the angle seed labels the talker, and so does
    "angle_then_depth" (not the nearer object the depth seed takes). Heard at -12 deg, on the wall,
    the angle seed refuses; "angle_then_depth" then takes the depth seed's label, the talker (the
    nearer object at +13 deg lies outside that cone)."""
    found = _frame(-1.0, depth=3, background=5)
    found[_frame(13.0, half_width_deg=3.0, depth=1) == 1] = 1
    seeds = {k: CrossModalConfig(label_seed=k) for k in ("depth", "angle", "angle_then_depth")}

    def label(heard_deg: float, seed: str) -> float | None:
        return visual_label(found, IN_VIEW, SPEC, np.eye(3), heard_azimuth_rad=math.radians(heard_deg),
                            config=seeds[seed])

    assert label(1.0, "angle_then_depth") == label(1.0, "angle") != label(1.0, "depth")
    assert label(-12.0, "angle") is None
    wall_side = label(-12.0, "angle_then_depth")
    assert wall_side is not None and wall_side == label(-12.0, "depth")
    assert abs(math.degrees(wall_side) + 1.0) <= 1e-6
    # where neither seed finds a blob that passes the tests, neither does the fallback
    assert label(-40.0, "angle_then_depth") is None and label(-40.0, "depth") is None


def test_label_is_refused_when_the_blob_may_go_on_out_of_view_or_is_not_one_talker():
    found = _frame(10.0)
    heard = math.radians(8.0)
    assert visual_label(found, IN_VIEW, SPEC, np.eye(3), heard_azimuth_rad=heard) is not None
    cut = IN_VIEW.copy()
    cut[np.degrees(SPEC.theta_centers) > 15.0 + 1e-9] = False  # the view ends just right of the blob
    assert visual_label(found, cut, SPEC, np.eye(3), heard_azimuth_rad=heard) is None
    assert visual_label(_frame(10.0, half_width_deg=20.0), IN_VIEW, SPEC, np.eye(3), heard_azimuth_rad=heard) is None
    assert visual_label(found, IN_VIEW, SPEC, np.eye(3), heard_azimuth_rad=math.radians(60.0)) is None  # nothing near
    tiny = CrossModalConfig(min_columns=100)
    assert visual_label(found, IN_VIEW, SPEC, np.eye(3), heard_azimuth_rad=heard, config=tiny) is None
    unseen = np.full(SPEC.shape[1:], UNKNOWN)
    assert visual_label(unseen, IN_VIEW, SPEC, np.eye(3), heard_azimuth_rad=heard) is None


def test_label_bad_input():
    with pytest.raises(ValueError, match="column shape"):
        visual_label(np.zeros((3, 3), np.intp), IN_VIEW, SPEC, np.eye(3), heard_azimuth_rad=0.0)
    with pytest.raises(ValueError, match="finite"):
        visual_label(_frame(0.0), IN_VIEW, SPEC, np.eye(3), heard_azimuth_rad=math.nan)
    with pytest.raises(ValueError, match="min_labels"):
        CrossModalConfig(min_labels=10, max_labels=5)
    with pytest.raises(ValueError, match="gate_deg"):
        CrossModalConfig(gate_deg=0.0)
    with pytest.raises(TypeError, match="AdaptationConfig"):
        CrossModalConfig(adaptation={"offset_prior_sd_deg": 5.0})
    with pytest.raises(TypeError, match="BinauralSensorModel"):
        CrossModalAdapter("model.npz", SPEC)


def test_adapter_learns_a_turned_midline_from_visual_labels():
    """Blocks of a head whose midline is turned by -6 deg and whose ITDs are 8 % larger, each with a
    frame that ranges a blob at the source: after ``min_labels`` kept blocks the adapter refits and
    hears through a model near the truth; blocks without a frame, with the blob far from the heard
    direction (gate) or undetected are not kept; the fit uses the newest ``max_labels`` blocks. (The
    ITD scale is fitted here, ``AdaptationConfig()``: labels spread over +-25 deg identify it.)"""
    model = _synthetic_model()
    truth = adapt_model(model, offset_rad=math.radians(-6.0), itd_scale=1.08)
    rng = np.random.default_rng(11)
    cfg = CrossModalConfig(min_labels=40, refit_every=10, max_labels=50, adaptation=AdaptationConfig())
    adapter = CrossModalAdapter(model, SPEC, config=cfg)

    def block(deg: float):
        j = int(np.argmin(np.abs(np.angle(np.exp(1j * (math.radians(deg) - truth.azimuth))))))
        return _cues(rng.normal(truth.itd_mean_s[0, j], truth.itd_sd_s[0, j]),
                     rng.normal(truth.ild_mean_db[0, j, 0], truth.ild_sd_db[0, j, 0]))

    centres = np.degrees(SPEC.theta_centers[np.abs(np.degrees(SPEC.theta_centers)) <= 25.0])
    for i, deg in enumerate(rng.choice(centres, 39)):
        rec = adapter.observe(0.1 * i, block(deg), (_frame(deg), IN_VIEW), np.eye(3))
        assert rec.kept and abs(math.degrees(rec.label_azimuth_rad) - deg) <= 0.6, rec
    assert not adapter.refit_due()
    no_frame = adapter.observe(4.0, block(0.0), None, np.eye(3))
    assert not no_frame.kept and math.isnan(no_frame.label_azimuth_rad)
    other = adapter.observe(4.1, block(-20.0), (_frame(20.0), IN_VIEW), np.eye(3))  # a blob 40 deg off
    assert other is not None and not other.kept
    assert adapter.observe(4.2, dataclasses.replace(block(0.0), detected=False), (_frame(0.0), IN_VIEW),
                           np.eye(3)) is None
    assert adapter.observe(4.3, block(5.0), (_frame(5.0), IN_VIEW), np.eye(3)).kept
    assert adapter.refit_due() and adapter.n_kept == 40
    fit = adapter.refit(4.3).result
    assert abs(math.degrees(fit.offset_rad) + 6.0) <= 1.5 and abs(fit.itd_scale - 1.08) <= 0.08, fit
    assert fit.n_blocks == 40 and adapter.model is not model and adapter.base_model is model
    for i in range(20):  # 60 kept: the next fit uses the newest 50
        deg = float(rng.choice(centres))
        adapter.observe(5.0 + 0.1 * i, block(deg), (_frame(deg), IN_VIEW), np.eye(3))
    assert adapter.refit_due()
    assert adapter.refit(7.0).result.n_blocks == 50
    kept = np.degrees([b.label_azimuth_rad for b in adapter.blocks if b.kept])
    spread = adapter.summary()["label_azimuth_deg"]
    assert kept.size == adapter.n_kept and spread == pytest.approx(dict(zip(("p10", "median", "p90"),
                                                                np.percentile(kept, (10, 50, 90)))))
    assert CrossModalAdapter(model, SPEC).summary()["label_azimuth_deg"] is None
    heard_before = [abs(math.degrees(model.localise(block(d))[0]) - d) for d in (-15.0, 0.0, 15.0) for _ in range(5)]
    heard_after = [abs(math.degrees(adapter.model.localise(block(d))[0]) - d) for d in (-15.0, 0.0, 15.0)
                   for _ in range(5)]
    assert np.median(heard_after) < np.median(heard_before), (heard_before, heard_after)


def test_config_round_trip_and_validation():
    cfg = ExperimentConfig(crossmodal=CrossModalConfig(min_labels=6, refit_every=6), ears_hrtf="fabian",
                           audition_head="qu_kemar_3m", room_rt60_s=0.3)
    assert ExperimentConfig.from_dict(cfg.to_dict()) == cfg
    by_evidence = dataclasses.replace(cfg, crossmodal=CrossModalConfig(adaptation=AdaptationConfig(itd_scale_choice="evidence")))
    assert ExperimentConfig.from_dict(by_evidence.to_dict()) == by_evidence
    with pytest.raises(ValueError, match="room_rt60_s"):
        ExperimentConfig(room_rt60_s=float("nan"))
    with pytest.raises(ValueError, match="fused"):
        ExperimentConfig(modality="audio", crossmodal=CrossModalConfig())
    with pytest.raises(ValueError, match="audition_head"):
        ExperimentConfig(audition_head="kemar")


def _oracle_midline_deg() -> float:
    """The midline fitted through the shipped QU KEMAR model on FABIAN's HRIRs with true labels: 31
    frontal 0.2 s blocks (the loop's length) of a talker, -15..15 deg, 30 dB."""
    model = BinauralSensorModel.load(data_path("calibration", "binaural_qu_kemar_3m.npz"))
    cues, az = fabian_blocks(model, range(-15, 16), block_s=0.2, rng=np.random.default_rng(9))
    return math.degrees(fit_adaptation(model, cues, az, config=LOOP_ADAPTATION).offset_rad)  # the loop's fit


def test_closed_loop_on_an_unseen_head_learns_its_midline_from_what_the_cameras_see(tmp_path):
    """The simulated robot hears through FABIAN's measured HRIRs (never calibrated on), its model
    is the QU KEMAR one. In 40 s of the single-speaker scene the adapter's visual labels are within
    a degree of the talker's true direction (median), it refits, and the midline it finds lies
    within 1 deg of the one fitted offline on the same heads with true labels (the oracle); the
    front bias of what is heard falls."""
    cfg = ExperimentConfig(duration_s=40.0, seed=0, ears_hrtf="fabian", audition_head="qu_kemar_3m",
                           crossmodal=CrossModalConfig(min_labels=8, refit_every=8), snapshot_times_s=())
    res = run_experiment(cfg, tmp_path / "run", figures=False)
    a = res.metrics["audition_adaptation"]
    assert a["n_labelled"] >= 8 and a["fits"], a
    assert a["n_labelled"] <= a["n_visual_labels"] <= a["n_blocks"]
    assert a["label_error"]["median_abs_deg"] <= 1.0, a["label_error"]
    oracle = _oracle_midline_deg()
    assert -4.5 <= oracle <= -1.0, oracle  # FABIAN's ITDs cross zero at -3.1 deg (test_audition_adaptation)
    assert abs(a["fits"][-1]["offset_deg"] - oracle) <= 1.0, (a["fits"], oracle)
    before, after = a["heard_before_first_fit"]["front"], a["heard_after_first_fit"]["front"]
    assert before["n"] >= 3 and after["n"] >= 3, a
    assert abs(after["bias_deg"]) < abs(before["bias_deg"]), (before, after)
    assert sum(d.audio_labels for d in res.diagnostics) == a["n_labelled"]
    assert sum(d.audio_refit for d in res.diagnostics) == len(a["fits"])
    assert all(not f["scale_fitted"] and f["itd_scale"] == 1.0 for f in a["fits"]), a["fits"]  # the midline alone
    spread = a["label_azimuth_deg"]
    assert -30.0 <= spread["p10"] <= spread["median"] <= spread["p90"] <= 30.0, spread  # the cameras' view


class _Frames:
    """A source that delivers its queued readings once each, in order."""

    def __init__(self, readings: list) -> None:
        self.readings = list(readings)

    def poll(self) -> list:
        out, self.readings = self.readings, []
        return out


class _Turn:
    """Egomotion that turns the map by ``d_theta`` (rad) on the given steps' samples."""

    def __init__(self, turning_steps: set[int]) -> None:
        self.turning_steps, self.k = turning_steps, 0

    def increment(self, samples, *, R_EH):  # noqa: ANN001 - the bvm.loop.Egomotion protocol
        self.k += 1
        return (math.radians(4.0), 0.0) if self.k - 1 in self.turning_steps else (0.0, 0.0)


@pytest.mark.parametrize("turn", [False, True])
def test_the_loop_labels_a_later_block_with_the_held_frame_unless_the_map_turned(turn):
    """A vision frame at step 0 ranges a blob at +11 deg; blocks heard from there arrive at steps 0 and
    1. The block of step 1 is labelled with the frame held from step 0, unless the map's content was
    shifted in between (by 4 deg: two cells; the frame's findings are in the indices before it)."""
    from bvm.loop import BinauralFrame, InertialSample, LikelihoodFrame, LoopConfig, PerceptionLoop
    from bvm.loop.timing import FakeClock
    from bvm.map import BVM

    spec = GridSpec(n_rho=4, d_theta_deg=2.0, d_phi_deg=4.0)
    found = _frame(11.0)
    lik = np.ones((2, *spec.shape), np.float32)
    lik[1] = np.where(found[None] == 2, np.where(np.arange(4)[:, None, None] == 2, 10.0, 0.5), 0.5)
    model = _synthetic_model()
    j = int(np.argmin(np.abs(model.azimuth - math.radians(11.0))))
    cues = _cues(float(model.itd_mean_s[0, j]), model.ild_mean_db[0, j, 0])
    adapter = CrossModalAdapter(model, spec)
    imu = [InertialSample(t=0.05 * i, gyro=np.zeros(3), accel=np.array([0.0, 9.81, 0.0])) for i in range(4)]
    loop = PerceptionLoop(spec, config=LoopConfig(rate_hz=10.0, gaze="fixed"), map=BVM(spec),
                          vision=_Frames([LikelihoodFrame(t=0.0, likelihood=lik)]),
                          audition=_Frames([BinauralFrame(t=0.0, cues=cues), BinauralFrame(t=0.1, cues=cues)]),
                          inertial=_Frames(imu), egomotion=_Turn({1} if turn else set()), clock=FakeClock(),
                          audition_adapter=adapter)
    loop.run(2)
    assert len(adapter.blocks) == 2 and round(math.degrees(adapter.blocks[0].label_azimuth_rad)) == 11
    second = adapter.blocks[1]
    assert math.isnan(second.label_azimuth_rad) if turn else second.kept
    assert [d.audio_labels for d in loop.diagnostics] == [1, 0 if turn else 1]
