"""``AuditionConfig``: every option of the binaural front end and sensor model, defined once."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from bvm._config_io import checked_kwargs

__all__ = ["AuditionConfig", "ITD_METHODS", "NO_SOURCE_DENSITIES", "ITD_CELLS"]

#: Allowed ``AuditionConfig.itd_method`` values.
ITD_METHODS = ("gcc_phat", "summary")
#: Allowed values of ``AuditionConfig.no_source_density``.
NO_SOURCE_DENSITIES = ("mixture", "broad")
#: Which time-frequency cells the GCC-PHAT block ITD sums (``AuditionConfig.itd_cells``).
ITD_CELLS = ("selected", "loud")


@dataclass(frozen=True)
class AuditionConfig:
    """Options of the cochlear unit, the binaural unit and the Bayesian binaural model.

    Cochlear unit (gammatone filterbank, SciPy's design; inner hair cells)
        ``fs_hz``: internal processing rate; input at another rate is resampled to it
        (``scipy.signal.resample_poly``). ``n_bands`` centre frequencies ERB-spaced on
        ``[f_min_hz, f_max_hz]``. ``ihc_lowpass_hz`` / ``ihc_highpass_hz``: the hair-cell
        stage is half-wave rectification then a band-pass (a low-pass at ``ihc_lowpass_hz``
        keeping fine structure below it and the envelope above, and a DC blocker at
        ``ihc_highpass_hz`` so the correlation sees no rectification offset).
    Binaural unit (Faller & Merimaa 2004)
        ``window_s``: time constant of the exponential window of the running cross-correlation.
        ``hop_s``: cue frame spacing.
        ``max_itd_s``: lag range searched (the head's physical range). ``itd_method``: the block
        ITD is ``"gcc_phat"``, the GCC-PHAT over the selected time-frequency cells
        (:mod:`bvm.audition.gcc`), or ``"summary"``, the peak of the summed correlation functions
        of the selected cues (Faller & Merimaa). ``itd_cells``: the cells the GCC-PHAT ITD sums,
        ``"selected"`` (default: the coherence-selected cells, as the ILDs) or ``"loud"`` (every
        in-band bin of every frame above the detection thresholds: the block ITD
        ``argmax_tau sum_{loud frames k} sum_f PHAT_k(f) e^{2 pi i f tau}``, which in reverberation
        keeps the cells that coherence selection drops). ``ild_onset_db``: when > 0, a band's
        ILD sums only its selected cells at an onset, where the band power ``P = p_L + p_R``
        rose by at least this much since the frame before, ``P_k >= 10^(ild_onset_db / 10) P_{k-1}``
        (the direct sound, before the room's reflections build up: a precedence weighting);
        a band without such a cell keeps all its selected cells. 0 (default): every selected
        cell. ``coherence_c0``: cues
        with interaural coherence below it are discarded. ``warmup_s``: the start of a block
        where the filters settle, ignored.
    Detection
        ``detection_level_dbfs``: a frame quieter than this (RMS, dB re full scale 1.0) holds no
        sound. ``min_cues``: fewer selected time-frequency cues than this in a block -> no
        detection. ``noise_floor_margin_db``: a frame also has to exceed the tracked background
        level (:func:`bvm.audition.binaural.track_noise_floor`, the median frame level, falling at
        once and rising by at most ``noise_floor_rise_db_per_s``) by this margin;
        ``min_active_frames``: fewer frames above both thresholds -> silence (a click is not a
        source). ``max_clipped_fraction``: a block whose peak magnitude is held by more than this
        share of its samples (a flat top, at whatever level it was clipped) is clipped -> no
        detection.
    Sensor model (Fig. 6)
        ``ild_range_db``: the broad (S = 0) ILD distribution is uniform on +-this; the broad ITD
        one uniform on +-``max_itd_s``. ``itd_sd_floor_s``, ``ild_sd_floor_db``: smallest
        calibrated standard deviations. ``max_log_ratio``: cap of log P(Z|S=1)/P(Z|S=0) handed
        to the map (32 bands taken as independent overstate the evidence; the cap keeps the
        map's state away from 0 and 1). ``floor_at_broad``: when True the S = 1 cue density is
        ``max(normal, broad)`` (a sound source in a cell may be silent or masked now, so a
        measurement never speaks against an occupant: the map elsewhere keeps what silence
        leaves, the paper's Fig. 11b); False is Fig. 6 read literally.
        ``no_source_density``: the cue density ``P(Z | S_C = 0)`` of question 1 for a cell
        without a source when a sound was detected. ``"mixture"`` (default): the sound came from
        some other place, ``M(Z) = sum_x P(x) N_x(Z)`` over the table's entries ``x`` (uniform
        ``P(x)``), so that ``P(Z|O=1) / P(Z|O=0) = 0.5 + 0.5 P(X = C | Z) / P(X = C)``: question
        2's posterior feeds question 1 and only the directions the cues favour over the others
        are raised. ``"broad"``: the uniform broad densities (Fig. 6 as printed), under which
        every direction whose normal beats a uniform density is raised, wedges tens of degrees
        wide.
        ``elevation_margin_deg``: cells whose head-frame elevation lies farther than this
        outside the calibrated elevations get the uninformative ratio 1 (a horizontal-only
        calibration says nothing about sounds far above or below the horizon, and its
        wedges would otherwise converge on the poles).
        ``neck_elevation_limit_deg``: cells more than this above or below the map's (the neck
        frame's) horizontal plane get the ratio 1 too, whatever the head's tilt: a calibration
        with no elevation cue cannot place a sound in elevation, and the sources it is for
        (talkers, objects near the head's height) lie near that plane; with the head tilted up,
        the head-frame margin alone lets each block raise whole columns up to the ceiling. 90 =
        no limit (degrees, in [0, 90]).
        ``max_itd_misfit_sd``: a detected block whose ITD lies more than this many standard
        deviations from the ITD of the table entry its cues favour (its MAP, where the ILDs may
        outvote the ITD) is explained by no single direction, typically two sources at once,
        and informs nothing: both questions answer "no detection"
        (:meth:`bvm.audition.BinauralSensorModel.itd_misfit_sd`). None (default): no such test.
    """

    fs_hz: float = 16000.0
    n_bands: int = 32
    f_min_hz: float = 100.0
    f_max_hz: float = 7500.0
    ihc_lowpass_hz: float = 1000.0
    ihc_highpass_hz: float = 40.0
    window_s: float = 0.010
    hop_s: float = 0.010
    max_itd_s: float = 0.0009
    itd_method: str = "gcc_phat"
    itd_cells: str = "selected"
    ild_onset_db: float = 0.0
    coherence_c0: float = 0.9
    warmup_s: float = 0.020
    detection_level_dbfs: float = -70.0
    min_cues: int = 8
    noise_floor_margin_db: float = 10.0
    noise_floor_rise_db_per_s: float = 2.0
    min_active_frames: int = 3
    max_clipped_fraction: float = 0.001
    ild_range_db: float = 40.0
    itd_sd_floor_s: float = 10e-6
    ild_sd_floor_db: float = 0.5
    max_log_ratio: float = 9.0
    floor_at_broad: bool = True
    no_source_density: str = "mixture"
    elevation_margin_deg: float = 30.0
    neck_elevation_limit_deg: float = 30.0
    max_itd_misfit_sd: float | None = None

    def __post_init__(self) -> None:
        positive = ("fs_hz", "f_min_hz", "f_max_hz", "ihc_lowpass_hz", "ihc_highpass_hz", "window_s",
                    "hop_s", "max_itd_s", "ild_range_db",
                    "itd_sd_floor_s", "ild_sd_floor_db", "max_log_ratio", "noise_floor_rise_db_per_s")
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0 and v == v and v != float("inf")):
                raise ValueError(f"{name} must be a positive finite number, got {v!r}")
        if isinstance(self.n_bands, bool) or not isinstance(self.n_bands, int) or self.n_bands < 1:
            raise ValueError(f"n_bands must be a positive integer, got {self.n_bands!r}")
        if not self.f_min_hz < self.f_max_hz < self.fs_hz / 2:
            raise ValueError(
                f"need f_min_hz < f_max_hz < fs_hz / 2, got {self.f_min_hz}, {self.f_max_hz}, {self.fs_hz}"
            )
        if not self.ihc_highpass_hz < self.ihc_lowpass_hz < self.fs_hz / 2:
            raise ValueError("need ihc_highpass_hz < ihc_lowpass_hz < fs_hz / 2")
        if self.itd_method not in ITD_METHODS:
            raise ValueError(f"itd_method must be one of {ITD_METHODS}, got {self.itd_method!r}")
        if not (isinstance(self.ild_onset_db, (int, float)) and math.isfinite(self.ild_onset_db)
                and self.ild_onset_db >= 0):
            raise ValueError(f"ild_onset_db must be a finite number >= 0 dB, got {self.ild_onset_db!r}")
        if self.itd_cells not in ITD_CELLS:
            raise ValueError(f"itd_cells must be one of {ITD_CELLS}, got {self.itd_cells!r}")
        if not 0.0 <= self.coherence_c0 < 1.0:
            raise ValueError(f"coherence_c0 must be in [0, 1), got {self.coherence_c0}")
        if self.warmup_s < 0 or not 0.0 <= self.max_clipped_fraction < 1.0:
            raise ValueError("warmup_s must be >= 0 and max_clipped_fraction in [0, 1)")
        for name in ("min_cues", "min_active_frames"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ValueError(f"{name} must be a positive integer, got {v!r}")
        if not (math.isfinite(self.noise_floor_margin_db) and self.noise_floor_margin_db >= 0):
            raise ValueError(f"noise_floor_margin_db must be a finite number >= 0 dB, got {self.noise_floor_margin_db}")
        if self.no_source_density not in NO_SOURCE_DENSITIES:
            raise ValueError(f"no_source_density must be one of {NO_SOURCE_DENSITIES}, got {self.no_source_density!r}")
        m = self.elevation_margin_deg
        if isinstance(m, bool) or not isinstance(m, (int, float)) or not 0.0 <= m <= 180.0:
            raise ValueError(f"elevation_margin_deg must be in [0, 180] degrees, got {m!r}")
        m = self.neck_elevation_limit_deg
        if isinstance(m, bool) or not isinstance(m, (int, float)) or not 0.0 <= m <= 90.0:
            raise ValueError(f"neck_elevation_limit_deg must be in [0, 90] degrees, got {m!r}")
        m = self.max_itd_misfit_sd
        if m is not None and (isinstance(m, bool) or not isinstance(m, (int, float)) or not (math.isfinite(m) and m > 0)):
            raise ValueError(f"max_itd_misfit_sd must be a positive finite number of standard deviations or None, got {m!r}")

    def to_dict(self) -> dict[str, object]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> "AuditionConfig":
        """Inverse of :meth:`to_dict`; unknown keys and wrong types (``"false"`` for a boolean) are named."""
        return cls(**checked_kwargs(cls, d))
