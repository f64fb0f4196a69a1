"""``replay_bag``: drive the perception loop from a recorded bag (open loop) and write a results folder.

The loop is the live one (:class:`bvm.loop.PerceptionLoop`) over the replay sources of
:mod:`bvm.bags.sources`; the models are built as for a live run. A bag that bvm recorded carries its
run's ``config.json`` (``/bvm/run_config``): the replay then uses the same grid, filter, loop,
exploration, matcher, vision, audition and vestibular settings, so it reproduces the live map and
the live gaze decisions. Any other bag gets the defaults with the topics file's head limits,
camera (from ``CameraInfo``), audio model and mounting rotations. ``ReplayConfig`` overrides the
modality, duration, rate and egomotion either way. The output folder::

    out_dir/
      config.json      the configs used, the topics file, the bag
      diagnostics.csv  one row per loop step (as ``bvm run`` writes it)
      gaze.csv         per step: the loop's gaze decision, the recorded command at that step (if the bag
                       has them), the recorded head now and ``gaze_lookahead_s`` later
      metrics.json     steps, speed (real-time factor), gaze agreement with the recorded head
      map.h5           the final map (``BVM.load``; ``bvm export`` makes PLY / PCD / OctoMap of it)
      snapshots.npz, fig11_replay.png, fig12_replay.png, panorama_replay.png
      (map bag)        with ``map_bag``: the map as ``sensor_msgs/PointCloud2`` + the gaze decisions

On Ctrl-C (SIGINT) or SIGTERM the loop stops after its step; everything computed so far is written
(``"interrupted_by"`` says which signal), every file atomically, as ``bvm run`` does
(:mod:`bvm.experiment.interrupts`, :mod:`bvm.persistence`).
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import time
from collections.abc import Callable
import bisect
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from bvm.bags import messages as m
from bvm.bags.reader import BagStreams, read_bag
from bvm.bags.sources import (
    JOINT_SNAP_S,
    RecordedJoints,
    ReplayAudioSource,
    ReplayClock,
    ReplayHead,
    ReplayInertialSource,
    ReplayVisionSource,
)
from bvm.bags.topics import TopicsConfig
from bvm.experiment.adapters import FrontEndTimes
from bvm.experiment.config import MODALITY_SETS, ExperimentConfig
from bvm.experiment.metrics import OCCUPIED_THRESHOLD
from bvm.experiment.interrupts import SignalGuard
from bvm.experiment.runner import _write_diagnostics, prepare_output_dir
from bvm.exploration import ExplorationConfig
from bvm.filter import FilterConfig
from bvm.grid import GridSpec
from bvm.loop.crossmodal import CrossModalAdapter, CrossModalConfig
from bvm.loop import LoopConfig, PerceptionLoop, StepDiagnostics, VestibularEgomotion
from bvm.map import BVM
from bvm.persistence import atomic_file, write_text_atomic

__all__ = ["ReplayConfig", "ReplayResult", "replay_bag", "GAZE_MATCH_RAD", "REPLAY_RESULTS"]

#: The files a replay writes (glob patterns); ``overwrite`` removes these, nothing else.
REPLAY_RESULTS = ("config.json", "diagnostics.csv", "gaze.csv", "metrics.json", "map.h5", "snapshots.npz",
                  "fig11_replay.png", "fig12_replay.png", "panorama_replay.png")

#: A replayed gaze command equals a recorded one when both angles agree within this (radians).
GAZE_MATCH_RAD = 1e-6


@dataclass(frozen=True)
class ReplayConfig:
    """Options of one replay (None: the recording's setting, or the default for other bags).

    Parameters
    ----------
    modality : {"audio", "vision", "fused"} or None
        Which senses feed the map; None: the recording's, else every sense the topics file has.
    duration_s : float or None
        Seconds of the bag to replay from its origin; None: all of it (a bvm recording: its run).
    rate_hz : float or None
        Map update rate; None: the recording's (default 10 Hz).
    egomotion : bool or None
        Run the vestibular filter / map rotation (needs ``[imu]``); None: the recording's, else on
        when the topics file has an IMU.
    gaze_lookahead_s : float
        The gaze decision is compared with where the recorded head is this much later.
    snapshot_times_s : tuple of float
        Times of the map snapshots (Fig. 11 panels).
    map_bag_rate_hz : float
        PointCloud2 messages per second in the map bag.
    crossmodal : CrossModalConfig or None
        Vision labels the blocks of the talker it ranges and the loop refits the binaural model to
        the robot's head (:mod:`bvm.loop.crossmodal`; needs vision and audition); None: the
        recording's setting (a bvm run recorded with it), else off.
    """

    modality: str | None = None
    duration_s: float | None = None
    rate_hz: float | None = None
    egomotion: bool | None = None
    gaze_lookahead_s: float = 1.0
    snapshot_times_s: tuple[float, ...] = ExperimentConfig().snapshot_times_s
    map_bag_rate_hz: float = 1.0
    crossmodal: CrossModalConfig | None = None

    def __post_init__(self) -> None:
        if self.modality is not None and self.modality not in MODALITY_SETS:
            raise ValueError(f"modality must be one of {tuple(MODALITY_SETS)} or None, got {self.modality!r}")
        for name in ("duration_s", "rate_hz"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0 or None, got {v!r}")
        for name in ("gaze_lookahead_s", "map_bag_rate_hz"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        object.__setattr__(self, "snapshot_times_s", tuple(float(t) for t in self.snapshot_times_s))
        if self.crossmodal is not None and not isinstance(self.crossmodal, CrossModalConfig):
            raise TypeError(f"crossmodal must be a CrossModalConfig or None, got {type(self.crossmodal).__name__}")

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["snapshot_times_s"] = list(self.snapshot_times_s)
        return d


@dataclass(frozen=True)
class ReplayResult:
    out_dir: Path
    metrics: dict[str, Any]
    diagnostics: tuple[StepDiagnostics, ...]
    commands: tuple[tuple[float, float, float], ...]
    interrupted_by: str | None = None

    @property
    def interrupted(self) -> bool:
        return self.interrupted_by is not None

    @property
    def exit_code(self) -> int:
        """0, or ``128 + signal`` (130 SIGINT, 143 SIGTERM) when interrupted."""
        return 0 if self.interrupted_by is None else 128 + int(signal.Signals[self.interrupted_by])


def _experiment(streams: BagStreams) -> ExperimentConfig | None:
    rc = streams.run_config
    return None if rc is None else ExperimentConfig.from_dict(rc["experiment"])


def _modalities(cfg: ReplayConfig, exp: ExperimentConfig | None, topics: TopicsConfig) -> tuple[str, ...]:
    if cfg.modality is not None:
        return MODALITY_SETS[cfg.modality]
    if exp is not None:
        return exp.modalities
    return tuple(name for name, section in (("vision", topics.stereo), ("audition", topics.audio)) if section)


def _build(streams: BagStreams, topics: TopicsConfig, cfg: ReplayConfig, modalities: tuple[str, ...],
           egomotion_on: bool, times: FrontEndTimes) -> tuple[PerceptionLoop, ReplayHead, dict[str, Any], int, Any]:
    from bvm.experiment.models import binaural_model, front_end_config, matcher_config, vision_config
    from bvm.vestibular import VestibularConfig, VestibularFilter
    from bvm.vision import MatcherConfig, StereoMatcher, VisionConfig, VisionSensorModel

    rc = streams.run_config or {}
    exp = _experiment(streams) or ExperimentConfig()
    spec: GridSpec = exp.grid
    filt = FilterConfig.from_dict(rc["filter"]) if "filter" in rc else exp.filter_config
    rate = cfg.rate_hz if cfg.rate_hz is not None else exp.rate_hz
    if "loop" in rc:
        loop_cfg = LoopConfig.from_dict(rc["loop"])
    else:
        loop_cfg = LoopConfig(min_fixation_s=exp.min_fixation_s)
    loop_cfg = replace(loop_cfg, rate_hz=rate, modalities=modalities, egomotion=egomotion_on)
    h = topics.head
    if "exploration" in rc:
        exploration = ExplorationConfig.from_dict(rc["exploration"])
    else:
        exploration = ExplorationConfig(pan_range_deg=h.pan_limits_deg, tilt_range_deg=h.tilt_limits_deg,
                                        pan_speed_deg_s=h.pan_max_speed_deg_s, tilt_speed_deg_s=h.tilt_max_speed_deg_s,
                                        fixation_exclusion_deg=exp.fixation_exclusion_deg)
    configs: dict[str, Any] = {"bag": str(streams.path), "replay": cfg.to_dict(), "topics": topics.to_dict(),
                               "grid": spec.to_dict(), "filter": filt.to_dict(), "loop": loop_cfg.to_dict(),
                               "exploration": exploration.to_dict(), "recorded_run": bool(rc)}
    clock = ReplayClock(0.0)
    joints = RecordedJoints(streams.joints)
    head = ReplayHead(joints, clock)
    vision_src = vis_model = None
    if "vision" in modalities:
        assert streams.stereo is not None and topics.stereo is not None
        cam = streams.stereo.camera
        matcher_cfg = MatcherConfig.from_dict(rc["matcher"]) if "matcher" in rc else matcher_config(spec, cam)
        vis_cfg = (VisionConfig.from_dict(rc["vision"]) if "vision" in rc else
                   vision_config(spec, cam, equations=exp.equations,
                                 reprojection_error_px=topics.stereo.reprojection_error_px))
        vis_model = VisionSensorModel.from_config(spec, cam, vis_cfg)
        vision_src = ReplayVisionSource(streams.stereo, StereoMatcher(config=matcher_cfg), joints, clock,
                                        rate_hz=exp.vision_rate_hz, R_head_camera=topics.R_head_camera, times=times)
        configs.update(matcher=matcher_cfg.to_dict(), vision=vis_cfg.to_dict(), camera=asdict(cam))
    audio_src = aud_model = None
    if "audition" in modalities:
        from bvm.audition import AuditionConfig, BinauralFrontEnd, BinauralSensorModel
        from bvm.sim.config import EarConfig

        assert streams.audio is not None and topics.audio is not None
        if topics.audio.model == "sim":
            ears = EarConfig.from_dict(rc["sim"]["ears"]) if "sim" in rc else EarConfig()
            aud_model = binaural_model(ears, equations=exp.equations)
            fe_cfg = front_end_config(aud_model)
        else:
            aud_model = BinauralSensorModel.load(topics.audio.model)
            fe_cfg = replace(aud_model.config, detection_level_dbfs=topics.audio.detection_level_dbfs)
        if "audition" in rc:
            fe_cfg = AuditionConfig.from_dict(rc["audition"])
        block_s = exp.audio_block_s if rc else topics.audio.block_s
        audio_src = ReplayAudioSource(streams.audio, BinauralFrontEnd(fe_cfg), joints, clock, block_s=block_s,
                                      times=times)
        configs.update(audition=fe_cfg.to_dict(), audition_model=aud_model.provenance, audio_block_s=block_s)
    inertial_src = egomotion = None
    if egomotion_on:
        assert streams.imu is not None and topics.imu is not None
        vest_cfg = VestibularConfig.from_dict(rc["vestibular"]) if "vestibular" in rc else VestibularConfig()
        egomotion = VestibularEgomotion(VestibularFilter(vest_cfg), R_head_imu=topics.R_head_imu,
                                        imu_on_head=topics.imu.on_head)
        inertial_src = ReplayInertialSource(streams.imu, joints, clock)
        configs["vestibular"] = vest_cfg.to_dict()
    crossmodal = cfg.crossmodal if cfg.crossmodal is not None else exp.crossmodal
    adapter = None
    if crossmodal is not None:
        if set(modalities) != {"vision", "audition"}:
            raise ValueError(f"crossmodal (vision labelling audition) needs both vision and audition, "
                             f"the replay has {list(modalities)}")
        adapter = CrossModalAdapter(aud_model, spec, config=crossmodal)
        configs["crossmodal"] = crossmodal.to_dict()
    loop = PerceptionLoop(spec, config=loop_cfg, map=BVM(spec, config=filt), vision=vision_src, audition=audio_src,
                          inertial=inertial_src, vision_model=vis_model, audition_model=aud_model,
                          egomotion=egomotion, head=head, clock=clock, exploration=exploration,
                          audition_adapter=adapter)
    if cfg.duration_s is not None:
        n_steps = int(round(cfg.duration_s * rate))
    elif rc:
        n_steps = int(round(exp.duration_s * rate))
    else:
        n_steps = int(math.floor(streams.duration_s * rate + JOINT_SNAP_S)) + 1
    return loop, head, configs, n_steps, (vision_src, audio_src)


def replay_bag(
    bag: str | os.PathLike[str],
    topics: TopicsConfig,
    out_dir: str | os.PathLike[str],
    *,
    config: ReplayConfig | None = None,
    overwrite: bool = False,
    map_bag: str | os.PathLike[str] | None = None,
    progress: Callable[[int, int], None] | None = None,
    figures: bool = True,
) -> ReplayResult:
    """Replay ``bag`` with ``topics`` and write ``out_dir`` (module doc); ``progress(done, total)`` per step."""
    cfg = ReplayConfig() if config is None else config
    # Which sensors are needed decides what is read (and what a bag must have): the recording's
    # own settings first.
    exp = _experiment(read_bag(bag, topics, vision=False, audition=False, inertial=False))
    modalities = _modalities(cfg, exp, topics)
    egomotion_on = (cfg.egomotion if cfg.egomotion is not None
                    else (exp.egomotion if exp is not None else topics.imu is not None))
    streams = read_bag(bag, topics, vision="vision" in modalities, audition="audition" in modalities,
                       inertial=egomotion_on)
    guard = SignalGuard()
    with guard:
        output = prepare_output_dir(out_dir, overwrite=overwrite, results=REPLAY_RESULTS)
        try:
            times = FrontEndTimes()
            loop, head, configs, n_steps, sources = _build(streams, topics, cfg, modalities, egomotion_on, times)
            write_text_atomic(output.path / "config.json", json.dumps(configs, indent=2, default=str))
            from bvm.warmup import compile_kernels

            compile_kernels()  # before the clock starts: the speed excludes compilation
        except BaseException:
            output.discard()
            raise
        return _run_and_save(output.path, streams, topics, cfg, loop, head, n_steps, sources, times, modalities,
                             egomotion_on, map_bag, overwrite, progress, figures, guard)


def _run_and_save(out: Path, streams: BagStreams, topics: TopicsConfig, cfg: ReplayConfig, loop: PerceptionLoop,
                  head: ReplayHead, n_steps: int, sources: Any, times: FrontEndTimes, modalities: tuple[str, ...],
                  egomotion_on: bool, map_bag: str | os.PathLike[str] | None, overwrite: bool,
                  progress: Callable[[int, int], None] | None, figures: bool, guard: SignalGuard) -> ReplayResult:
    vision_src, audio_src = sources
    spec = loop.spec
    rate = loop.config.rate_hz
    pending = sorted(t for t in cfg.snapshot_times_s if t <= n_steps / rate + 1e-9)
    snapshots: list[tuple[float, np.ndarray, np.ndarray, tuple[float, float]]] = []
    clouds: list[tuple[float, np.ndarray]] = []
    cloud_every = max(1, int(round(rate / cfg.map_bag_rate_hz)))

    def on_step(d: StepDiagnostics) -> None:
        while pending and d.t + 0.5 / rate >= pending[0]:
            pending.pop(0)
            snapshots.append((d.t, loop.map.occupancy.copy(), head.joints.R_EH(d.t), d.gaze))
        if map_bag is not None and d.step % cloud_every == 0:
            clouds.append((d.t, loop.map.occupancy.copy()))
        if progress is not None:
            progress(d.step + 1, n_steps)

    wall0, cpu0 = time.perf_counter(), time.process_time()
    try:
        if progress is not None:
            progress(0, n_steps)
        result = loop.run(n_steps, progress=on_step)
        interrupted = result.interrupted
    except KeyboardInterrupt:  # in the progress display, before the first step
        interrupted = True
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    if interrupted and guard.signum is None:
        guard.signum = int(signal.SIGINT)
    interrupted_by = guard.signal_name if interrupted else None
    with guard.deferred():
        diags = tuple(loop.diagnostics)
        if diags and (not snapshots or snapshots[-1][0] < diags[-1].t):
            snapshots.append((diags[-1].t, loop.map.occupancy.copy(), head.joints.R_EH(diags[-1].t), diags[-1].gaze))
        if map_bag is not None and diags:
            clouds.append((diags[-1].t, loop.map.occupancy.copy()))
        loop.map.save(out / "map.h5")
        _write_diagnostics(out / "diagnostics.csv", diags)
        with atomic_file(out / "snapshots.npz") as fh:
            np.savez_compressed(
                fh, t_s=np.array([s[0] for s in snapshots]),
                occupancy=np.stack([s[1] for s in snapshots]) if snapshots else np.zeros((0, *spec.shape)),
                R_EH=np.stack([s[2] for s in snapshots]) if snapshots else np.zeros((0, 3, 3)))
        gaze = _gaze_log(diags, head, streams, cfg.gaze_lookahead_s)
        _write_gaze_csv(out / "gaze.csv", gaze)
        metrics: dict[str, Any] = {
            "bag": str(streams.path), "interrupted": interrupted, "interrupted_by": interrupted_by,
            "steps": len(diags), "steps_requested": n_steps, "replayed_s": len(diags) / rate,
            "modalities": list(modalities), "egomotion": egomotion_on,
            "wall_s": wall, "steps_per_s": len(diags) / wall if wall > 0 else None,
            "real_time_factor": (len(diags) / rate) / wall if wall > 0 else None,
            # CPU seconds of this process (all threads): on a shared machine, what the replay itself cost
            "cpu_s": cpu,
            "front_end_mean_ms": times.mean_ms(),
            "exploration_span_final": float(diags[-1].span) if diags else 0.0,
            "vision_pairs_skipped": vision_src.n_skipped if vision_src is not None else 0,
            "audio_blocks_suppressed_during_gaze_shifts": audio_src.n_suppressed if audio_src is not None else 0,
            "audio_blocks_with_gaps": audio_src.n_gaps if audio_src is not None else 0,
            "stereo_frames_unpaired": streams.stereo.n_unpaired if streams.stereo is not None else 0,
            "gaze": _gaze_summary(gaze, has_commands=streams.commands is not None),
        }
        if loop.adapter is not None:
            metrics["audition_adaptation"] = loop.adapter.summary()
        write_text_atomic(out / "metrics.json", json.dumps(metrics, indent=2))
        if map_bag is not None:
            _write_map_bag(map_bag, spec, clouds, diags, topics, overwrite=overwrite)
        if figures and diags:
            _figures(out, spec, snapshots, diags)
    return ReplayResult(out_dir=out, metrics=metrics, diagnostics=diags, commands=tuple(head.commands),
                        interrupted_by=interrupted_by)


# ------------------------------------------------------------------ gaze log
def _gaze_log(diags: tuple[StepDiagnostics, ...], head: ReplayHead, streams: BagStreams,
              lookahead_s: float) -> list[dict[str, Any]]:
    """One row per step: the decision, the replay's command, the recorded command and head."""
    sent = _Stamps([(t, (p, q)) for t, p, q in head.commands])
    c = streams.commands
    rec = _Stamps([] if c is None else [(float(t), (float(p), float(q))) for t, p, q in zip(c.t, c.pan, c.tilt)])
    rows = []
    for d in diags:
        rows.append({"step": d.step, "t_s": d.t, "gaze": d.gaze, "source": d.gaze_source, "command": sent.at(d.t),
                     "recorded_command": rec.at(d.t), "head": head.joints.angles(d.t),
                     "head_later": head.joints.angles(d.t + lookahead_s)})
    return rows


class _Stamps:
    """Values by time stamp, looked up within :data:`JOINT_SNAP_S` (writers round stamps to ns)."""

    def __init__(self, items: list[tuple[float, tuple[float, float]]]) -> None:
        items = sorted(items, key=lambda x: x[0])
        self._t = [t for t, _ in items]
        self._v = [v for _, v in items]

    def at(self, t: float) -> tuple[float, float] | None:
        i = bisect.bisect_left(self._t, t - JOINT_SNAP_S)
        if i < len(self._t) and abs(self._t[i] - t) <= JOINT_SNAP_S:
            return self._v[i]
        return None


def _angle_deg(a: tuple[float, float], b: tuple[float, float]) -> float:
    from bvm.geometry import angles_to_direction

    u, v = angles_to_direction(*a).reshape(3), angles_to_direction(*b).reshape(3)
    return math.degrees(math.acos(max(-1.0, min(1.0, float(u @ v)))))


def _gaze_summary(rows: list[dict[str, Any]], *, has_commands: bool) -> dict[str, Any]:
    """Agreement with the recorded commands (a step agrees when both sent none, or both sent the same
    angles within GAZE_MATCH_RAD) and the angle between each command and the recorded head later."""
    out: dict[str, Any] = {"steps": len(rows), "commands_sent": sum(r["command"] is not None for r in rows)}
    if has_commands:
        agree = 0
        for r in rows:
            a, b = r["command"], r["recorded_command"]
            if a is None and b is None:
                agree += 1
            elif a is not None and b is not None and max(abs(a[0] - b[0]), abs(a[1] - b[1])) <= GAZE_MATCH_RAD:
                agree += 1
        out["recorded_commands"] = sum(r["recorded_command"] is not None for r in rows)
        out["steps_agreeing_with_recorded_commands"] = agree
        out["agreement"] = agree / len(rows) if rows else None
    errs = [_angle_deg(r["command"], r["head_later"]) for r in rows if r["command"] is not None]
    out["command_to_recorded_head_later_deg"] = (
        {"median": float(np.median(errs)), "p90": float(np.percentile(errs, 90)), "n": len(errs)} if errs else None)
    return out


def _write_gaze_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    def deg(x: tuple[float, float] | None, i: int) -> str:
        return "" if x is None else f"{math.degrees(x[i]):.4f}"

    with atomic_file(path, "w") as fh:
        w = csv.writer(fh)
        w.writerow(["step", "t_s", "gaze_pan_deg", "gaze_tilt_deg", "gaze_source", "command_pan_deg",
                    "command_tilt_deg", "recorded_command_pan_deg", "recorded_command_tilt_deg", "head_pan_deg",
                    "head_tilt_deg", "head_later_pan_deg", "head_later_tilt_deg"])
        for r in rows:
            w.writerow([r["step"], f"{r['t_s']:.4f}", deg(r["gaze"], 0), deg(r["gaze"], 1), r["source"],
                        deg(r["command"], 0), deg(r["command"], 1), deg(r["recorded_command"], 0),
                        deg(r["recorded_command"], 1), deg(r["head"], 0), deg(r["head"], 1), deg(r["head_later"], 0),
                        deg(r["head_later"], 1)])


# ------------------------------------------------------------------ outputs
def _write_map_bag(path: str | os.PathLike[str], spec: GridSpec, clouds: list[tuple[float, np.ndarray]],
                   diags: tuple[StepDiagnostics, ...], topics: TopicsConfig, *, overwrite: bool) -> None:
    """The map as PointCloud2 (``/bvm/map``: occupied cells in the base frame's bvm axes) and the gaze
    decisions (``/bvm/gaze``, JointState) for Foxglove / RViz; ``/tf_static`` places the base frame
    under a REP 103 ``base_link`` (x forward, z up), so the map shows upright there."""
    from bvm.bags.writer import BagWriter
    from bvm.export import R_ROS_BVM, occupied_points

    h = topics.head
    with BagWriter(path, overwrite=overwrite) as w:
        w.write("/tf_static", m.MSG["tf"], m.tf_msg([("base_link", h.base_frame, R_ROS_BVM, None)], 0), 0)
        for t, occ in clouds:
            pts, p = occupied_points(spec, occ, threshold=OCCUPIED_THRESHOLD, frame="bvm")
            ns = m.seconds_to_ns(t)
            w.write("/bvm/map", m.MSG["point_cloud"], m.point_cloud_msg(pts, p, ns, h.base_frame), ns)
        for d in diags:
            ns = m.seconds_to_ns(d.t)
            w.write("/bvm/gaze", m.MSG["joint_state"], m.joint_state_msg([h.pan_joint, h.tilt_joint], d.gaze, ns), ns)


def _figures(out: Path, spec: GridSpec, snapshots: list[Any], diags: tuple[StepDiagnostics, ...]) -> None:
    from bvm.experiment.figures import FIG11_STYLE, FIG11_VIEW, FIG12_COLUMNS
    from bvm.viz import MapSnapshot, diagnostics_to_columns, plot_exploration_metrics, plot_map_sequence, plot_panorama

    snaps = [MapSnapshot(t_s=t, occupancy=occ, R_EH=R, gaze=g) for t, occ, R, g in snapshots]
    figs = {"fig11_replay.png": plot_map_sequence(spec, snaps, threshold=OCCUPIED_THRESHOLD, view=FIG11_VIEW,
                                                  config=FIG11_STYLE),
            "panorama_replay.png": plot_panorama(spec, snaps[-1].occupancy),
            "fig12_replay.png": plot_exploration_metrics(
                {"replay": diagnostics_to_columns([d.to_dict() for d in diags])}, columns=FIG12_COLUMNS)}
    for name, fig in figs.items():
        with atomic_file(out / name) as fh:
            fig.savefig(fh, format="png")
