"""The perception loop: no hidden state, constant rate, late/missing sensors, modalities, Ctrl-C."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bvm import filter as bof
from bvm.exploration import ExplorationConfig, ExplorationSpan, choose_gaze, information_gain
from bvm.grid import GridSpec
from bvm.loop import (
    AttentionMemory,
    BinauralFrame,
    FakeClock,
    HeadPose,
    LikelihoodFrame,
    LoopConfig,
    MeasurementBuffer,
    PerceptionLoop,
    STAGES,
    ReplaySource,
    StereoFrame,
    arbitrate,
    auditory_interest,
)
from loop_fakes import AzimuthAuditionModel, InstantHead, PointVisionModel, point_at

from bvm.map import BVM

SPEC = GridSpec(n_rho=4, d_theta_deg=10.0, d_phi_deg=10.0)
EXPL = ExplorationConfig(tilt_range_deg=(-50.0, 50.0))
RATE_HZ = 10.0


def _vision_schedule(rng: np.random.Generator, t_end: float) -> list[tuple[float, StereoFrame]]:
    """25 fps frames with 20-60 ms latency; every third frame carries its own R_EH."""
    out = []
    for n, t in enumerate(np.arange(0.013, t_end, 0.04)):
        R = np.eye(3) if n % 3 == 0 else None
        p = point_at(float(rng.uniform(-30, 30)), float(rng.uniform(-20, 20)), float(rng.uniform(1.1, 2.4)))
        fr = StereoFrame(t=float(t), disparity=p, confidence=np.float64(rng.uniform(0.3, 1.0)), R_EH=R)
        out.append((float(t + rng.uniform(0.02, 0.06)), fr))
    return out


def _audio_schedule(rng: np.random.Generator, t_end: float) -> list[tuple[float, BinauralFrame]]:
    out = []
    for t in np.arange(0.05, t_end, 0.1) + rng.uniform(0, 0.03, size=len(np.arange(0.05, t_end, 0.1))):
        fr = BinauralFrame(t=float(t), cues=math.radians(-41.0 + rng.uniform(-3, 3)))
        out.append((float(t + rng.uniform(0.0, 0.12)), fr))
    return out


def _make_loop(config, vision_sched, audio_sched, *, busy_s=0.0):
    clock = FakeClock()
    head = InstantHead(clock, busy_s=busy_s)
    loop = PerceptionLoop(
        SPEC,
        config=config,
        map=BVM(SPEC),
        vision=ReplaySource(vision_sched, clock=clock) if vision_sched is not None else None,
        audition=ReplaySource(audio_sched, clock=clock) if audio_sched is not None else None,
        vision_model=PointVisionModel(SPEC),
        audition_model=AzimuthAuditionModel(),
        head=head,
        clock=clock,
        exploration=EXPL,
    )
    return loop, head, clock


def _due(schedule, used: set, t_k: float, max_age_s: float):
    """Readings first available at step time t_k: arrived and stamped by t_k, not used before."""
    due = [(i, r) for i, (arr, r) in enumerate(schedule) if i not in used and arr <= t_k and r.t <= t_k]
    used.update(i for i, _ in due)
    due.sort(key=lambda ir: (ir[1].t, ir[0]))
    return [r for _, r in due if r.t > t_k - max_age_s]


def test_loop_reproduces_manual_pipeline() -> None:
    """Every step equals calling the core, the models and the policy by hand."""
    rng = np.random.default_rng(5)
    n_steps = 14
    vis, aud = _vision_schedule(rng, 1.5), _audio_schedule(rng, 1.5)
    cfg = LoopConfig(rate_hz=RATE_HZ, egomotion=False, inhibition_s=0.45)
    loop, head, _ = _make_loop(cfg, vis, aud)
    states = []
    result = loop.run(n_steps, progress=lambda d: states.append(loop.map.state.copy()))
    assert not result.interrupted and len(result.diagnostics) == n_steps

    bvm = BVM(SPEC)
    span = ExplorationSpan(SPEC, config=EXPL)
    memory = AttentionMemory()
    pose = HeadPose(0.0, 0.0)
    vmodel, amodel = PointVisionModel(SPEC), AzimuthAuditionModel()
    used_v: set = set()
    used_a: set = set()
    sources = set()
    for k in range(n_steps):
        t_k = k / RATE_HZ
        fv = _due(vis, used_v, t_k, cfg.max_age_s)
        fa = _due(aud, used_a, t_k, cfg.max_age_s)
        old = bvm.state.copy()
        liks = [vmodel.likelihood(f.disparity, f.confidence, R_EH=pose.R_EH if f.R_EH is None else f.R_EH) for f in fv]
        liks += [amodel.likelihood(f.cues, SPEC, R_EH=pose.R_EH) for f in fa]
        interest = None
        if fa:
            interest = auditory_interest(amodel.source_posterior(fa[-1].cues, SPEC, R_EH=pose.R_EH), t=fa[-1].t)
        bvm.predict()
        if liks:
            bvm.update(*liks)
        sp = span.observe(*liks)
        gain = information_gain(bvm.state, old)
        grad = bof.entropy_gradient(bof.entropy(bvm.state), SPEC)
        target = choose_gaze(grad, SPEC, heading=(pose.pan, pose.tilt), config=EXPL)
        decision, memory = arbitrate(target, interest, t=t_k, memory=memory, config=cfg, exploration=EXPL)
        d = result.diagnostics[k]
        # The loop's fused BVM.step equals predict() + update() up to float32 rounding.
        np.testing.assert_allclose(states[k], bvm.state, rtol=2e-5, atol=1e-7, err_msg=f"step {k}")
        assert d.t == pytest.approx(t_k) and d.started == pytest.approx(t_k)
        # The gain the loop reports is the metric applied to its own states (no hidden state;
        # the loop's comes from the filter's pass, hence float32 rounding) ...
        loop_old = states[k - 1] if k else old
        assert d.information_gain == pytest.approx(information_gain(states[k], loop_old), rel=1e-5)
        # ... and matches the by-hand pipeline's, up to float32 rounding deciding which cells
        # count as changed (fused step vs. predict + update).
        assert d.information_gain == pytest.approx(gain, rel=1e-2)
        assert d.span == pytest.approx(sp, rel=1e-12)
        assert d.gaze == (decision.pan, decision.tilt) and d.gaze_source == decision.source
        assert d.heading == (pose.pan, pose.tilt)
        assert d.target_index == target.index
        assert dict(d.n_readings)["vision"] == len(fv) and dict(d.n_readings)["audition"] == len(fa)
        assert set(d.sensors) == {n for n, f in (("vision", fv), ("audition", fa)) if f}
        assert head.commands[k] == (decision.pan, decision.tilt)
        pose = HeadPose(decision.pan, decision.tilt)
        sources.add(decision.source)
    # The run exercised both gaze rules and both vision R_EH paths.
    assert sources == {"entropy", "audition"}
    assert result.diagnostics[-1].span > 0.0


def test_constant_period_whatever_arrivals() -> None:
    rng = np.random.default_rng(8)
    vis, aud = _vision_schedule(rng, 2.0), _audio_schedule(rng, 2.0)
    loop, _, clock = _make_loop(LoopConfig(rate_hz=RATE_HZ, egomotion=False), vis, aud, busy_s=0.037)
    clock.advance(3.25)  # the loop's time base starts wherever the clock is
    res = loop.run(duration_s=1.5)
    ts = np.array([d.t for d in res.diagnostics])
    assert len(ts) == 15
    np.testing.assert_allclose(np.diff(ts), 1.0 / RATE_HZ, atol=1e-9)
    np.testing.assert_allclose([d.started for d in res.diagnostics], ts, atol=1e-9)


def test_overrunning_steps_keep_the_time_grid() -> None:
    # Every step takes 1.5 periods: steps start late, but each still covers readings up to its own t_k.
    frame = StereoFrame(t=0.12, disparity=point_at(0.0, 0.0, 1.5), confidence=np.float64(1.0))
    loop, _, _ = _make_loop(LoopConfig(rate_hz=RATE_HZ, egomotion=False), [(0.13, frame)], None, busy_s=0.15)
    res = loop.run(4)
    np.testing.assert_allclose([d.t for d in res.diagnostics], [0.0, 0.1, 0.2, 0.3], atol=1e-12)
    np.testing.assert_allclose([d.started for d in res.diagnostics], [0.0, 0.15, 0.30, 0.45], atol=1e-12)
    # The frame stamped 0.12 (arrived 0.13 < step 1's start 0.15) waits for step 2 (t = 0.2).
    assert [d.sensors for d in res.diagnostics] == [(), (), ("vision",), ()]


def test_late_and_missing_modalities_are_skipped() -> None:
    p = point_at(10.0, 0.0, 1.6)
    vis = [
        (0.03, StereoFrame(t=0.01, disparity=p, confidence=np.float64(1.0))),
        (0.56, StereoFrame(t=0.31, disparity=p, confidence=np.float64(1.0))),   # late, within max_age
        (0.90, StereoFrame(t=0.20, disparity=p, confidence=np.float64(1.0))),   # too late: stale
    ]
    cfg = LoopConfig(rate_hz=RATE_HZ, egomotion=False, max_age_s=0.5)
    loop, _, _ = _make_loop(cfg, vis, [])  # the audio source exists but never delivers
    res = loop.run(10)
    used = [k for k, d in enumerate(res.diagnostics) if d.sensors]
    assert used == [1, 6]
    assert all("audition" not in d.sensors for d in res.diagnostics)
    assert dict(res.diagnostics[9].n_stale)["vision"] == 1
    # Steps without any reading still predict (the map keeps its constant rate).
    assert res.diagnostics[3].information_gain >= 0.0


def test_modalities_can_be_switched_off() -> None:
    rng = np.random.default_rng(2)
    vis, aud = _vision_schedule(rng, 1.0), _audio_schedule(rng, 1.0)
    audio_only, _, _ = _make_loop(LoopConfig(rate_hz=RATE_HZ, egomotion=False, modalities=("audition",)), vis, aud)
    no_vision, _, _ = _make_loop(LoopConfig(rate_hz=RATE_HZ, egomotion=False), None, aud)
    r1 = audio_only.run(8)
    no_vision.run(8)
    np.testing.assert_array_equal(audio_only.map.state, no_vision.map.state)
    assert all("vision" not in d.sensors for d in r1.diagnostics)
    assert any("audition" in d.sensors for d in r1.diagnostics)
    vision_only, _, _ = _make_loop(LoopConfig(rate_hz=RATE_HZ, egomotion=False, modalities=("vision",)), vis, aud)
    r3 = vision_only.run(8)
    assert all(d.gaze_source == "entropy" for d in r3.diagnostics)  # no auditory attention without audition
    assert any("vision" in d.sensors for d in r3.diagnostics)
    fused, _, _ = _make_loop(LoopConfig(rate_hz=RATE_HZ, egomotion=False), vis, aud)
    r4 = fused.run(8)
    assert r4.diagnostics[-1].span >= max(r1.diagnostics[-1].span, r3.diagnostics[-1].span)


def test_fuse_latest_uses_one_reading_per_modality() -> None:
    vis = [(0.01, LikelihoodFrame(t=0.0, likelihood=np.ones((2, *SPEC.shape), np.float32))) for _ in range(3)]
    loop, _, _ = _make_loop(LoopConfig(rate_hz=RATE_HZ, egomotion=False, fuse="latest"), vis, None)
    d = loop.run(2).diagnostics
    assert dict(d[1].n_readings)["vision"] == 3 and d[1].sensors == ("vision",)


def test_fixed_gaze_commands_nothing() -> None:
    rng = np.random.default_rng(4)
    loop, head, _ = _make_loop(LoopConfig(rate_hz=RATE_HZ, egomotion=False, gaze="fixed"),
                               _vision_schedule(rng, 0.5), None)
    res = loop.run(5)
    assert head.commands == [] and {d.gaze_source for d in res.diagnostics} == {"none"}


def test_ctrl_c_keeps_map_and_diagnostics() -> None:
    rng = np.random.default_rng(9)
    vis, aud = _vision_schedule(rng, 2.0), _audio_schedule(rng, 2.0)
    loop, _, _ = _make_loop(LoopConfig(rate_hz=RATE_HZ, egomotion=False), vis, aud)
    snapshots = []

    def progress(d):
        snapshots.append(loop.map.state.copy())
        if d.step == 4:
            raise KeyboardInterrupt

    res = loop.run(20, progress=progress)
    assert res.interrupted and len(res.diagnostics) == 5 and len(loop.diagnostics) == 5
    np.testing.assert_array_equal(loop.map.state, snapshots[-1])
    # The loop can carry on afterwards, on the same time grid.
    more = loop.run(2)
    assert [d.step for d in more.diagnostics] == [5, 6]
    assert more.diagnostics[0].t == pytest.approx(0.5)


def test_step_diagnostics_serialise() -> None:
    loop, _, _ = _make_loop(LoopConfig(rate_hz=RATE_HZ, egomotion=False), None, None)
    d = loop.step().to_dict()
    assert set(d["timings"]) == set(STAGES)
    assert d["n_readings"] == {"vision": 0, "audition": 0, "inertial": 0}
    assert loop.config_dict()["loop"]["rate_hz"] == RATE_HZ


# ------------------------------------------------------------------ building blocks
def test_measurement_buffer_orders_and_drops() -> None:
    buf = MeasurementBuffer(max_age_s=0.3)
    buf.push([LikelihoodFrame(t=t, likelihood=None) for t in (0.5, 0.1, 0.35, 0.9)])
    fresh, stale = buf.take(0.5)
    assert [r.t for r in fresh] == [0.35, 0.5] and stale == 1
    assert [r.t for r in buf.pending] == [0.9]
    with pytest.raises(ValueError, match="max_age_s"):
        MeasurementBuffer(max_age_s=0.0)


def test_loop_config_validation() -> None:
    assert LoopConfig(modalities=("audition", "vision", "vision")).modalities == ("vision", "audition")
    for bad in ({"rate_hz": 0.0}, {"modalities": ("smell",)}, {"fuse": "mean"}, {"gaze": "random"},
                {"max_age_s": -1.0}, {"audio_gaze_threshold": 2.0}, {"entropy_gaze": "sometimes"}):
        with pytest.raises(ValueError):
            LoopConfig(**bad)
    with pytest.raises(ValueError, match="unknown"):
        LoopConfig.from_dict({"rate": 3})


def test_loop_rejects_bad_wiring() -> None:
    other = GridSpec(n_rho=3, d_theta_deg=10.0, d_phi_deg=10.0)
    with pytest.raises(ValueError, match="spec"):
        PerceptionLoop(SPEC, map=BVM(other))
    clock = FakeClock()
    with pytest.raises(ValueError, match="egomotion"):
        PerceptionLoop(SPEC, map=BVM(SPEC), inertial=ReplaySource([], clock=clock), clock=clock)
    with pytest.raises(TypeError, match="Head protocol"):
        PerceptionLoop(SPEC, map=BVM(SPEC), head=clock, clock=clock)
    with pytest.raises(TypeError, match="OccupancyMap"):
        PerceptionLoop(SPEC, map=np.zeros(3))
    loop = PerceptionLoop(SPEC, map=BVM(SPEC), clock=clock)
    with pytest.raises(ValueError, match="exactly one"):
        loop.run(3, duration_s=1.0)
    with pytest.raises(ValueError, match="n_steps"):
        loop.run(-1)
    frame = StereoFrame(t=0.0, disparity=point_at(0, 0, 1.5), confidence=np.float64(1.0))
    loop = PerceptionLoop(SPEC, map=BVM(SPEC), vision=ReplaySource([(0.0, frame)], clock=clock), clock=clock)
    with pytest.raises(ValueError, match="vision_model"):
        loop.step()


def test_arbitration_rules() -> None:
    from bvm.exploration import GazeTarget
    from bvm.loop import AuditoryInterest

    ent = GazeTarget(pan=0.2, tilt=0.1, theta=0.2, phi=0.1, index=(0, 1, 2), magnitude=1.0, effort_s=0.1,
                     n_candidates=1)
    cfg = LoopConfig(audio_gaze_threshold=0.6, inhibition_deg=10.0, inhibition_s=2.0)
    expl = ExplorationConfig(pan_range_deg=(-90.0, 90.0), tilt_range_deg=(-30.0, 30.0))
    weak = AuditoryInterest(theta=-0.7, phi=0.0, probability=0.5, t=0.0)
    d, _ = arbitrate(ent, weak, t=0.0, memory=AttentionMemory(), config=cfg, exploration=expl)
    assert d.source == "entropy" and (d.pan, d.tilt) == (0.2, 0.1)
    behind = AuditoryInterest(theta=math.radians(150.0), phi=0.0, probability=0.9, t=0.0)
    d, _ = arbitrate(ent, behind, t=0.0, memory=AttentionMemory(), config=cfg, exploration=expl)
    assert d.source == "entropy"  # unreachable with limits="exclude"
    clip = ExplorationConfig(pan_range_deg=(-90.0, 90.0), tilt_range_deg=(-30.0, 30.0), limits="clip")
    d, _ = arbitrate(ent, behind, t=0.0, memory=AttentionMemory(), config=cfg, exploration=clip)
    assert d.source == "audition" and d.pan == pytest.approx(math.radians(90.0))
    snd = AuditoryInterest(theta=-0.7, phi=0.0, probability=0.9, t=0.0)
    d, mem = arbitrate(ent, snd, t=0.0, memory=AttentionMemory(), config=cfg, exploration=expl)
    assert d.source == "audition"
    near = AuditoryInterest(theta=-0.7 + math.radians(8.0), phi=0.0, probability=0.9, t=1.0)
    far = AuditoryInterest(theta=-0.7 + math.radians(12.0), phi=0.0, probability=0.9, t=1.0)
    assert arbitrate(ent, near, t=1.0, memory=mem, config=cfg, exploration=expl)[0].source == "entropy"
    assert arbitrate(ent, far, t=1.0, memory=mem, config=cfg, exploration=expl)[0].source == "audition"
    # The inhibition expires after inhibition_s.
    assert arbitrate(ent, near, t=2.5, memory=mem, config=cfg, exploration=expl)[0].source == "audition"
    d, _ = arbitrate(None, snd, t=0.0, memory=mem, config=LoopConfig(gaze="fixed"), exploration=expl)
    assert d.source == "none" and math.isnan(d.pan)
    assert arbitrate(ent, snd, t=0.0, memory=AttentionMemory(), config=LoopConfig(gaze="entropy"),
                     exploration=expl)[0].source == "entropy"


def test_audition_alone_turns_to_sounds_and_otherwise_holds() -> None:
    # Before: with audition alone the entropy policy kept the head moving (85 % of the 0.2 s
    # blocks of a simulated 30 s run fell in a gaze shift and were dropped), for no new view.
    from bvm.exploration import GazeTarget
    from bvm.loop import AuditoryInterest

    ent = GazeTarget(pan=0.2, tilt=0.1, theta=0.2, phi=0.1, index=(0, 1, 2), magnitude=1.0, effort_s=0.1,
                     n_candidates=1)
    snd = AuditoryInterest(theta=-0.7, phi=0.0, probability=0.9, t=0.0)
    audio = LoopConfig(modalities=("audition",))
    assert not audio.entropy_policy_on and LoopConfig(modalities=("vision",)).entropy_policy_on
    for gaze in ("explore", "entropy"):
        d, mem = arbitrate(None, None, t=0.0, memory=AttentionMemory(), config=LoopConfig(modalities=("audition",),
                           gaze=gaze), exploration=EXPL)
        assert d.source == "none" and math.isnan(d.pan) and mem == AttentionMemory()
    d, mem = arbitrate(None, snd, t=0.0, memory=AttentionMemory(), config=audio, exploration=EXPL)
    assert (d.source, d.pan) == ("audition", -0.7)
    assert arbitrate(None, snd, t=0.1, memory=mem, config=audio, exploration=EXPL)[0].source == "none"  # inhibited
    always = LoopConfig(modalities=("audition",), entropy_gaze="always")
    assert always.entropy_policy_on
    assert arbitrate(ent, None, t=0.0, memory=AttentionMemory(), config=always, exploration=EXPL)[0].source == "entropy"
    with pytest.raises(ValueError, match="entropy_gaze"):
        LoopConfig(entropy_gaze="never")


@pytest.mark.parametrize("entropy_gaze", ["with_vision", "always"])
def test_an_audio_only_loop_commands_the_head_only_toward_sounds(entropy_gaze: str) -> None:
    rng = np.random.default_rng(11)
    cfg = LoopConfig(rate_hz=RATE_HZ, egomotion=False, modalities=("audition",), entropy_gaze=entropy_gaze)
    # the talker stays at -41 deg in the map: each block carries the pose it was heard in
    talker = [(arr, BinauralFrame(t=fr.t, cues=fr.cues, R_EH=np.eye(3))) for arr, fr in _audio_schedule(rng, 3.0)]
    loop, head, _ = _make_loop(cfg, None, talker)
    sources = [d.gaze_source for d in loop.run(30).diagnostics]
    if entropy_gaze == "with_vision":
        # one shift to the talker (then inhibited for inhibition_s = 5 s), no entropy shift
        assert sources.count("audition") == 1 and set(sources) == {"audition", "none"}
        assert len(head.commands) == 1 and head.commands[0][0] == pytest.approx(math.radians(-41.0), abs=0.1)
    else:
        assert "entropy" in sources and len(head.commands) > 1


def test_fixation_holds_the_gaze_after_a_shift_but_sound_interrupts():
    from bvm.exploration import GazeTarget
    from bvm.loop.interfaces import AuditoryInterest

    cfg = LoopConfig(min_fixation_s=0.3)
    expl = ExplorationConfig()
    a = GazeTarget(pan=0.5, tilt=0.0, theta=0.5, phi=0.0, index=(0, 0, 0), magnitude=1.0, effort_s=0.2, n_candidates=1)
    b = GazeTarget(pan=-0.5, tilt=0.1, theta=-0.5, phi=0.1, index=(0, 1, 0), magnitude=1.0, effort_s=0.4, n_candidates=1)
    d, mem = arbitrate(a, None, t=0.0, memory=AttentionMemory(), config=cfg, exploration=expl)
    assert d.source == "entropy" and mem.hold == pytest.approx((0.5, 0.5, 0.0))
    # Until travel (0.2 s) + dwell (0.3 s) have passed, the entropy rule repeats the command.
    d, mem = arbitrate(b, None, t=0.4, memory=mem, config=cfg, exploration=expl)
    assert (d.source, d.pan, d.tilt) == ("hold", 0.5, 0.0)
    d, mem = arbitrate(b, None, t=0.5, memory=mem, config=cfg, exploration=expl)
    assert (d.source, d.pan) == ("entropy", -0.5)
    # A sound interrupts a fixation; its own fixation includes the travel from the heading.
    snd = AuditoryInterest(theta=1.2, phi=0.0, probability=0.9, t=0.6)
    d, mem = arbitrate(b, snd, t=0.6, memory=mem, config=cfg, exploration=expl, heading=(0.0, 0.0))
    assert d.source == "audition"
    assert mem.hold[0] == pytest.approx(0.6 + math.degrees(1.2) / expl.pan_speed_deg_s + 0.3)
    # Without a dwell nothing is held.
    d, mem = arbitrate(a, None, t=0.0, memory=AttentionMemory(), config=LoopConfig(), exploration=expl)
    assert mem.hold is None
    with pytest.raises(ValueError, match="min_fixation_s"):
        LoopConfig(min_fixation_s=-1.0)


def test_arbitration_verifies_what_was_only_heard_after_sounds_and_fixations() -> None:
    """An only-heard direction takes the gaze before the entropy target, after a sound above the
    threshold and after a fixation; it is skipped when unreachable under ``limits="exclude"``."""
    from bvm.exploration import GazeTarget
    from bvm.loop import AuditoryInterest

    ent = GazeTarget(pan=0.2, tilt=0.1, theta=0.2, phi=0.1, index=(0, 1, 2), magnitude=1.0, effort_s=0.1,
                     n_candidates=1)
    cfg = LoopConfig(verify_heard="unseen", min_fixation_s=0.3)
    expl = ExplorationConfig(pan_range_deg=(-180.0, 180.0), tilt_range_deg=(-30.0, 30.0))
    unseen = AuditoryInterest(theta=2.4, phi=0.2, probability=0.95, t=0.0)
    d, mem = arbitrate(ent, None, t=0.0, memory=AttentionMemory(), config=cfg, exploration=expl, unseen=unseen,
                       heading=(0.0, 0.0))
    assert d.source == "verify" and (d.pan, d.tilt) == (2.4, 0.2)  # held for the travel, then 0.3 s
    assert mem.hold is not None and mem.hold[0] > 0.3 and mem.visited() == ((2.4, 0.2),)
    assert arbitrate(ent, None, t=0.1, memory=mem, config=cfg, exploration=expl, unseen=unseen)[0].source == "hold"
    snd = AuditoryInterest(theta=-0.7, phi=0.0, probability=0.9, t=0.0)
    d, _ = arbitrate(ent, snd, t=0.0, memory=AttentionMemory(), config=cfg, exploration=expl, unseen=unseen)
    assert d.source == "audition"
    high = AuditoryInterest(theta=2.4, phi=math.radians(45.0), probability=0.95, t=0.0)
    d, _ = arbitrate(ent, None, t=0.0, memory=AttentionMemory(), config=cfg, exploration=expl, unseen=high)
    assert d.source == "entropy"
    with pytest.raises(ValueError, match="verify_heard"):
        LoopConfig(verify_heard="always")
    with pytest.raises(ValueError, match="verify_min_log_ratio"):
        LoopConfig(verify_min_log_ratio=0.0)
