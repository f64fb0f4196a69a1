"""Run one closed-loop experiment on the simulated IMPEP head and write its results folder.

``run_experiment(config, out_dir)`` builds the simulator, the real sensor front ends and models
(SGBM stereo + the occlusion-aware vision model, the binaural front end + the calibrated
binaural model, the vestibular filter), drives :class:`bvm.loop.PerceptionLoop` on simulated
time, scores the run against ground truth and writes::

    out_dir/
      config.json        every subsystem's configuration, as used
      diagnostics.csv    one row per loop step (sensors used, information gain, span, gaze, timings)
      metrics.json       the summary: fixation time, occupancy accuracy, rates
      map.h5             the final BVM (BVM.load reads it back)
      snapshots.npz      occupancy at the snapshot times (for the Fig. 11 renderings)
      fig11_<modality>.png, fig12_<modality>.png, panorama_<modality>.png
      run.rrd            with ``viewer_rate_hz``: the run for the rerun viewer (``rerun run.rrd``)

On Ctrl-C (SIGINT) or SIGTERM (``kill``, ``timeout``, systemd, containers) the loop stops after
its current step; everything computed so far is written and ``metrics.json`` says
``"interrupted": true`` and which signal (``"interrupted_by"``); a second signal while the
results are written is noted, not obeyed (:mod:`bvm.experiment.interrupts`). Every file is
written atomically (:mod:`bvm.persistence`). The output folder is checked before any work
starts; a run that fails before its results exist removes the folder it created; with
``overwrite`` the previous run's result files (:data:`RUN_RESULTS`) are removed first.
Numba kernels are compiled (or loaded from the cache) before the clock starts, so the
reported rates exclude compilation (:func:`bvm.warmup.compile_kernels`).
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import signal
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from bvm.audition import BinauralFrontEnd
from bvm.experiment.adapters import (
    FrontEndTimes,
    SimAudioSource,
    SimClock,
    SimHead,
    SimInertialSource,
    SimVisionSource,
)
from bvm.experiment.config import ExperimentConfig
from bvm.experiment.interrupts import SignalGuard
from bvm.experiment.metrics import (
    OCCUPIED_THRESHOLD,
    auditory_scores,
    columns_in_view,
    first_fixation_time,
    in_field_of_view,
    occupancy_scores,
    recall_by_recency,
)
from bvm.experiment.models import front_end_config, matcher_config, run_binaural_model, vision_config
from bvm.exploration import ExplorationConfig
from bvm.geometry import angles_to_direction, direction_to_angles
from bvm.grid import GridSpec
from bvm.loop import CrossModalAdapter, PerceptionLoop, StepDiagnostics, VestibularEgomotion
from bvm.map import BVM
from bvm.persistence import atomic_file, atomic_path, clean_stale_temps, write_text_atomic
from bvm.sim.scenario import Scenario, default_scenario_path, load_scenario
from bvm.sim.simulator import Simulator
from bvm.vestibular import VestibularFilter
from bvm.vision import StereoMatcher, VisionSensorModel
from bvm.viewer import ViewerFrame, export_rerun
from bvm.viz import MapSnapshot

__all__ = ["ExperimentResult", "OutputDir", "run_experiment", "resolve_scenario", "prepare_output_dir",
           "warm_up", "RUN_RESULTS", "RunRecorder"]

#: The files a run writes (glob patterns); ``overwrite`` removes these, nothing else.
RUN_RESULTS = ("config.json", "diagnostics.csv", "metrics.json", "map.h5", "snapshots.npz", "run.rrd",
               "fig11_*.png", "fig12_*.png", "panorama_*.png")
#: The warm-up run: a coarse grid and small images compile the same kernels in seconds.
_WARM_UP_GRID = GridSpec(n_rho=4, rho_min=1.0, rho_max=2.5, d_theta_deg=6.0, d_phi_deg=10.0)
_WARM_UP_STEPS = 3


class RunRecorder(Protocol):
    """Records a run's sensor streams (``bvm.bags.SimRecorder`` writes a ROS 2 bag).

    ``wrap`` gets the simulator, the configs of ``config.json`` and the loop's sources and head, and
    returns the ones the loop will use (wrappers that record what passes through); ``step`` is called
    after each loop step, ``close`` once at the end (also after Ctrl-C / SIGTERM), ``abort`` on an error.
    """

    def wrap(self, sim: Simulator, configs: dict[str, Any], vision: Any, audition: Any, inertial: Any,
             head: Any) -> tuple[Any, Any, Any, Any]: ...

    def step(self, sim: Simulator, diag: StepDiagnostics) -> None: ...

    def close(self, sim: Simulator) -> None: ...

    def abort(self) -> None: ...


@dataclass(frozen=True)
class ExperimentResult:
    """What a run produced (also written to its folder)."""

    config: ExperimentConfig
    out_dir: Path
    metrics: dict[str, Any]
    diagnostics: tuple[StepDiagnostics, ...]
    snapshots: tuple[MapSnapshot, ...]
    interrupted: bool
    #: ``"SIGINT"`` or ``"SIGTERM"`` when interrupted, else None.
    interrupted_by: str | None = None

    @property
    def exit_code(self) -> int:
        """The CLI's exit status: 0, or ``128 + signal`` (130 SIGINT, 143 SIGTERM) when interrupted."""
        return 0 if self.interrupted_by is None else 128 + int(signal.Signals[self.interrupted_by])


