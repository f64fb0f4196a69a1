"""The paper's qualitative claims (Figs. 11-12) on the single-speaker scenario, closed loop.

Three 30 s runs (audio-only, vision-only, fused; the paper's Fig. 12 window) of the simulated
head on a coarser grid and smaller images than the demo's, so that the suite stays fast; the
demo (``bvm demo``) repeats them on the paper grid. What must hold (paper section IV-B):

- binaural sensing fixates the speaker within about 2 s (the paper: a gaze shift at ~1.6 s);
- vision alone takes much longer (the paper: ~15 s more);
- fusion beats each single modality on information gain and exploration span (Fig. 12);
- the noise burst at ~10 s leaves a false positive that audition never removes (Fig. 11b), and
  that vision clears once the camera sees the direction empty. This one is checked with the head
  held still (open loop), so that it does not depend on where the gaze happens to be during the
  burst: a horizontal-only binaural calibration hears nothing it can place from far above the
  head's horizon (``AuditionConfig.elevation_margin_deg``). In the closed loop the audio-only
  head must also hear it: with audition alone it turns to sounds and otherwise holds
  (``LoopConfig.entropy_gaze``), so the burst does not fall in a gaze shift.
"""

from dataclasses import replace

import numpy as np
import pytest

from bvm.audition import BinauralFrontEnd
from bvm.experiment import ExperimentConfig, resolve_scenario, run_experiment
from bvm.experiment.models import SIM_AUDIO_BLOCK_S, binaural_model, front_end_config, vision_config
from bvm.grid import GridSpec
from bvm.map import BVM
from bvm.sim.simulator import Simulator
from bvm.vision import VisionSensorModel

GRID = GridSpec(n_rho=10, rho_min=1.0, rho_max=2.5, d_theta_deg=3.0, d_phi_deg=4.0)
DURATION_S = 30.0
MAP_PERIOD_S = 0.1
BEFORE_BURST_S, AFTER_BURST_S = 9.5, 11.0


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("claims")
    results = {}
    for modality in ("audio", "vision", "fused"):
        cfg = ExperimentConfig(modality=modality, duration_s=DURATION_S, grid=GRID, image_width_px=160,
                               image_height_px=120)
        results[modality] = run_experiment(cfg, out / modality, figures=False)
    return results


def test_audition_fixates_the_speaker_within_about_two_seconds(runs):
    t_audio = runs["audio"].metrics["time_to_first_fixation_s"]["speech"]
    assert t_audio is not None and t_audio <= 2.5


def test_vision_alone_takes_much_longer(runs):
    t_audio = runs["audio"].metrics["time_to_first_fixation_s"]["speech"]
    t_vision = runs["vision"].metrics["time_to_first_fixation_s"]["speech"]
    assert t_vision is None or t_vision >= t_audio + 3.0


def test_fusion_beats_each_modality_on_information_gain_and_span(runs):
    gain = {k: r.metrics["information_gain_mean_nats"] for k, r in runs.items()}
    span = {k: r.metrics["exploration_span_final"] for k, r in runs.items()}
    assert gain["fused"] > max(gain["audio"], gain["vision"]), gain
    assert span["fused"] > max(span["audio"], span["vision"]), span


def test_noise_burst_leaves_a_false_positive_that_audition_keeps_and_vision_clears():
    """Open loop, head still at pan = tilt = 0: the real ear signals through the real front end and
    binaural model into the map for 30 s, then stereo columns that see the burst's direction empty."""
    scenario = resolve_scenario("single_speaker")
    # The paper's timing (the talk starts at 0.3 s, sentences in file order), not a seed's draw: a
    # draw that has the talker at full voice through the burst's 0.8 s hides it (one source per
    # block); the closed-loop sweeps report how often that happens.
    speech = next(s for s in scenario.sources if s.name == "speech")
    fixed = replace(speech, start_jitter_s=0.0, shuffle=False)
    scenario = replace(scenario, sources=tuple(fixed if s is speech else s for s in scenario.sources))
    sim = Simulator(scenario, seed=0)
    model = binaural_model(sim.config.ears)
    front_end = BinauralFrontEnd(front_end_config(model))
    m = BVM(GRID)
    az, el, _ = scenario.source_direction_deg("burst")
    j = int(np.argmin(np.abs(np.degrees(GRID.theta_centers) - az)))
    k = int(np.argmin(np.abs(np.degrees(GRID.phi_centers) - el)))
    window = (slice(None), slice(j - 3, j + 4), slice(k - 3, k + 4))
    level = {}
    steps_per_block = int(round(SIM_AUDIO_BLOCK_S / MAP_PERIOD_S))
    for step in range(1, int(round(DURATION_S / MAP_PERIOD_S)) + 1):
        sim.advance(MAP_PERIOD_S)
        if step % steps_per_block == 0:
            cues = front_end.process(sim.ear_block(SIM_AUDIO_BLOCK_S), sim.fs_hz)
            m.step(model.likelihood(cues, GRID, R_EH=sim.R_EH))
        else:
            m.predict()
        for name, t in (("before", BEFORE_BURST_S), ("after", AFTER_BURST_S)):
            if abs(sim.t - t) < 1e-6:
                level[name] = float(m.occupancy[window].max())
    level["end"] = float(m.occupancy[window].max())
    # Near the prior before the burst; marked occupied by it; still marked 19 s later, with the
    # speaker talking all along ("no sound does not mean no object").
    assert level["before"] < 0.6, level
    assert level["after"] > 0.9, level
    assert level["end"] > 0.8, level
    # Vision sees the direction empty (the wall is beyond the map's reach): cleared.
    vis = VisionSensorModel.from_config(GRID, sim.stereo_camera, vision_config(GRID, sim.stereo_camera))
    rho = np.full((GRID.n_theta, GRID.n_phi), np.nan, np.float32)
    lam = np.zeros_like(rho)
    rho[window[1:]], lam[window[1:]] = 3.1, 1.0
    for _ in range(5):
        m.step(vis.likelihood_from_columns(rho, lam))
    assert float(m.occupancy[window].max()) < 0.2


def test_the_audio_only_head_hears_the_burst_and_keeps_it(tmp_path):
    # Before: the audio-only head explored by entropy and was in a gaze shift for 84 % of its
    # blocks (dropped by saccadic suppression); in 6 of 10 seeds, seed 1 among them, the whole
    # 0.8 s burst fell in a shift and never reached the map (its direction stayed at 0.50).
    # On the paper grid, as those runs: where the head is at 9.8 s depends on every earlier step.
    cfg = ExperimentConfig(modality="audio", duration_s=12.0, seed=1)
    res = run_experiment(cfg, tmp_path / "audio", figures=False)
    assert res.metrics["auditory_scores"]["marked_source_max"] > 0.8
    assert {d.gaze_source for d in res.diagnostics} <= {"audition", "none"}
    heard = np.mean([dict(d.n_readings)["audition"] > 0 for d in res.diagnostics if d.t > 1.0])
    assert heard > 0.4
