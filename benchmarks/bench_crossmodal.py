"""Vision teaches audition in the closed loop: the binaural model adapted to a head it was not calibrated on.

Run: ``python benchmarks/bench_crossmodal.py`` (``BVM_BENCH_QUICK=1``: one seed, 45 s).

The simulated robot hears through FABIAN's measured head-related impulse responses (TU Berlin's
head-and-torso simulator, never calibrated on: data/SOURCES.md), while its binaural model is the
one calibrated on the QU KEMAR head (the shipped model). ``single_speaker``, fused, 90 s per run,
the loop as it runs by default. The runs of each seed, the same seeds for all:

- **control**: the adapter collects the visual labels but never fits (``min_labels`` out of
  reach), so the loop hears through the model as calibrated: the baseline, measured in the
  same run of the benchmark;
- **adapted**: :class:`bvm.loop.CrossModalConfig` (first fit after 12 labelled blocks, then
  every 12) fitting the midline and the ITD scale (``adaptation=AdaptationConfig()``), the
  loop's default until audition10;
- **offset only**: the same, fitting the midline alone (``AdaptationConfig(n_itd_scales=1)``),
  a variant reported beside it, added after its first run; the loop's default since audition10
  (:data:`bvm.loop.crossmodal.LOOP_ADAPTATION`, chosen on the calibration head's runs);
- **scale by evidence**: the same, fitting the ITD scale only where the labels' marginal
  likelihood with it beats that of the midline alone (``AdaptationConfig(itd_scale_choice=
  "evidence")``, added in audition10);
- **label by angle**: the loop's default fit, its visual labels' blobs seeded at the ranged column
  nearest the heard direction in angle, not in depth (``CrossModalConfig(label_seed="angle")``,
  added in audition12 after the talker's other places showed the depth seed labelling a nearer
  object);
- **angle then depth**: the same, the label by angle and, where that blob is refused, by depth
  (``CrossModalConfig(label_seed="angle_then_depth")``, added in audition13: the angle seed alone
  labelled fewer blocks on the calibration head and in the rooms).

Scored against the simulator's ground truth (:func:`bvm.experiment.runner.crossmodal_scores`):
the visual labels' error, and the heard azimuth's error (median |heard - true|) and bias
(median of heard - true), for talkers within 30 deg of the front (where the labels come from)
and for all talker directions within 45 deg of what was heard; the control over its whole run,
the adapted run after its first fit; and the control over the same window as the fitted runs
(from the step its 12th label is kept on: the runs of a seed are one run until the first fit, so
this is their common start), and the fitted runs' own blocks after the fit heard through the
model as calibrated (``unadapted_after_first_fit``: paired, the same blocks; both added in a later
stop). Reference for the fitted midline: FABIAN's HRIRs' GCC-PHAT
ITDs cross zero at -3.1 deg (tests/test_audition_adaptation.py). The map's exploration span,
surface recall and precision (docs/experiments.md) show what the runs' maps did; once the model
changes, the runs hear other directions and their gaze paths part, so these are not paired.

Then the same control and adapted runs with the calibration head's own ears (QU KEMAR): what
adapting costs or buys where the model already fits the head (added after the FABIAN runs).
Then FABIAN again with the scene's 6 x 3 x 6 m room made reverberant, RT60 0.3 s
(``ExperimentConfig.room_rt60_s``, :mod:`bvm.sim.reverberation`; added in a later stop): the
labelled blocks then carry the room's reflections, which pulled the fitted ITD scale in on the
offline benchmark (docs/audition-benchmark.md, audition7); and the calibration head in that room,
where whatever the fit learns is the room's. Last, FABIAN in the same room at RT60 0.6 s, the
control, the loop's default fit (added in audition11: a second reverberation time) and, since
audition13, the two other label seeds. The
room runs last twice as long (see :data:`CONDITIONS`). Then FABIAN anechoic with the talker moved
to other places in the same scene (:data:`TALKER_PLACES`; added in audition12, after every other table:
one talker position could make the loop's figures the scene's, not the loop's), the control, the
loop's default and the two other label seeds. ``BVM_BENCH_XM_CONDITIONS=3,4`` runs two of those tables alone;
``BVM_BENCH_XM_MODES="scale by evidence"`` runs the control and the modes named (comma-separated).

Nothing was tuned on these runs: the adapter's options were set before the first run of this
benchmark, from the scenario's geometry (the talker's width, the camera's field of view). The two
label seeds besides the depth seed were built after seeing these tables (audition12, audition13),
so their rows are not held out with respect to that choice. The full
run takes about 4 hours on two cores (the room tables alone about 2 hours; the talker's places
15-25 minutes each, sharing the cores).
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

from bvm.audition import AdaptationConfig
from bvm.experiment import ExperimentConfig, ExperimentResult, run_experiment
from bvm.experiment.runner import error_summary
from bvm.loop import CrossModalConfig
from bvm.sim.scenario import default_scenario_path

QUICK = os.environ.get("BVM_BENCH_QUICK", "") not in ("", "0")
SEEDS = (0,) if QUICK else (0, 1, 2)
DURATION_S = 45.0 if QUICK else 90.0
#: The control: labels collected, never fitted.
NEVER = 10**9
MODES = {"control": CrossModalConfig(min_labels=NEVER, max_labels=NEVER),
         "adapted": CrossModalConfig(adaptation=AdaptationConfig()),
         "offset only": CrossModalConfig(adaptation=AdaptationConfig(n_itd_scales=1)),
         "scale by evidence": CrossModalConfig(adaptation=AdaptationConfig(itd_scale_choice="evidence")),
         "label by angle": CrossModalConfig(label_seed="angle"),
         "angle then depth": CrossModalConfig(label_seed="angle_then_depth")}


#: The robot's ears and room: FABIAN (a head the model was not calibrated on), anechoic; the
#: calibration head itself (what adapting costs or buys where the model already fits the head);
#: FABIAN in the scene's room made reverberant (added after the first two), and the calibration head there;
#: FABIAN in that room at RT60 0.6 s (audition11), the control, the loop's default and the other label seeds.
#: Per condition: ears, RT60 (s), run length (s), runs. The room's runs are twice as long: in 90 s
#: its seed-0 run labelled 11 blocks, one short of the first fit (the room refuses more blocks as
#: undetected, and the head looks at the talker less often).
#: The talker's other places in ``single_speaker``'s scene (azimuth deg, horizontal distance m; the
#: scenario's own is -41 deg, 1.7 m): ahead, beside the boxes; to the right, past the table's end;
#: far to the left, beside the chair. Each clears the scene's furniture and lies within the map's
#: reach (the paper grid's 2.5 m: a talker beyond it is never ranged, so never labelled).
TALKER_PLACES = ((0.0, 2.0), (45.0, 2.2), (-70.0, 1.5))
#: The runs of the later tables (RT60 0.6 s, the talker's places): the control, the loop's default and the label seeds.
_SEED_RUNS = ("control", "offset only", "label by angle", "angle then depth")
CONDITIONS = {"FABIAN": ("fabian", 0.0, DURATION_S, tuple(MODES), None),
              "QU KEMAR (calibration head)": ("qu_kemar_3m", 0.0, DURATION_S, tuple(MODES), None),
              "FABIAN, room RT60 0.3 s": ("fabian", 0.3, 2.0 * DURATION_S, tuple(MODES), None),
              "QU KEMAR (calibration head), room RT60 0.3 s": ("qu_kemar_3m", 0.3, 2.0 * DURATION_S, tuple(MODES),
                                                               None),
              "FABIAN, room RT60 0.6 s": ("fabian", 0.6, 2.0 * DURATION_S, _SEED_RUNS, None),
              **{f"FABIAN, the talker at {az:+g} deg, {d:g} m": ("fabian", 0.0, DURATION_S, _SEED_RUNS, (az, d))
                 for az, d in TALKER_PLACES}}
#: ``BVM_BENCH_XM_CONDITIONS``: a comma-separated subset of the table numbers (1-based), e.g. "3".
_PICK = os.environ.get("BVM_BENCH_XM_CONDITIONS", "")
#: ``BVM_BENCH_XM_MODES``: the runs besides the control, comma-separated names of :data:`MODES` (all when empty).
_PICK_MODES = tuple(m.strip() for m in os.environ.get("BVM_BENCH_XM_MODES", "").split(",") if m.strip())


def _talker_moved(azimuth_deg: float, distance_m: float, root: Path) -> str:
    """``single_speaker`` with its talker at another place (a TOML file written under ``root``)."""
    text = default_scenario_path("single_speaker").read_text()
    old = "azimuth_deg = -41.0\ndistance_m = 1.7\n"
    if text.count(old) != 1:
        raise SystemExit("scenarios/single_speaker.toml no longer places its talker as this benchmark expects")
    path = root / f"single_speaker_talker_{azimuth_deg:+g}_{distance_m:g}.toml"
    path.write_text(text.replace(old, f"azimuth_deg = {azimuth_deg!r}\ndistance_m = {distance_m!r}\n"))
    return str(path)


def _run(ears: str, rt60_s: float, duration_s: float, mode: str, seed: int, root: Path,
         scenario: str = "single_speaker") -> ExperimentResult:
    cfg = ExperimentConfig(scenario=scenario, duration_s=duration_s, seed=seed, ears_hrtf=ears,
                           audition_head="qu_kemar_3m", room_rt60_s=rt60_s, crossmodal=MODES[mode],
                           snapshot_times_s=())
    res = run_experiment(cfg, root / f"{Path(scenario).stem}_{ears}_{rt60_s}_{mode}_{seed}".replace(" ", "_"),
                         figures=False)
    if res.interrupted:  # a part-run would enter the table as if whole
        raise SystemExit(f"the {mode} run of seed {seed} was interrupted ({res.interrupted_by}): no table")
    return res


def _first_fit_time(res: ExperimentResult) -> float:
    """When the fitted runs of the same seed fit first: the step in which the control's kept labels
    reach ``min_labels`` (until then the runs are the same run). Infinite when they never do."""
    n = 0
    for d in res.diagnostics:
        n += d.audio_labels
        if n >= MODES["adapted"].min_labels:
            return d.t
    return float("inf")


def _window(blocks: list[dict], t0: float) -> dict[str, dict]:
    """Heard error summaries of the scored blocks at or after ``t0`` (s), as ``crossmodal_scores`` gives them."""
    late = [b for b in blocks if b["t_s"] >= t0]
    return {"all": error_summary([b["error_deg"] for b in late]),
            "front": error_summary([b["error_deg"] for b in late if b["front"]])}


def _means(rows: list[tuple], column: int, mode: str, part: str) -> tuple[float, float]:
    """Mean over the seeds of ``mode``'s rows of the heard error and of the bias in ``rows[column][part]``."""
    got = [r[column][part] for r in rows if r[1] == mode and r[column][part]["n"]]
    if not got:
        return float("nan"), float("nan")
    return float(np.mean([g["median_abs_deg"] for g in got])), float(np.mean([g["bias_deg"] for g in got]))


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None else format(x, spec)