def resolve_scenario(name_or_path: str) -> Scenario:
    """A shipped scenario by name (``scenarios/<name>.toml``) or any TOML file by path."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        return load_scenario(p)
    return load_scenario(default_scenario_path(name_or_path))


@dataclass(frozen=True)
class OutputDir:
    """A results folder checked by :func:`prepare_output_dir`.

    ``created`` is the outermost folder this call created (None if ``path`` existed):
    :meth:`discard` removes it again when a run fails before writing results.
    """

    path: Path
    created: Path | None

    def discard(self) -> None:
        if self.created is not None:
            shutil.rmtree(self.created, ignore_errors=True)


def _first_missing(path: Path) -> Path | None:
    """The outermost folder of ``path`` that does not exist (None if ``path`` exists)."""
    missing = None
    for p in (path, *path.parents):
        if p.exists():
            if not p.is_dir():
                raise NotADirectoryError(f"cannot create results folder {path}: {p} is a file, not a folder")
            return missing
        missing = p
    return missing


def prepare_output_dir(out_dir: str | Path, *, overwrite: bool, results: tuple[str, ...] = RUN_RESULTS) -> OutputDir:
    """Create and check ``out_dir`` before any work starts.

    Refuses a path that is a file, a path under a file, a folder that cannot be written and
    an existing non-empty folder unless ``overwrite``; with ``overwrite`` the files matching
    ``results`` (glob patterns; folders among them are removed whole) and temporaries left by
    dead processes are removed first. Raises FileExistsError, NotADirectoryError or
    PermissionError with a message that names the path.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"output path {out} exists and is not a folder")
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise FileExistsError(f"output folder {out} exists and is not empty; pass --overwrite to replace its results")
    created = _first_missing(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise PermissionError(f"cannot create results folder {out}: {exc.strerror or exc}") from None
    result = OutputDir(out, created)
    try:  # a read-only file system or folder is found now, not after the run
        fd, probe = tempfile.mkstemp(prefix=".bvm-write-test.", dir=out)
        os.close(fd)
        os.remove(probe)
    except OSError as exc:
        result.discard()
        raise PermissionError(f"results folder {out} is not writable: {exc.strerror or exc}") from None
    if overwrite:
        clean_stale_temps(out)
        for pattern in results:
            for p in out.glob(pattern):
                if p.is_dir():
                    shutil.rmtree(p)
                else:
                    p.unlink()
    return result


def _true_outlines(sim: Simulator) -> NDArray[np.float64]:
    """The scene's objects as map-frame line segments now (for the figures; ``p_E = R_WE^T p_W``)."""
    return sim.scene.outline_segments(sim.t) @ sim.R_WE


def _speaker_sources(scenario: Scenario) -> list[str]:
    """Sources attached to an object (the talking people), in scenario order."""
    return [s.name for s in scenario.sources if s.object is not None]


def _build(cfg: ExperimentConfig, scenario: Scenario, times: FrontEndTimes, recorder: RunRecorder | None = None
           ) -> tuple[Simulator, PerceptionLoop, SimVisionSource | None, SimAudioSource | None, dict[str, Any]]:
    camera = scenario.sim.camera
    if cfg.image_width_px is not None and cfg.image_height_px is not None:
        camera = camera.with_resolution(cfg.image_width_px, cfg.image_height_px)
    sim_cfg = scenario.sim
    if cfg.ears_hrtf is not None:  # the robot's head: another than the scenario's
        sim_cfg = replace(sim_cfg, ears=replace(sim_cfg.ears, hrtf=cfg.ears_hrtf))
    if cfg.room_rt60_s is not None:  # the room's reverberation: another than the scenario's
        sim_cfg = replace(sim_cfg, ears=replace(sim_cfg.ears, rt60_s=cfg.room_rt60_s))
    sim = Simulator(scenario, seed=cfg.seed, config=sim_cfg, camera=camera)
    spec = cfg.grid
    bvm_map = BVM(spec, config=cfg.filter_config)
    use_vision = "vision" in cfg.modalities
    use_audition = "audition" in cfg.modalities
    configs: dict[str, Any] = {"experiment": cfg.to_dict(), "sim": sim.config.to_dict(),
                               "filter": bvm_map.config.to_dict(), "scenario_path": scenario.path}
    vision_src = vis_model = None
    if use_vision:
        matcher = StereoMatcher(config=matcher_config(spec, sim.stereo_camera))
        vis_cfg = vision_config(spec, sim.stereo_camera, equations=cfg.equations)
        vis_model = VisionSensorModel.from_config(spec, sim.stereo_camera, vis_cfg)
        vision_src = SimVisionSource(sim, matcher, rate_hz=cfg.vision_rate_hz, times=times)
        configs["matcher"] = matcher.config.to_dict()
        configs["vision"] = vis_cfg.to_dict()
    audio_src = aud_model = adapter = None
    if use_audition:
        ears = sim.config.ears
        model_ears = ears if cfg.audition_head is None else replace(ears, hrtf=cfg.audition_head)
        aud_model = run_binaural_model(cfg.audition, model_ears, equations=cfg.equations)
        fe_cfg = cfg.audition if cfg.audition is not None else front_end_config(aud_model)
        audio_src = SimAudioSource(sim, BinauralFrontEnd(fe_cfg), block_s=cfg.audio_block_s, times=times)
        configs["audition"] = fe_cfg.to_dict()
        configs["audition_model"] = aud_model.provenance
        if cfg.crossmodal is not None:
            adapter = CrossModalAdapter(aud_model, spec, config=cfg.crossmodal)
            configs["crossmodal"] = cfg.crossmodal.to_dict()
    inertial_src = egomotion = None
    if cfg.egomotion:
        vest = VestibularFilter()
        egomotion = VestibularEgomotion(vest)
        inertial_src = SimInertialSource(sim)
        configs["vestibular"] = vest.config.to_dict()
    loop_cfg = cfg.loop_config
    configs["loop"] = loop_cfg.to_dict()
    head = sim.config.head
    exploration = ExplorationConfig(
        pan_range_deg=head.pan_limits_deg, tilt_range_deg=head.tilt_limits_deg,
        pan_speed_deg_s=head.pan_max_speed_deg_s, tilt_speed_deg_s=head.tilt_max_speed_deg_s,
        fixation_exclusion_deg=cfg.fixation_exclusion_deg,
    )
    configs["exploration"] = exploration.to_dict()
    sources: tuple[Any, Any, Any, Any] = (vision_src, audio_src, inertial_src, SimHead(sim))
    if recorder is not None:
        sources = recorder.wrap(sim, configs, *sources)
    loop = PerceptionLoop(
        spec, config=loop_cfg, map=bvm_map, vision=sources[0], audition=sources[1], inertial=sources[2],
        vision_model=vis_model, audition_model=aud_model, egomotion=egomotion, head=sources[3],
        clock=SimClock(sim), exploration=exploration, audition_adapter=adapter,
    )
    return sim, loop, vision_src, audio_src, configs


_warmed_up = False


def warm_up(config: ExperimentConfig, scenario: Scenario) -> None:
    """Compile every kernel a run uses (or load it from Numba's cache), once per process.

    Runs :data:`_WARM_UP_STEPS` steps of a fused, egomotion-compensated run of ``scenario``
    on a coarse grid, in memory (nothing is written). Kernels specialise on argument types,
    not sizes, so the real run then starts with compiled code and its timings exclude
    compilation. On a cold cache this takes about a minute and says so (:mod:`bvm.warmup`).
    """
    global _warmed_up
    if _warmed_up:
        return
    from bvm.warmup import compile_notice

    tiny = replace(config, modality="fused", egomotion=True, grid=_WARM_UP_GRID, image_width_px=96,
                   image_height_px=72, duration_s=_WARM_UP_STEPS / config.rate_hz, vision_rate_hz=config.rate_hz,
                   viewer_rate_hz=None, snapshot_times_s=())
    with compile_notice():
        _, loop, _, _, _ = _build(tiny, scenario, FrontEndTimes())
        result = loop.run(tiny.n_steps)
    if result.interrupted:  # Ctrl-C during the warm-up stops the run like anywhere else
        raise KeyboardInterrupt
    _warmed_up = True


def run_experiment(
    config: ExperimentConfig,
    out_dir: str | Path,
    *,
    overwrite: bool = False,
    progress: Callable[[int, int], None] | None = None,
    figures: bool = True,
    guard: SignalGuard | None = None,
    recorder: RunRecorder | None = None,
) -> ExperimentResult:
    """Run ``config`` and write the results folder (module docstring).

    ``progress(done, total)`` is called with ``done = 0`` once everything is checked and built
    (just before the first step), then after each step. ``guard``: a shared
    :class:`~bvm.experiment.interrupts.SignalGuard` (the demo's); by default the run has its own.
    ``recorder``: records the sensor streams (e.g. ``bvm.bags.SimRecorder``, a ROS 2 bag).
    """
    scenario = resolve_scenario(config.scenario)  # a bad scenario fails before any folder exists
    guard = SignalGuard() if guard is None else guard
    with guard:
        output = prepare_output_dir(out_dir, overwrite=overwrite)
        out = output.path
        try:
            times = FrontEndTimes()
            sim, loop, vision_src, audio_src, configs = _build(config, scenario, times, recorder)
            write_text_atomic(out / "config.json", json.dumps(configs, indent=2, default=str))
            warm_up(config, scenario)
        except BaseException:
            output.discard()
            if recorder is not None:
                recorder.abort()
            raise
        return _run_and_save(config, scenario, out, sim, loop, vision_src, audio_src, times, progress, figures, guard,
                             recorder)


def _run_and_save(config: ExperimentConfig, scenario: Scenario, out: Path, sim: Simulator, loop: PerceptionLoop,
                  vision_src: SimVisionSource | None, audio_src: SimAudioSource | None, times: FrontEndTimes,
                  progress: Callable[[int, int], None] | None, figures: bool, guard: SignalGuard,
                  recorder: RunRecorder | None = None) -> ExperimentResult:
    speakers = _speaker_sources(scenario)
    cam = sim.config.camera
    fov = {"hfov_deg": cam.hfov_deg, "vfov_deg": cam.vfov_deg}
    in_view: dict[str, list[bool]] = {name: [] for name in speakers}
    # When each map direction was last inside the camera's field of view (the memory metrics).
    spec = config.grid
    directions = angles_to_direction(*np.meshgrid(spec.theta_centers, spec.phi_centers, indexing="ij"))
    last_in_view = np.full((spec.n_theta, spec.n_phi), -math.inf)
    pending = sorted(t for t in config.snapshot_times_s if t <= config.duration_s + 1e-9)
    snapshots: list[MapSnapshot] = []
    viewer_frames: list[ViewerFrame] = []
    viewer_every = (max(1, int(round(config.rate_hz / config.viewer_rate_hz)))
                    if config.viewer_rate_hz is not None else 0)
    total = config.n_steps

    booked = [0]  # steps whose ground-truth bookkeeping is complete
    # per step: (t, head-frame azimuth of each speaker, whether it sounds), to score what was heard
    heard_truth: list[tuple[float, list[float], list[bool]]] = []

    def book(d: StepDiagnostics) -> None:
        """The step's ground-truth bookkeeping; safe to repeat for a step an interrupt cut short (the
        world has not moved on since: the interrupt came before the next step)."""
        truth = sim.ground_truth_sources()
        R = sim.R_EH
        for name in speakers:
            if len(in_view[name]) == booked[0]:
                in_view[name].append(in_field_of_view(truth[name][0], R, **fov))
        if len(heard_truth) == booked[0]:
            az = [float(direction_to_angles(R.T @ truth[n][0])[0]) for n in speakers]  # d_H = R_EH^T d_E
            heard_truth.append((d.t, az, [bool(truth[n][1]) for n in speakers]))
        last_in_view[columns_in_view(directions, R, **fov)] = d.t
        while pending and d.t + 0.5 / config.rate_hz >= pending[0]:
            if not (snapshots and snapshots[-1].t_s == d.t):
                snapshots.append(MapSnapshot(t_s=d.t, occupancy=loop.map.occupancy.copy(), R_EH=R.copy(),
                                          gaze=_looked_at(d), outlines=_true_outlines(sim)))
            pending.pop(0)
        booked[0] += 1

    def on_step(d: StepDiagnostics) -> None:
        book(d)
        if viewer_every and d.step % viewer_every == 0:
            image = vision_src.last_left if vision_src is not None else None
            viewer_frames.append(ViewerFrame(
                t_s=d.t, occupancy=loop.map.occupancy.copy(), R_EH=sim.R_EH.copy(), gaze=_looked_at(d),
                images={"left": image} if image is not None else None,
                metrics={"information_gain": d.information_gain, "exploration_span": d.span},
            ))
        if recorder is not None:
            recorder.step(sim, d)
        if progress is not None:
            progress(d.step + 1, total)

    wall0 = time.perf_counter()
    try:
        if progress is not None:
            progress(0, total)
        result = loop.run(total, progress=on_step)
        interrupted = result.interrupted
    except KeyboardInterrupt:  # in the progress display, before the first step
        result, interrupted = None, True
    except BaseException:
        if recorder is not None:
            recorder.abort()
        raise
    wall = time.perf_counter() - wall0
    if interrupted and guard.signum is None:
        guard.signum = int(signal.SIGINT)  # a KeyboardInterrupt raised in Python code: Ctrl-C
    with guard.deferred():
        if recorder is not None:
            recorder.close(sim)
        diags = tuple(loop.diagnostics) if result is None else result.diagnostics
        for d in diags[booked[0]:]:  # a step whose bookkeeping an interrupt cut short
            book(d)
        return _save(config, scenario, out, sim, loop, audio_src, times, diags, snapshots, in_view, last_in_view,
                     viewer_frames, wall, guard.signal_name if interrupted else None, figures, heard_truth)


def _save(config: ExperimentConfig, scenario: Scenario, out: Path, sim: Simulator, loop: PerceptionLoop,
          audio_src: SimAudioSource | None, times: FrontEndTimes, diags: tuple[StepDiagnostics, ...],
          snapshots: list[MapSnapshot], in_view: dict[str, list[bool]], last_in_view: NDArray[np.float64],
          viewer_frames: list[ViewerFrame], wall: float, interrupted_by: str | None, figures: bool,
          heard_truth: list[tuple[float, list[float], list[bool]]]) -> ExperimentResult:
    """Write the results folder (module docstring); every file atomically. ``last_in_view``: when
    each (theta, phi) direction was last in the camera's view, seconds."""
    if diags and (not snapshots or snapshots[-1].t_s < diags[-1].t):
        snapshots.append(MapSnapshot(t_s=diags[-1].t, occupancy=loop.map.occupancy.copy(), R_EH=sim.R_EH.copy(),
                                  gaze=_looked_at(diags[-1]), outlines=_true_outlines(sim)))
    loop.map.save(out / "map.h5")
    _write_diagnostics(out / "diagnostics.csv", diags)
    with atomic_file(out / "snapshots.npz") as fh:
        np.savez_compressed(
            fh,
            t_s=np.array([s.t_s for s in snapshots]),
            occupancy=np.stack([s.occupancy for s in snapshots]) if snapshots else np.zeros((0, *config.grid.shape)),
            R_EH=np.stack([s.R_EH for s in snapshots]) if snapshots else np.zeros((0, 3, 3)),
        )
    truth_occ = sim.ground_truth_occupancy(config.grid, samples_per_axis=GROUND_TRUTH_SAMPLES_PER_AXIS)
    t_end = diags[-1].t if diags else 0.0
    sources = sim.ground_truth_sources()
    metrics = _summarise(config, diags, in_view, loop, truth_occ, times, wall, interrupted_by is not None)
    metrics["interrupted_by"] = interrupted_by
    metrics.update(_memory_and_audition(config, scenario, loop, truth_occ, t_end - last_in_view, sources))
    metrics["audio_blocks_suppressed_during_gaze_shifts"] = audio_src.n_suppressed if audio_src else 0
    if loop.adapter is not None:
        metrics["audition_adaptation"] = crossmodal_scores(loop.adapter, heard_truth)
    write_text_atomic(out / "metrics.json", json.dumps(metrics, indent=2))
    res = ExperimentResult(config=config, out_dir=out, metrics=metrics, diagnostics=diags,
                           snapshots=tuple(snapshots), interrupted=interrupted_by is not None,
                           interrupted_by=interrupted_by)
    if viewer_frames:
        with atomic_path(out / "run.rrd") as tmp:
            export_rerun(tmp, viewer_frames, spec=config.grid,
                         recording_name=f"{scenario.name} {config.modality}")
    if figures:
        from bvm.experiment.figures import write_run_figures

        write_run_figures(res)
    return res


def _summarise(cfg: ExperimentConfig, diags: tuple[StepDiagnostics, ...], in_view: dict[str, list[bool]],
               loop: PerceptionLoop, truth_occ: NDArray[np.float32], times: FrontEndTimes, wall_s: float,
               interrupted: bool) -> dict[str, Any]:
    t = np.array([d.t for d in diags])
    fixation = {name: first_fixation_time(t, np.array(v, dtype=bool)) for name, v in in_view.items()}
    scores = occupancy_scores(loop.map.occupancy, truth_occ, loop.span.observed,
                              occupied_threshold=OCCUPIED_THRESHOLD)
    gains = np.array([d.information_gain for d in diags])
    n = max(1, len(diags))
    loop_s = sum(d.timings.total_s for d in diags)
    sensing_s = sum(times.seconds.values())
    render_s = times.seconds.get("render", 0.0) + times.seconds.get("ear_render", 0.0)
    matching_s = times.seconds.get("stereo_matching", 0.0) + times.seconds.get("binaural_front_end", 0.0)
    return {
        "scenario": cfg.scenario,
        "modality": cfg.modality,
        "interrupted": interrupted,
        "steps": len(diags),
        "simulated_s": float(t[-1] + 1.0 / cfg.rate_hz) if len(diags) else 0.0,
        "time_to_first_fixation_s": {k: (None if math.isnan(v) else v) for k, v in fixation.items()},
        "information_gain_mean_nats": float(gains.mean()) if gains.size else None,
        "information_gain_total_nats": float(gains.sum()),
        "exploration_span_final": float(diags[-1].span) if diags else 0.0,
        "occupancy_scores": {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in scores.items()},
        "occupied_threshold": OCCUPIED_THRESHOLD,
        "timing": {
            "wall_s": wall_s,
            "rate_including_rendering_hz": n / wall_s if wall_s > 0 else None,
            # Everything after the images and sounds exist: front ends + sensor models + the map.
            "rate_after_sensing_hz": n / max(1e-12, wall_s - render_s),
            "rate_map_only_hz": n / max(1e-12, loop_s - sum(d.timings.vision + d.timings.audition for d in diags)),
            "front_end_mean_ms": times.mean_ms(),
            "loop_stage_mean_ms": {s: 1e3 * sum(getattr(d.timings, s) for d in diags) / n
                                   for s in ("vision", "audition", "filter", "gradient", "policy", "span", "rotate")},
            "sensing_s": sensing_s,
            "front_end_matching_s": matching_s,
        },
    }


#: Sample points per cell axis of the true occupancy the scores use (4^3 = 64 per cell): with 2,
#: a cell whose corner dips into the floor or an object is missed about once in forty surface cells.
GROUND_TRUTH_SAMPLES_PER_AXIS = 4
#: The scenario source whose direction the auditory false-positive score follows (Fig. 11b).
BURST_SOURCE = "burst"


def _memory_and_audition(cfg: ExperimentConfig, scenario: Scenario, loop: PerceptionLoop,
                         truth_occ: NDArray[np.float32], age_s: NDArray[np.float64],
                         sources: dict[str, tuple[NDArray[np.float64], bool]]) -> dict[str, Any]:
    """The memory metrics (surface recall by the time since each direction was in view) and the
    auditory scores of the final map, for ``metrics.json``."""
    occ = loop.map.occupancy
    names = [s.name for s in scenario.sources]
    positions = np.array([sources[n][0] for n in names]) if names else np.zeros((0, 3))
    recency = recall_by_recency(occ, truth_occ, loop.span.observed, age_s)
    out: dict[str, Any] = {
        "retained_span_final": loop.diagnostics[-1].retained_span if loop.diagnostics else 0.0,
        "surface_recall_by_time_since_in_view": {
            k: {"recall": None if math.isnan(v["recall"]) else v["recall"], "n_columns": int(v["n_columns"])}
            for k, v in recency.items()},
    }
    if names:
        marked = names.index(BURST_SOURCE) if BURST_SOURCE in names else None
        aud = auditory_scores(occ, cfg.grid, positions, marked_source=marked)
        out["auditory_scores"] = {k: (None if math.isnan(v) else v) for k, v in aud.items()}
        out["auditory_scores"]["sources"] = names
    return out


#: Blocks heard within this of a talker's true azimuth count as heard from it (the others: other sounds), degrees.
HEARD_TALKER_DEG = 45.0
#: Talkers within this of the head's front (head-frame azimuth) count as "front": about the camera's
#: field of view, where the visual labels come from, degrees.
FRONT_DEG = 30.0


def error_summary(err: list[float]) -> dict[str, Any]:
    """Median absolute error, median (the bias) and count of signed azimuth errors, degrees."""
    e = np.asarray(err, dtype=np.float64)
    return {"median_abs_deg": float(np.median(np.abs(e))) if e.size else None,
            "bias_deg": float(np.median(e)) if e.size else None, "n": int(e.size)}


def crossmodal_scores(adapter: CrossModalAdapter, heard_truth: list[tuple[float, list[float], list[bool]]]
                      ) -> dict[str, Any]:
    """What the audition adapter did, scored against the simulator's ground truth (evaluation only).

    Each block the adapter considered is matched to the first step at or after its time
    (``heard_truth``: per step, its time, every talker's head-frame azimuth and whether it
    sounds) and to the nearest sounding talker; blocks with none within :data:`HEARD_TALKER_DEG`
    are left out (other sounds). Errors are azimuth differences (heard - true), degrees,
    summarised by :func:`error_summary`: the heard azimuth (through the model in use at the time)
    before the first fit and after it, for every talker direction and for talkers within
    :data:`FRONT_DEG` of the front; the same blocks after the first fit heard through the base
    model (``unadapted_after_first_fit``: the paired comparison); and the visual labels the adapter
    kept. ``heard_blocks``
    lists every scored block (time in s, heard error in degrees, whether the talker was in
    front), for scoring other time windows.
    """
    steps_t = np.array([h[0] for h in heard_truth])
    fit_t = adapter.fits[0].t if adapter.fits else math.inf
    heard: dict[str, dict[str, list[float]]] = {w: {"all": [], "front": []} for w in ("before", "after", "unadapted")}
    label_err: list[float] = []
    scored: list[dict[str, Any]] = []
    for b in adapter.blocks:
        k = int(np.searchsorted(steps_t, b.t - 1e-9))  # the first step at or after the block (1 ns float slack)
        if k >= len(heard_truth):
            continue
        _, az, active = heard_truth[k]
        talkers = [a for a, on in zip(az, active) if on]
        err = [math.degrees(math.remainder(b.heard_azimuth_rad - a, 2 * math.pi)) for a in talkers]
        if not err or min(np.abs(err)) > HEARD_TALKER_DEG:
            continue
        i = int(np.argmin(np.abs(err)))
        front = abs(math.degrees(talkers[i])) <= FRONT_DEG
        base_err = math.degrees(math.remainder(b.unadapted_azimuth_rad - talkers[i], 2 * math.pi))
        pairs = [("before", err[i])] if b.t < fit_t else [("after", err[i]), ("unadapted", base_err)]
        for when, e in pairs:
            heard[when]["all"].append(e)
            if front:
                heard[when]["front"].append(e)
        scored.append({"t_s": round(b.t, 4), "error_deg": round(err[i], 4), "front": front})
        if b.kept:
            label_err.append(math.degrees(math.remainder(b.label_azimuth_rad - talkers[i], 2 * math.pi)))
    return {
        **adapter.summary(),
        "label_error": error_summary(label_err),
        "heard_before_first_fit": {w: error_summary(v) for w, v in heard["before"].items()},
        "heard_after_first_fit": {w: error_summary(v) for w, v in heard["after"].items()},
        "unadapted_after_first_fit": {w: error_summary(v) for w, v in heard["unadapted"].items()},
        "heard_blocks": scored,
    }


def _looked_at(d: StepDiagnostics) -> tuple[float, float]:
    """The step's commanded gaze, or its heading when nothing was commanded (the head stayed)."""
    return d.gaze if all(math.isfinite(a) for a in d.gaze) else d.heading


def _write_diagnostics(path: Path, diags: tuple[StepDiagnostics, ...]) -> None:
    fields = ["step", "t_s", "sensors", "information_gain", "exploration_span", "retained_span", "heading_pan_deg",
              "heading_tilt_deg", "gaze_pan_deg", "gaze_tilt_deg", "gaze_source", "rotation_theta_deg",
              "rotation_phi_deg", "n_vision", "n_audition", "n_inertial", "step_ms", "overhead_ms",
              "vision_ms", "audition_ms", "filter_ms"]
    with atomic_file(path, "w") as fh:
        w = csv.writer(fh)
        w.writerow(fields)
        for d in diags:
            nr = dict(d.n_readings)
            w.writerow([
                d.step, f"{d.t:.4f}", "+".join(d.sensors), f"{d.information_gain:.6g}", f"{d.span:.6g}",
                f"{d.retained_span:.6g}",
                f"{math.degrees(d.heading[0]):.3f}", f"{math.degrees(d.heading[1]):.3f}",
                f"{math.degrees(d.gaze[0]):.3f}", f"{math.degrees(d.gaze[1]):.3f}", d.gaze_source,
                f"{math.degrees(d.rotation[0]):.4f}", f"{math.degrees(d.rotation[1]):.4f}",
                nr.get("vision", 0), nr.get("audition", 0), nr.get("inertial", 0),
                f"{1e3 * d.timings.total_s:.3f}", f"{1e3 * d.timings.overhead_s:.3f}",
                f"{1e3 * d.timings.vision:.3f}", f"{1e3 * d.timings.audition:.3f}", f"{1e3 * d.timings.filter:.3f}",
            ])
