"""Configuration keys of a sweep: ``ExperimentConfig`` fields and subsystem fields by dotted path.

A key is an :class:`~bvm.experiment.ExperimentConfig` field (``modality``, ``seed``,
``duration_s``, ``equations``, ...) or ``SUBSYSTEM.FIELD`` with SUBSYSTEM one of
:data:`NAMESPACES`: ``grid`` (:class:`~bvm.grid.GridSpec`), ``filter``
(:class:`~bvm.filter.FilterConfig`), ``loop`` (:class:`~bvm.loop.LoopConfig`) and ``audition``
(:class:`~bvm.audition.AuditionConfig`). A subsystem key changes that field of the
subsystem's configuration *as the run would use it otherwise* (``filter.eps`` with
``equations = "printed"`` changes the printed equations' filter; ``audition.n_bands`` the
calibrated model's options). ``loop.rate_hz``, ``loop.min_fixation_s`` and ``loop.egomotion`` are
the experiment's own fields of those names; the loop's modalities and occlusion prior follow
``modality`` and ``equations``.

Unknown keys and bad values raise :class:`SweepError` naming the key and the problem.

>>> cfg = apply_overrides(ExperimentConfig(), {"filter.eps": 1e-3, "loop.rate_hz": 8, "modality": "audio"})
>>> cfg.filter_config.eps, cfg.rate_hz, cfg.modality
(0.001, 8.0, 'audio')
>>> apply_overrides(ExperimentConfig(), {"filter.epz": 1e-3})
Traceback (most recent call last):
...
bvm.sweep.keys.SweepError: unknown key 'filter.epz': FilterConfig has no field 'epz'; its fields: decay, eps, eps_v, likelihood_ratio_floor, outside_prior, p_still, prediction, prior_occupancy
"""

from __future__ import annotations

import typing
from collections.abc import Callable, Mapping
from dataclasses import fields, replace
from typing import Any

from bvm._config_io import checked_value
from bvm.audition.config import AuditionConfig
from bvm.experiment.config import LOOP_FIELDS_SET_BY_EXPERIMENT, ExperimentConfig
from bvm.filter import FilterConfig
from bvm.grid import GridSpec
from bvm.loop.config import LoopConfig

__all__ = ["SweepError", "NAMESPACES", "apply_overrides", "check_key", "experiment_keys"]

#: ``ExperimentConfig`` fields that hold a subsystem's configuration -> its class.
NAMESPACES: dict[str, type] = {"grid": GridSpec, "filter": FilterConfig, "loop": LoopConfig,
                               "audition": AuditionConfig}


class SweepError(ValueError):
    """A sweep file or key is malformed; the message names the key and what to fix."""


def _init_fields(cls: type) -> dict[str, Any]:
    return {f.name: f for f in fields(cls) if f.init}


def experiment_keys() -> tuple[str, ...]:
    """The plain (undotted) keys: ``ExperimentConfig``'s fields that are not subsystems."""
    return tuple(n for n in _init_fields(ExperimentConfig) if n not in NAMESPACES)


def _checked(key: str, cls: type, name: str, value: Any) -> Any:
    """``value`` as field ``name`` of ``cls`` takes it (the saved-config reader's type checks:
    TOML lists become tuples, a string for a number or a number for a flag is refused)."""
    try:
        return checked_value(value, typing.get_type_hints(cls)[name], key)
    except (TypeError, ValueError) as exc:
        raise SweepError(str(exc)) from None


def check_key(key: str) -> tuple[str | None, str]:
    """``(namespace or None, field)`` of ``key`` after aliases; :class:`SweepError` if unknown."""
    if not isinstance(key, str) or not key:
        raise SweepError(f"keys must be non-empty strings, got {key!r}")
    head, dot, rest = key.partition(".")
    if not dot:
        if key in NAMESPACES:
            raise SweepError(f"key {key!r} is a subsystem; give one of its fields, e.g. '{key}.{next(iter(_init_fields(NAMESPACES[key])))}'")
        if key not in experiment_keys():
            raise SweepError(f"unknown key {key!r}; ExperimentConfig fields: {', '.join(sorted(experiment_keys()))}; "
                             f"or SUBSYSTEM.FIELD with SUBSYSTEM one of {', '.join(NAMESPACES)}")
        return None, key
    if head not in NAMESPACES:
        raise SweepError(f"unknown key {key!r}: {head!r} is not a subsystem; use one of {', '.join(NAMESPACES)}")
    cls = NAMESPACES[head]
    names = _init_fields(cls)
    if rest not in names:
        raise SweepError(f"unknown key {key!r}: {cls.__name__} has no field {rest!r}; its fields: "
                         f"{', '.join(sorted(names))}")
    if head == "loop" and rest in LOOP_FIELDS_SET_BY_EXPERIMENT:
        own = LOOP_FIELDS_SET_BY_EXPERIMENT[rest]
        if own != rest:
            raise SweepError(f"key {key!r} follows the experiment's {own!r}; sweep {own!r} instead")
        return None, own
    return head, rest


def _construct(key: str, build: Callable[[], Any]) -> Any:
    try:
        return build()
    except (TypeError, ValueError) as exc:
        raise SweepError(f"{key}: {exc}") from None


def apply_overrides(base: ExperimentConfig, overrides: Mapping[str, Any], *,
                    audition_base: Callable[[ExperimentConfig], AuditionConfig] | None = None) -> ExperimentConfig:
    """``base`` with every key of ``overrides`` set (module docstring), validated.

    The experiment's own fields are set first (so that ``equations`` and ``scenario`` are
    known), then each subsystem's fields onto its configuration as the run would use it.
    ``audition_base(config)`` gives the audition options of a run that sets none (default:
    :func:`bvm.experiment.models.run_audition_config` for the scenario's ears).
    """
    plain: dict[str, Any] = {}
    nested: dict[str, dict[str, Any]] = {}
    for key, value in overrides.items():
        space, name = check_key(key)
        cls = ExperimentConfig if space is None else NAMESPACES[space]
        value = _checked(key, cls, name, value)
        if space is None:
            if name in plain:
                raise SweepError(f"key {key!r} sets {name!r}, which another key sets too")
            plain[name] = value
        else:
            nested.setdefault(space, {})[name] = value
    cfg = _construct(", ".join(plain) or "configuration", lambda: replace(base, **plain))
    for space, changes in nested.items():
        label = ", ".join(f"{space}.{k}" for k in changes)
        current = _current(cfg, space, audition_base)
        sub = _construct(label, lambda: replace(current, **changes))
        cfg = _construct(label, lambda: replace(cfg, **{space: sub}))
    return cfg


def _current(cfg: ExperimentConfig, space: str, audition_base: Callable[[ExperimentConfig], AuditionConfig] | None
             ) -> Any:
    """The subsystem configuration a run of ``cfg`` uses (before this sweep's changes)."""
    if space == "grid":
        return cfg.grid
    if space == "filter":
        return cfg.filter_config
    if space == "loop":
        return LoopConfig() if cfg.loop is None else cfg.loop
    if cfg.audition is not None:
        return cfg.audition
    if audition_base is None:
        return default_audition(cfg)
    return audition_base(cfg)


def default_audition(cfg: ExperimentConfig) -> AuditionConfig:
    """The audition options a run of ``cfg`` uses when it sets none (the calibrated model's)."""
    from bvm.experiment.models import run_audition_config
    from bvm.experiment.runner import resolve_scenario

    ears = _construct(f"scenario {cfg.scenario!r}", lambda: resolve_scenario(cfg.scenario)).sim.ears
    return run_audition_config(None, ears, equations=cfg.equations)