def main() -> None:
    t0 = time.perf_counter()
    picked = {int(v) for v in _PICK.split(",") if v.strip()} or set(range(1, len(CONDITIONS) + 1))
    unknown = set(_PICK_MODES) - set(MODES)
    if unknown:
        raise SystemExit(f"BVM_BENCH_XM_MODES names unknown runs {sorted(unknown)}; allowed: {list(MODES)}")
    for i, (head, (ears, rt60_s, duration_s, modes, place)) in enumerate(CONDITIONS.items(), start=1):
        if i in picked:
            _table(head, ears, rt60_s, duration_s,
                   tuple(m for m in modes if m == "control" or not _PICK_MODES or m in _PICK_MODES), place)
    print(f"({(time.perf_counter() - t0) / 60:.1f} min)")


def _table(head: str, ears: str, rt60_s: float, duration_s: float, modes: tuple[str, ...],
           place: tuple[float, float] | None = None) -> None:
    """One table: every seed's runs of ``modes``; ``place`` (azimuth deg, distance m) moves the talker."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        scenario = "single_speaker" if place is None else _talker_moved(*place, Path(tmp))
        for seed in SEEDS:
            for mode in modes:
                res = _run(ears, rt60_s, duration_s, mode, seed, Path(tmp), scenario)
                m = res.metrics
                a = m["audition_adaptation"]
                if mode == "control":
                    # the whole run, and the fitted runs' window (after their first fit) of the same run
                    t_fit = _first_fit_time(res)
                    heard, same = a["heard_before_first_fit"], _window(a["heard_blocks"], t_fit)
                else:  # and the same blocks heard through the model as calibrated: the paired comparison
                    heard, same = a["heard_after_first_fit"], a["unadapted_after_first_fit"]
                fit = a["fits"][-1] if a["fits"] else None
                rows.append((seed, mode, a, heard, same, fit, m["exploration_span_final"],
                             m["occupancy_scores"]["surface_recall"], m["occupancy_scores"]["precision"]))
    print(f"\n{head} ears, QU KEMAR model, single_speaker fused, {duration_s:g} s x {len(SEEDS)} seeds")
    print("| seed | run | detected / visual labels / labelled | label error median / bias (deg) | fits "
          "| last midline (deg) / ITD scale (log evidence ratio, nats) | front: heard error / bias (n) | all: heard error / bias (n) "
          "| control: in the fitted runs' window; fitted: the same blocks unadapted; front / all (n) "
          "| map: span / surface recall / precision |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    for seed, mode, a, heard, same, fit, span, recall, precision in rows:
        f, al, le = heard["front"], heard["all"], a["label_error"]
        win = ("-" if same is None else f"{_fmt(same['front']['median_abs_deg'])} / "
               f"{_fmt(same['all']['median_abs_deg'])} ({same['front']['n']} / {same['all']['n']})")
        print(f"| {seed} | {mode} | {a['n_blocks']} / {a['n_visual_labels']} / {a['n_labelled']} "
              f"| {_fmt(le['median_abs_deg'])} / {_fmt(le['bias_deg'])} "
              f"| {len(a['fits'])} | {_fmt(fit['offset_deg'] if fit else None)} / "
              f"{_fmt(fit['itd_scale'] if fit else None, '.3f')} "
              f"({_fmt(fit['log_evidence_ratio_nats'] if fit else None, '+.2f')}) "
              f"| {_fmt(f['median_abs_deg'])} / {_fmt(f['bias_deg'], '+.2f')} ({f['n']}) "
              f"| {_fmt(al['median_abs_deg'])} / {_fmt(al['bias_deg'], '+.2f')} ({al['n']}) "
              f"| {win} | {span:.3f} / {recall:.3f} / {precision:.3f} |")
    means = {}
    for mode in modes:
        for part in ("front", "all"):
            means[mode, part], bias = _means(rows, 3, mode, part)
            print(f"{mode}, {part}: mean over seeds of the heard error {means[mode, part]:.2f} deg, "
                  f"of the bias {bias:+.2f} deg")
    for mode in modes:
        for part in ("front", "all"):
            means[mode, "paired", part], bias = _means(rows, 4, mode, part)
            what = "control in the fitted runs' window" if mode == "control" else f"{mode}, its blocks unadapted"
            print(f"{what}, {part}: mean heard error {means[mode, 'paired', part]:.2f} deg, bias {bias:+.2f} deg")
    for mode in modes[1:]:
        c, p = ("control", "paired"), (mode, "paired")
        print(f"ratio {mode} / control, heard error: front {means[mode, 'front'] / means['control', 'front']:.2f}, "
              f"all {means[mode, 'all'] / means['control', 'all']:.2f}; against the control in the same window: "
              f"front {means[mode, 'front'] / means[(*c, 'front')]:.2f}, all {means[mode, 'all'] / means[(*c, 'all')]:.2f}; "
              f"paired (the same blocks unadapted): front {means[mode, 'front'] / means[(*p, 'front')]:.2f}, "
              f"all {means[mode, 'all'] / means[(*p, 'all')]:.2f}")
    fits = [f for r in rows if r[1] != "control" for f in r[2]["fits"]]
    if fits:
        print(f"fit wall time: median {np.median([f['fit_s'] for f in fits]):.2f} s, "
              f"max {max(f['fit_s'] for f in fits):.2f} s over {len(fits)} fits")


if __name__ == "__main__":
    main()
