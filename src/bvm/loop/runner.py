"""The perception-action loop: a constant-rate BVM fed by buffered sensors, driving the gaze.

One step ``k`` (due at ``t_k = t0 + k / rate_hz`` on the loop clock; ``t0`` is the clock
time of the first step), in this order:

1. *poll*: drain every source into its modality's buffer; take the readings stamped in
   ``]t_k - max_age_s, t_k]`` (older ones are dropped as stale, later ones wait for a later
   step). A modality with nothing due is skipped: the loop never waits for a sensor.
   Switched-off modalities are drained and discarded.
2. *rotate*: with ``egomotion`` on and inertial samples due, ``Egomotion.increment`` gives
   ``(d_theta, d_phi)`` and the map is rotated (``BVM.rotate``, section II-B.2) before the
   prediction.
3. *vision*, *audition* (the sensor front ends): each due reading becomes a likelihood
   (:class:`~bvm.loop.interfaces.LikelihoodFrame` as is, raw frames through the sensor
   model with the reading's ``R_EH`` or the head pose at the step; with
   ``occlusion_prior="map"`` the vision model also gets the map's current occupancy as the
   prior of the cells along each ray); with ``fuse="latest"``
   only a modality's newest reading is used. The newest auditory frame also gives the
   direction of interest (the MAP of ``P(S_C = 1 | Z, C)``).
4. *filter*: prediction (eq. 5) then update with the product of the likelihoods (eqs.
   6-8), vision readings first, then audition, each in time order: ``BVM.step(*L)`` (one
   fused pass, the same as ``predict(); update(*L)``), or ``BVM.predict()`` alone when
   nothing is due. The same pass gives the new state's entropy (eq. 12) and the
   information gain: the mean KL divergence over the changed cells between the new state
   and the state before the prediction (after the rotation, which relabels cells and adds
   no information), as :func:`bvm.exploration.information_gain`. One pass matters: the
   two states (36 MB on the paper grid) are read from memory once, not twice.
   With ``explain_away="vision"`` the surfaces the step's vision frames range then explain
   audition's evidence away from the other cells of their directions (their occupancy revised,
   :mod:`bvm.loop.evidence`), whose entropy is recomputed and whose change enters the gain.
5. *span*: :class:`bvm.exploration.ExplorationSpan` marks the directions the likelihoods inform
   (the accumulated span) and measures the retained span of the new state (the directions
   the map is still sure about).
6. *gradient*, *policy*: eq. 13 (``bvm.filter``) and :func:`bvm.exploration.choose_gaze`
   from the head pose at the step, then :func:`bvm.loop.attention.arbitrate` with the
   auditory interest and, with ``LoopConfig.verify_heard``, the direction audition has raised
   most that no camera frame has covered (:meth:`bvm.loop.evidence.AuditoryLedger.unseen_heard`).
7. *command*: ``Head.command(pan, tilt)``.

:meth:`PerceptionLoop.run` sleeps until each step's due time, so steps are evenly spaced
whatever the sensors do; a step that starts late (the previous one overran) runs at once
and still covers the readings up to its own ``t_k``, so the map's time step stays
``1 / rate_hz``. Everything the loop carries between steps is in plain sight: the map,
the buffers, the span mask, the attention memory and the step counter.

Limitation: a reading is fused in the map frame of its step, after that step's rotation;
while the base turns, a frame captured ``dt`` before its step is misregistered by the
base's rotation over ``dt`` (e.g. 60 deg/s x 50 ms = 3 deg). Joint (pan/tilt) motion is
registered exactly when a reading carries its capture-time ``R_EH``; without one the head
pose at the step is used.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from bvm import filter as bof
from bvm.exploration import ExplorationConfig, ExplorationSpan, choose_gaze, reachable_columns
from bvm.grid import GridSpec
from bvm.loop.attention import AttentionMemory, arbitrate, auditory_interest
from bvm.loop.config import LoopConfig
from bvm.loop.diagnostics import RunResult, StageTimings, StepDiagnostics
from bvm.loop.evidence import AuditoryLedger, frame_findings
from bvm.loop.interfaces import (
    AudioSource,
    AuditionModel,
    AuditoryInterest,
    BinauralFrame,
    Clock,
    Egomotion,
    Head,
    HeadPose,
    InertialSource,
    LikelihoodFrame,
    StereoFrame,
    VisionModel,
    VisionSource,
)
from bvm.loop.timing import MeasurementBuffer, MonotonicClock

if TYPE_CHECKING:
    from bvm.loop.crossmodal import CrossModalAdapter

__all__ = ["PerceptionLoop", "OccupancyMap"]


@runtime_checkable
class OccupancyMap(Protocol):
    """What the loop needs of the map (``bvm.map.BVM`` provides it).

    ``step(*likelihoods)`` is ``predict()`` then ``update(*likelihoods)`` (fused). Both
    ``step`` and ``predict`` take ``information_gain=True, entropy_out=H``: they write the
    new state's entropy (eq. 12) into ``H`` and return diagnostics whose
    ``information_gain`` is the mean KL over the changed cells between the new state and
    the state before the prediction. ``rotate`` returns the whole-cell index shifts it applied
    ``(d_theta, d_phi)`` (:meth:`bvm.map.BVM.rotate`); ``revise_occupancy`` sets the occupancy of a
    few flat cell indices, keeping their velocity beliefs, and returns the change of their summed
    KL from the state before the prediction (:meth:`bvm.map.BVM.revise_occupancy`).
    """

    spec: GridSpec

    @property
    def state(self) -> NDArray[np.float32]: ...

    def predict(self, *, information_gain: bool = ..., entropy_out: NDArray[np.float32] | None = ...) -> Any: ...

    def step(
        self, *likelihoods: NDArray[np.float32], information_gain: bool = ...,
        entropy_out: NDArray[np.float32] | None = ...,
    ) -> Any: ...

    def rotate(self, d_theta: float, d_phi: float) -> tuple[int, int]: ...

    def revise_occupancy(self, cells: NDArray[np.intp], occupancy: NDArray[np.floating]) -> float: ...


_STILL_HEAD = HeadPose(0.0, 0.0)


class PerceptionLoop:
    """Runs a BVM at a constant rate from buffered sensors and chooses the next gaze.

    Parameters
    ----------
    spec : GridSpec
        The map's grid (must equal ``map.spec``).
    config : LoopConfig
    map : OccupancyMap
        The map, e.g. ``bvm.map.BVM(spec)``; the loop mutates it in place.
    vision, audition, inertial : sources, optional
        Missing sources are simply never polled.
    vision_model, audition_model : sensor models, optional
        Needed only for raw frames (:class:`StereoFrame`, :class:`BinauralFrame`).
    egomotion : Egomotion, optional
        Turns inertial samples into map rotation increments.
    head : Head, optional
        Read for the pose and commanded with the gaze; without one the head is taken as
        still at pan = tilt = 0 and nothing is commanded.
    clock : Clock, optional
        Defaults to :class:`~bvm.loop.timing.MonotonicClock`.
    exploration : ExplorationConfig, optional
    audition_adapter : bvm.loop.crossmodal.CrossModalAdapter, optional
        Labels detected blocks with vision's findings and refits the binaural model to the head
        it runs on; the loop then hears through ``audition_adapter.model`` (which replaces
        ``audition_model``). Needs raw :class:`BinauralFrame` readings.
    """

    def __init__(
        self,
        spec: GridSpec,
        *,
        config: LoopConfig | None = None,
        map: OccupancyMap,
        vision: VisionSource | None = None,
        audition: AudioSource | None = None,
        inertial: InertialSource | None = None,
        vision_model: VisionModel | None = None,
        audition_model: AuditionModel | None = None,
        egomotion: Egomotion | None = None,
        head: Head | None = None,
        clock: Clock | None = None,
        exploration: ExplorationConfig | None = None,
        audition_adapter: CrossModalAdapter | None = None,
    ) -> None:
        if not isinstance(spec, GridSpec):
            raise TypeError(f"spec must be a GridSpec, got {type(spec).__name__}")
        for name, obj, proto in (
            ("map", map, OccupancyMap), ("vision", vision, VisionSource), ("audition", audition, AudioSource),
            ("inertial", inertial, InertialSource), ("vision_model", vision_model, VisionModel),
            ("audition_model", audition_model, AuditionModel), ("egomotion", egomotion, Egomotion),
            ("head", head, Head), ("clock", clock, Clock),
        ):
            if obj is not None and not isinstance(obj, proto):
                raise TypeError(
                    f"{name} ({type(obj).__name__}) does not implement the bvm.loop.{proto.__name__} protocol "
                    "(see bvm.loop.interfaces for the methods it must have)"
                )
        if map.spec != spec:
            raise ValueError(f"map.spec {map.spec} differs from the loop's spec {spec}")
        self.spec = spec
        self.config = LoopConfig() if config is None else config
        self.exploration = ExplorationConfig() if exploration is None else exploration
        self.map = map
        self.vision, self.audition, self.inertial = vision, audition, inertial
        self.vision_model, self.audition_model = vision_model, audition_model
        self.adapter = audition_adapter
        self._last_frame: tuple[float, tuple[NDArray[np.intp], NDArray[np.bool_]]] | None = None
        if audition_adapter is not None:
            if audition_adapter.spec != spec:
                raise ValueError(f"audition_adapter.spec {audition_adapter.spec} differs from the loop's spec {spec}")
            self.audition_model = audition_adapter.model
        self.egomotion = egomotion
        if self.config.egomotion and inertial is not None and egomotion is None:
            raise ValueError("an inertial source needs an egomotion model (or LoopConfig(egomotion=False))")
        self.head = head
        self.clock: Clock = MonotonicClock() if clock is None else clock
        age = self.config.max_age_s
        self.buffers: dict[str, MeasurementBuffer[Any]] = {
            "vision": MeasurementBuffer(max_age_s=age),
            "audition": MeasurementBuffer(max_age_s=age),
            "inertial": MeasurementBuffer(max_age_s=age),
        }
        self.span = ExplorationSpan(spec, config=self.exploration)
        self.memory = AttentionMemory()
        self.diagnostics: list[StepDiagnostics] = []
        self.t0: float | None = None
        self._step_occupancy: NDArray[np.float32] | None = None
        self._reachable = reachable_columns(spec, self.exploration)
        # audition's evidence per cell, for vision's ranging to explain away (bvm.loop.evidence)
        explains = self.config.explain_away == "vision" and set(self.config.modalities) == {"vision", "audition"}
        self.ledger = AuditoryLedger(spec.shape) if explains else None
        self._H = np.empty(spec.shape, dtype=np.float32)
        self._grad = np.empty((3, *spec.shape), dtype=np.float32)

    # ------------------------------------------------------------------ helpers
    def _due(self, name: str, source: Any, t_k: float, enabled: bool) -> tuple[list[Any], int]:
        if source is None:
            return [], 0
        readings = source.poll()
        if not enabled:
            return [], 0
        self.buffers[name].push(readings)
        return self.buffers[name].take(t_k)

    def _occupancy(self) -> NDArray[np.float32]:
        """The map's P(O=1) before this step's update (computed once per step)."""
        if self._step_occupancy is None:
            self._step_occupancy = bof.occupancy(self.map.state)
        return self._step_occupancy

    def _likelihoods(
        self, name: str, frames: list[Any], pose: HeadPose
    ) -> tuple[list[NDArray[np.float32]], AuditoryInterest | None]:
        if self.config.fuse == "latest":
            frames = frames[-1:]
        liks: list[NDArray[np.float32]] = []
        interest: AuditoryInterest | None = None
        for i, fr in enumerate(frames):
            newest = i == len(frames) - 1
            if isinstance(fr, LikelihoodFrame):
                liks.append(fr.likelihood)
                if newest:
                    interest = fr.interest
                continue
            R = pose.R_EH if fr.R_EH is None else fr.R_EH
            if name == "vision" and isinstance(fr, StereoFrame):
                if self.vision_model is None:
                    raise ValueError("raw StereoFrame readings need a vision_model")
                occupancy = self._occupancy() if self.config.occlusion_prior == "map" else None
                liks.append(self.vision_model.likelihood(fr.disparity, fr.confidence, R_EH=R, occupancy=occupancy))
            elif name == "audition" and isinstance(fr, BinauralFrame):
                if self.audition_model is None:
                    raise ValueError("raw BinauralFrame readings need an audition_model")
                liks.append(self.audition_model.likelihood(fr.cues, self.spec, R_EH=R))
                if newest and self.config.gaze == "explore":
                    est = self.audition_model.source_posterior(fr.cues, self.spec, R_EH=R)
                    interest = auditory_interest(est, t=fr.t)
            else:
                raise TypeError(f"{name} source returned a {type(fr).__name__}, which it cannot carry")
        return liks, interest

    def _teach(self, frames: list[Any], vis: list[Any], vis_liks: list[NDArray[np.float32]], pose: HeadPose) -> int:
        """Give the adapter this step's detected blocks with what its vision frames (``vis``, their
        likelihoods ``vis_liks``) ranged; returns the blocks it kept as labelled."""
        assert self.adapter is not None
        if vis_liks:  # the newest frame of the step (last in both lists), kept for the next steps' blocks
            self._last_frame = (float(vis[-1].t), frame_findings(vis_liks[-1]))
        kept = 0
        for fr in frames:
            if isinstance(fr, BinauralFrame):
                recent = (self._last_frame is not None
                          and abs(fr.t - self._last_frame[0]) <= self.adapter.config.max_frame_age_s)
                rec = self.adapter.observe(fr.t, fr.cues, self._last_frame[1] if recent else None,
                                           pose.R_EH if fr.R_EH is None else fr.R_EH)
                kept += rec is not None and rec.kept
        return kept

    def _columns_within(self, theta: float, phi: float, radius_deg: float) -> NDArray[np.bool_]:
        """Columns ``(n_theta, n_phi)`` whose centre lies within ``radius_deg`` (great circle) of a direction."""
        th, ph = np.meshgrid(self.spec.theta_centers, self.spec.phi_centers, indexing="ij")
        cos_angle = np.cos(ph) * math.cos(phi) * np.cos(th - theta) + np.sin(ph) * math.sin(phi)
        return cos_angle >= math.cos(math.radians(radius_deg))

    def _unseen_heard(self, t: float) -> AuditoryInterest | None:
        """The only-heard direction to verify (``LoopConfig.verify_heard``), when a gaze shift is free."""
        cfg = self.config
        if cfg.verify_heard == "off" or self.ledger is None or not cfg.entropy_policy_on:
            return None
        if self.memory.hold is not None and t < self.memory.hold[0]:
            return None
        found = self.ledger.unseen_heard(cfg.verify_min_log_ratio)
        if found is None:
            return None
        j, k, a = found
        return AuditoryInterest(theta=float(self.spec.theta_centers[j]), phi=float(self.spec.phi_centers[k]),
                                probability=1.0 / (1.0 + math.exp(-a)), t=t)  # the raise as a probability

    # --------------------------------------------------------------------- step
    def step(self) -> StepDiagnostics:
        """Run one step now (no waiting); returns and records its diagnostics."""
        cfg = self.config
        k = len(self.diagnostics)
        started = self.clock.now()
        if self.t0 is None:
            self.t0 = started
        t_k = self.t0 + k * cfg.period_s
        tm: dict[str, float] = {}
        c0 = time.perf_counter()

        self._step_occupancy = None
        pose = self.head.pose() if self.head is not None else _STILL_HEAD
        vis, vis_stale = self._due("vision", self.vision, t_k, "vision" in cfg.modalities)
        aud, aud_stale = self._due("audition", self.audition, t_k, "audition" in cfg.modalities)
        imu, imu_stale = self._due("inertial", self.inertial, t_k, cfg.egomotion)
        c1 = time.perf_counter()
        tm["poll"] = c1 - c0

        rotation = (0.0, 0.0)
        if imu and self.egomotion is not None:
            d_theta, d_phi = self.egomotion.increment(imu, R_EH=pose.R_EH)
            rotation = (float(d_theta), float(d_phi))
            if rotation != (0.0, 0.0):
                shifts = self.map.rotate(*rotation)
                if shifts != (0, 0):  # the held frame's findings are in the map's indices before the shift
                    self._last_frame = None
                if self.ledger is not None:
                    self.ledger.shift(*shifts, theta_wraps=self.spec.theta_wraps)
        c2 = time.perf_counter()
        tm["rotate"] = c2 - c1

        vis_liks, _ = self._likelihoods("vision", vis, pose)
        c3 = time.perf_counter()
        tm["vision"] = c3 - c2
        n_labels = self._teach(aud, vis, vis_liks, pose) if self.adapter is not None else 0
        aud_liks, interest = self._likelihoods("audition", aud, pose)
        refit = self.adapter is not None and self.adapter.refit_due()
        if refit:  # heard through from the next step on (bvm.loop.crossmodal)
            assert self.adapter is not None
            self.adapter.refit(t_k)
            self.audition_model = self.adapter.model
        c4 = time.perf_counter()
        if self.ledger is not None:  # what vision found explains part of what is heard
            aud_liks = self.ledger.explain(aud_liks)
        tm["audition"] = c4 - c3

        # Prediction (eq. 5) and update with the product of the likelihoods (eqs. 6-8), fused,
        # with the new state's entropy (eq. 12) and the information gain from the same pass.
        liks = vis_liks + aud_liks
        if liks:
            filtered = self.map.step(*liks, information_gain=True, entropy_out=self._H)
        else:
            filtered = self.map.predict(information_gain=True, entropy_out=self._H)
        n_retracted = 0
        gain = float(filtered.information_gain)
        if self.ledger is not None and vis_liks:
            # vision's ranged surfaces explain audition's evidence away (bvm.loop.evidence): the
            # cells concerned fall to the log-odds l - r, and their entropy is computed anew
            cells, p = self.ledger.take_back(vis_liks, self.map.state)
            if cells.size:
                d_kl = self.map.revise_occupancy(cells, p)
                self._H.reshape(-1)[cells] = bof.entropy_at(self.map.state, cells)
                n_retracted = int(cells.size)
                if filtered.n_changed_cells:  # the step's gain includes the revision (same cells changed)
                    gain += d_kl / filtered.n_changed_cells
        c5 = time.perf_counter()
        tm["filter"] = c5 - c4

        span = self.span.observe(*liks)
        retained = self.span.retained(self.map.state)
        c6 = time.perf_counter()
        tm["span"] = c6 - c5

        # Eq. 13 and the gaze policy (skipped when the entropy policy is off: gaze fixed or audition alone).
        target = None
        c7 = c6
        if cfg.entropy_policy_on:
            grad = bof.entropy_gradient(self._H, self.spec, out=self._grad)
            c7 = time.perf_counter()
            target = choose_gaze(
                grad, self.spec, heading=(pose.pan, pose.tilt), config=self.exploration, reachable=self._reachable,
                visited=self.memory.visited(),
            )
        tm["gradient"] = c7 - c6
        decision, self.memory = arbitrate(
            target, interest, t=t_k, memory=self.memory, config=cfg, exploration=self.exploration,
            heading=(pose.pan, pose.tilt), unseen=self._unseen_heard(t_k),
        )
        c8 = time.perf_counter()
        tm["policy"] = c8 - c7
        if decision.source == "verify" and self.ledger is not None:  # verified once, then left to vision
            self.ledger.mark_looked_at(self._columns_within(decision.pan, decision.tilt, cfg.inhibition_deg))
        if self.head is not None and decision.source != "none":
            self.head.command(decision.pan, decision.tilt)
        tm["command"] = time.perf_counter() - c8

        sensors = tuple(n for n, lk in (("vision", vis_liks), ("audition", aud_liks)) if lk)
        if rotation != (0.0, 0.0):
            sensors += ("inertial",)
        diag = StepDiagnostics(
            step=k,
            t=t_k,
            started=started,
            sensors=sensors,
            n_readings=(("vision", len(vis)), ("audition", len(aud)), ("inertial", len(imu))),
            n_stale=(("vision", vis_stale), ("audition", aud_stale), ("inertial", imu_stale)),
            rotation=rotation,
            information_gain=gain,
            span=span,
            retained_span=retained,
            heading=(pose.pan, pose.tilt),
            gaze=(decision.pan, decision.tilt),
            gaze_source=decision.source,
            target_index=target.index if target is not None else (-1, -1, -1),
            timings=StageTimings(**tm),
            retracted_cells=n_retracted,
            audio_labels=n_labels,
            audio_refit=refit,
        )
        self.diagnostics.append(diag)
        return diag

    # ---------------------------------------------------------------------- run
    def next_due(self) -> float | None:
        """Loop-clock time at which the next step is due (None before the first step)."""
        if self.t0 is None:
            return None
        return self.t0 + len(self.diagnostics) * self.config.period_s

    def run(
        self,
        n_steps: int | None = None,
        *,
        duration_s: float | None = None,
        progress: Callable[[StepDiagnostics], None] | None = None,
    ) -> RunResult:
        """Run ``n_steps`` steps, or ``round(duration_s * rate_hz)`` steps, at the loop's rate.

        Before each step the loop sleeps (``Clock.sleep``) until the step is due; a late step
        runs at once. ``progress`` is called with each step's diagnostics. On Ctrl-C
        (KeyboardInterrupt) the run stops and returns what it has, with ``interrupted=True``:
        the map keeps the state after its last completed stage, the diagnostics every
        completed step (also in ``self.diagnostics``); nothing is rolled back or lost.
        """
        if (n_steps is None) == (duration_s is None):
            raise ValueError("give exactly one of n_steps or duration_s")
        if n_steps is None:
            assert duration_s is not None
            if not (math.isfinite(duration_s) and duration_s >= 0):
                raise ValueError(f"duration_s must be a finite number of seconds >= 0, got {duration_s}")
            n_steps = int(round(duration_s * self.config.rate_hz))
        if isinstance(n_steps, bool) or not isinstance(n_steps, (int, np.integer)) or n_steps < 0:
            raise ValueError(f"n_steps must be an integer >= 0, got {n_steps!r}")
        first = len(self.diagnostics)
        interrupted = False
        try:
            for _ in range(int(n_steps)):
                due = self.next_due()
                if due is not None:
                    wait = due - self.clock.now()
                    if wait > 0:
                        self.clock.sleep(wait)
                diag = self.step()
                if progress is not None:
                    progress(diag)
        except KeyboardInterrupt:
            interrupted = True
        return RunResult(diagnostics=tuple(self.diagnostics[first:]), interrupted=interrupted)

    def config_dict(self) -> dict[str, Any]:
        """The configs that define a run, for ``config.json``."""
        return {"grid": self.spec.to_dict(), "loop": self.config.to_dict(), "exploration": self.exploration.to_dict()}
