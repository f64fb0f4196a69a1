"""``AuditionConfig``: every option of the binaural front end and sensor model, defined once."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from bvm._config_io import checked_kwargs

__all__ = ["AuditionConfig"]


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
        ``max_itd_s``: lag range searched (the head's physical range). ``coherence_c0``: cues
        with interaural coherence below it are discarded. ``warmup_s``: the start of a block
        where the filters settle, ignored.
    Detection
        ``detection_level_dbfs``: a frame quieter than this (RMS, dB re full scale 1.0) holds no
        sound. ``min_cues``: fewer selected time-frequency cues than this in a block -> no
        detection. ``max_clipped_fraction``: a block whose peak magnitude is held by more than this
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
    coherence_c0: float = 0.9
    warmup_s: float = 0.020
    detection_level_dbfs: float = -70.0
    min_cues: int = 8
    max_clipped_fraction: float = 0.001
    ild_range_db: float = 40.0
    itd_sd_floor_s: float = 10e-6
    ild_sd_floor_db: float = 0.5
    max_log_ratio: float = 9.0
    floor_at_broad: bool = True

    def __post_init__(self) -> None:
        positive = ("fs_hz", "f_min_hz", "f_max_hz", "ihc_lowpass_hz", "ihc_highpass_hz", "window_s",
                    "hop_s", "max_itd_s", "ild_range_db",
                    "itd_sd_floor_s", "ild_sd_floor_db", "max_log_ratio")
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
        if not 0.0 <= self.coherence_c0 < 1.0:
            raise ValueError(f"coherence_c0 must be in [0, 1), got {self.coherence_c0}")
        if self.warmup_s < 0 or not 0.0 <= self.max_clipped_fraction < 1.0:
            raise ValueError("warmup_s must be >= 0 and max_clipped_fraction in [0, 1)")
        if isinstance(self.min_cues, bool) or not isinstance(self.min_cues, int) or self.min_cues < 1:
            raise ValueError(f"min_cues must be a positive integer, got {self.min_cues!r}")

    def to_dict(self) -> dict[str, object]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, object]) -> "AuditionConfig":
        """Inverse of :meth:`to_dict`; unknown keys and wrong types (``"false"`` for a boolean) are named."""
        return cls(**checked_kwargs(cls, d))
