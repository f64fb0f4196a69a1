"""Scenarios as data: TOML files validated on load, with errors that name the key and the problem.

A scenario describes the room, its objects (some moving), the sound sources, an optional
turntable motion of the base and overrides of the simulator's configuration. Shipped
scenarios live in ``scenarios/`` at the repository root (``single_speaker.toml`` is the
paper's Fig. 11 set-up). Frames and units: the room frame {W} of ``bvm.sim.scene`` (X right,
Y down, Z forward, origin at the head's cyclopean point), metres, seconds, degrees.

Object keys (``[[objects]]``): ``name``, ``kind`` (one of ``OBJECT_KINDS``), ``size_m``
(box/table: width, height, depth; sphere: radius; cylinder: radius, height) or ``height_m``
(person), the placement of its bottom centre: either ``position_m = [x, y, z]`` or
``azimuth_deg`` + ``distance_m`` (horizontal, from the head's vertical axis) +
``above_floor_m`` (default 0), ``yaw_deg`` or ``face_head`` (default true for a person),
``texture = {kind, color, color2, scale_m, seed}``, ``motion = {times_s, waypoints_m}``.

Source keys (``[[sources]]``): ``name``, ``files`` (in ``data/sounds/``), either ``object``
(the sound comes from that object: a person's mouth) or ``position_m`` or ``azimuth_deg`` +
``elevation_deg`` + ``distance_m`` (from the cyclopean point), ``level_db_spl`` (RMS sound
pressure level at 1 m while playing), ``start_s``, ``stop_s``, ``loop``, ``gap_s``, and what a run's seed
varies (:meth:`SourceSpec.realise`): ``start_jitter_s`` (the start, and the stop with it, is delayed by
a uniform draw in ``[0, start_jitter_s]`` seconds) and ``shuffle`` (the files play in a random order).

>>> sc = load_scenario(default_scenario_path("single_speaker"))
>>> sc.name, round(sc.source_direction_deg("speech")[0], 1)
('single_speaker', -41.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from bvm._config_io import read_toml
from bvm.datasets import data_dir
from bvm.geometry import direction_to_angles
from bvm.sim.config import SimConfig
from bvm.sim.head import Turntable
from bvm.sim.scene import Motion, Primitive, Room, Scene, SceneObject, Texture, person_primitives

__all__ = ["SourceSpec", "Scenario", "ScenarioError", "load_scenario", "parse_scenario",
           "default_scenario_path", "OBJECT_KINDS"]

OBJECT_KINDS = ("box", "sphere", "cylinder", "table", "person")
#: Thickness of a table top, metres; legs are square posts of ``_TABLE_LEG_M``.
_TABLE_TOP_M = 0.04
_TABLE_LEG_M = 0.05
#: Nothing may come closer to the cyclopean point than this (the head's own size), metres.
_MIN_CLEARANCE_M = 0.35


class ScenarioError(ValueError):
    """A scenario file is malformed; the message names the file, the key and what to fix."""


@dataclass(frozen=True)
class SourceSpec:
    """A sound source: what it plays, where it is, how loud and when.

    ``level_db_spl``: RMS sound pressure level at 1 m (dB re 20 uPa) of the playing signal.
    Plays from ``start_s`` until ``stop_s`` (None: the end of the run); with ``loop`` the files
    repeat, separated by ``gap_s`` of silence. ``start_jitter_s`` (>= 0 s) and ``shuffle`` say
    what a run's seed varies; :meth:`realise` draws one run's timing and order.
    """

    name: str
    files: tuple[str, ...]
    level_db_spl: float
    object: str | None = None
    position_m: tuple[float, float, float] | None = None
    start_s: float = 0.0
    stop_s: float | None = None
    loop: bool = True
    gap_s: float = 0.4
    start_jitter_s: float = 0.0
    shuffle: bool = False

    def realise(self, rng: np.random.Generator) -> "SourceSpec":
        """One run's source: ``start_s`` (and ``stop_s``) delayed by ``U(0, start_jitter_s)``
        seconds, the files permuted when ``shuffle``; no draw is made for what is fixed.

        >>> s = SourceSpec("speech", ("a.wav", "b.wav"), 60.0, start_s=0.3, start_jitter_s=0.5, shuffle=True)
        >>> r = s.realise(np.random.default_rng(1))
        >>> 0.3 <= r.start_s <= 0.8, sorted(r.files), r.start_jitter_s, r.shuffle
        (True, ['a.wav', 'b.wav'], 0.0, False)
        """
        delay = float(rng.uniform(0.0, self.start_jitter_s)) if self.start_jitter_s > 0 else 0.0
        files = tuple(self.files[i] for i in rng.permutation(len(self.files))) if self.shuffle else self.files
        return replace(self, files=files, start_s=self.start_s + delay,
                       stop_s=None if self.stop_s is None else self.stop_s + delay,
                       start_jitter_s=0.0, shuffle=False)


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    duration_s: float
    sim: SimConfig
    room: Room
    objects: tuple[SceneObject, ...]
    sources: tuple[SourceSpec, ...]
    turntable: Turntable = field(default_factory=Turntable)
    path: str | None = None

    def build_scene(self) -> Scene:
        return Scene(room=self.room, objects=self.objects)

    def source_position(self, name: str, t: float) -> np.ndarray:
        """Room-frame position (m) of source ``name`` at time ``t``."""
        for s in self.sources:
            if s.name == name:
                if s.object is not None:
                    return next(o for o in self.objects if o.name == s.object).sound_position(t)
                return np.asarray(s.position_m, dtype=np.float64)
        raise KeyError(f"no source named {name!r}; sources: {[s.name for s in self.sources]}")

    def source_direction_deg(self, name: str, t: float = 0.0) -> tuple[float, float, float]:
        """(azimuth deg, elevation deg, distance m) of a source from the cyclopean point at time ``t``, base at rest."""
        p = self.source_position(name, t)
        th, ph = direction_to_angles(p)
        return float(np.degrees(th)), float(np.degrees(ph)), float(np.linalg.norm(p))


#: The shipped scenarios: ``scenarios/`` at the repository root, beside ``src/``.
SCENARIOS_DIR = Path(__file__).resolve().parents[3] / "scenarios"


def shipped_scenario_names() -> list[str]:
    """Names of the scenarios in :data:`SCENARIOS_DIR`, sorted."""
    return sorted(p.stem for p in SCENARIOS_DIR.glob("*.toml"))


def default_scenario_path(name: str) -> Path:
    """Path of a shipped scenario (``scenarios/<name>.toml`` at the repository root).

    Independent of ``$BVM_DATA_DIR`` (which moves the data, not the scenarios).
    """
    path = SCENARIOS_DIR / f"{name}.toml"
    if not path.is_file():
        raise FileNotFoundError(
            f"no shipped scenario {name!r} (shipped: {', '.join(shipped_scenario_names()) or 'none'}; "
            f"looked in {SCENARIOS_DIR}); give a .toml path for another scenario"
        )
    return path


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file; raises ``ScenarioError`` naming the bad key."""
    path = Path(path)
    data = read_toml(path, what="scenario", error=ScenarioError)
    return parse_scenario(data, source=str(path))


# ---------------------------------------------------------------------------- validation helpers
class _Table:
    """A TOML table being read: typed getters that report ``file: key.path: problem``."""

    def __init__(self, data: Any, where: str, source: str) -> None:
        if not isinstance(data, dict):
            raise ScenarioError(f"{source}: {where} must be a table, got {type(data).__name__}")
        self.data, self.where, self.source = data, where, source
        self.used: set[str] = set()

    def _key(self, key: str) -> str:
        return f"{self.where}.{key}" if self.where else key

    def fail(self, key: str, problem: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: {self._key(key)}: {problem}")

    def has(self, key: str) -> bool:
        return key in self.data

    def get(self, key: str, default: Any = None) -> Any:
        self.used.add(key)
        return self.data.get(key, default)

    def require(self, key: str) -> Any:
        if key not in self.data:
            raise self.fail(key, "required key is missing")
        return self.get(key)

    def number(self, key: str, default: float | None = None, *, lo: float | None = None,
               hi: float | None = None, positive: bool = False) -> float:
        if key not in self.data and default is not None:
            return default
        v = self.require(key)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise self.fail(key, f"expected a finite number, got {v!r}")
        if positive and v <= 0:
            raise self.fail(key, f"must be > 0, got {v}")
        if (lo is not None and v < lo) or (hi is not None and v > hi):
            raise self.fail(key, f"must lie in [{lo}, {hi}], got {v}")
        return float(v)

    def string(self, key: str, default: str | None = None, *, choices: tuple[str, ...] | None = None) -> str:
        v = self.get(key, default) if default is not None else self.require(key)
        if not isinstance(v, str) or not v:
            raise self.fail(key, f"expected a non-empty string, got {v!r}")
        if choices is not None and v not in choices:
            raise self.fail(key, f"must be one of {list(choices)}, got {v!r}")
        return v

    def vector(self, key: str, n: int, *, positive: bool = False) -> tuple[float, ...]:
        v = self.require(key)
        if (not isinstance(v, list) or len(v) != n
                or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)):
            raise self.fail(key, f"expected a list of {n} finite numbers, got {v!r}")
        if positive and min(v) <= 0:
            raise self.fail(key, f"all {n} values must be > 0 (metres), got {v!r}")
        return tuple(float(x) for x in v)

    def boolean(self, key: str, default: bool) -> bool:
        v = self.get(key, default)
        if not isinstance(v, bool):
            raise self.fail(key, f"expected true or false, got {v!r}")
        return v

    def finish(self, allowed: tuple[str, ...]) -> None:
        unknown = sorted(set(self.data) - set(allowed))
        if unknown:
            raise self.fail(unknown[0], f"unknown key; allowed keys here: {sorted(allowed)}")


def _texture(tab: _Table, key: str, default: Texture) -> Texture:
    if not tab.has(key):
        return default
    t = _Table(tab.get(key), tab._key(key), tab.source)
    try:
        tex = Texture(kind=t.string("kind", default.kind), color=t.vector("color", 3) if t.has("color") else default.color,
                      color2=t.vector("color2", 3) if t.has("color2") else default.color2,
                      scale_m=t.number("scale_m", default.scale_m, positive=True),
                      seed=int(t.number("seed", float(default.seed), lo=0)))
    except ValueError as exc:
        if isinstance(exc, ScenarioError):
            raise
        raise tab.fail(key, str(exc)) from exc
    t.finish(("kind", "color", "color2", "scale_m", "seed"))
    return tex


def _primitives(o: _Table, kind: str) -> tuple[tuple[Primitive, ...], tuple[float, float, float] | None]:
    if kind == "person":
        h = o.number("height_m", 1.75, lo=0.5, hi=2.5)
        prims = person_primitives(h)
        head = prims[-1]
        return prims, (0.0, head.offset_m[1], head.size_m[0])  # front of the head: the mouth
    if kind == "sphere":
        (r,) = o.vector("size_m", 1, positive=True)
        return (Primitive("sphere", (r,), (0.0, -r, 0.0)),), None
    if kind == "cylinder":
        r, h = o.vector("size_m", 2, positive=True)
        return (Primitive("cylinder", (r, h), (0.0, -0.5 * h, 0.0)),), None
    w, h, d = o.vector("size_m", 3, positive=True)
    if kind == "box":
        return (Primitive("box", (w, h, d), (0.0, -0.5 * h, 0.0)),), None
    if h <= _TABLE_TOP_M or min(w, d) <= 2 * _TABLE_LEG_M:
        raise o.fail("size_m", f"a table must be taller than its top ({_TABLE_TOP_M} m) and wider than two legs")
    top = Primitive("box", (w, _TABLE_TOP_M, d), (0.0, -(h - 0.5 * _TABLE_TOP_M), 0.0))
    leg_h = h - _TABLE_TOP_M
    legs = tuple(Primitive("box", (_TABLE_LEG_M, leg_h, _TABLE_LEG_M),
                           (sx * 0.5 * (w - _TABLE_LEG_M), -0.5 * leg_h, sz * 0.5 * (d - _TABLE_LEG_M)))
                 for sx in (-1, 1) for sz in (-1, 1))
    return (top,) + legs, None


def _placement(tab: _Table, room: Room, *, what: str) -> tuple[float, float, float]:
    if tab.has("position_m"):
        if tab.has("azimuth_deg") or tab.has("distance_m"):
            raise tab.fail("position_m", f"give either position_m or azimuth_deg + distance_m for the {what}, not both")
        return tab.vector("position_m", 3)  # type: ignore[return-value]
    if not tab.has("azimuth_deg"):
        raise tab.fail("position_m", f"the {what} needs position_m = [x, y, z] or azimuth_deg + distance_m")
    az = math.radians(tab.number("azimuth_deg", lo=-180.0, hi=180.0))
    dist = tab.number("distance_m", positive=True)
    y = room.floor_y_m - tab.number("above_floor_m", 0.0, lo=0.0)
    return (dist * math.sin(az), y, dist * math.cos(az))


def _object(raw: Any, i: int, room: Room, source: str) -> SceneObject:
    o = _Table(raw, f"objects[{i}]", source)
    name = o.string("name")
    kind = o.string("kind", choices=OBJECT_KINDS)
    prims, sound = _primitives(o, kind)
    motion = None
    if o.has("motion"):
        if o.has("position_m") or o.has("azimuth_deg"):
            raise o.fail("motion", "a moving object starts at its first waypoint: drop position_m / azimuth_deg")
        m = _Table(o.get("motion"), o._key("motion"), source)
        times, pts = m.require("times_s"), m.require("waypoints_m")
        try:
            motion = Motion(tuple(times), tuple(tuple(p) for p in pts))
        except (TypeError, ValueError) as exc:
            raise o.fail("motion", str(exc)) from exc
        m.finish(("times_s", "waypoints_m"))
        pos = motion.waypoints_m[0]
    else:
        pos = _placement(o, room, what=f"object {name!r}")
    if o.has("yaw_deg") and o.has("face_head"):
        raise o.fail("yaw_deg", "give either yaw_deg or face_head, not both")
    yaw = o.number("yaw_deg", 0.0, lo=-360.0, hi=360.0)
    if o.boolean("face_head", kind == "person") and not o.has("yaw_deg"):
        yaw = math.degrees(math.atan2(-pos[0], -pos[2]))  # rot_y(yaw) @ +Z points at the head
    palette = Texture("noise", (0.55, 0.5, 0.45), (0.15, 0.15, 0.2), 0.03, 10 + i)
    tex = _texture(o, "texture", palette)
    o.finish(("name", "kind", "size_m", "height_m", "position_m", "azimuth_deg", "distance_m", "above_floor_m",
              "yaw_deg", "face_head", "texture", "motion"))
    obj = SceneObject(name, prims, position_m=pos, yaw_deg=yaw, texture=tex, motion=motion, sound_offset_m=sound)
    _check_object_fits(obj, room, o)
    return obj


def _check_object_fits(obj: SceneObject, room: Room, o: _Table) -> None:
    positions = [obj.position(t) for t in (obj.motion.times_s if obj.motion else (0.0,))]
    mesh = obj.local_mesh()
    for p in positions:
        v = mesh.vertices @ obj.rotation().T + p
        lo = np.asarray(room.center_m) - 0.5 * np.asarray(room.size_m)
        hi = np.asarray(room.center_m) + 0.5 * np.asarray(room.size_m)
        tol = 1e-6
        if np.any(v < lo - tol) or np.any(v > hi + tol):
            raise o.fail("position_m", f"object {obj.name!r} at {np.round(p, 3).tolist()} m does not fit in the room "
                         f"(spans {np.round(v.min(0), 2).tolist()} .. {np.round(v.max(0), 2).tolist()}, "
                         f"room {np.round(lo, 2).tolist()} .. {np.round(hi, 2).tolist()})")
        if np.min(np.linalg.norm(v, axis=1)) < _MIN_CLEARANCE_M or _obj_contains_origin(obj, p):
            raise o.fail("position_m", f"object {obj.name!r} comes within {_MIN_CLEARANCE_M} m of the head")


def _obj_contains_origin(obj: SceneObject, position: np.ndarray) -> bool:
    local = (np.zeros((1, 3)) - position) @ obj.rotation()
    return any(bool(p.contains(local)[0]) for p in obj.primitives)


def _source(raw: Any, i: int, objects: tuple[SceneObject, ...], source: str) -> SourceSpec:
    s = _Table(raw, f"sources[{i}]", source)
    name = s.string("name")
    files = s.require("files")
    if not isinstance(files, list) or not files or not all(isinstance(f, str) for f in files):
        raise s.fail("files", f"expected a non-empty list of file names in data/sounds/, got {files!r}")
    for f in files:
        if not (data_dir() / "sounds" / f).is_file():
            available = sorted(p.name for p in (data_dir() / "sounds").glob("*.wav"))
            raise s.fail("files", f"no sound file {f!r} in data/sounds/; available: {available}")
    obj, pos = None, None
    n_placements = sum([s.has("object"), s.has("position_m"), s.has("azimuth_deg")])
    if n_placements != 1:
        raise s.fail("object", "give exactly one of object, position_m, or azimuth_deg + elevation_deg + distance_m")
    if s.has("object"):
        obj = s.string("object")
        if obj not in [o.name for o in objects]:
            raise s.fail("object", f"no object named {obj!r}; objects: {[o.name for o in objects]}")
    elif s.has("position_m"):
        pos = s.vector("position_m", 3)
    else:
        az = math.radians(s.number("azimuth_deg", lo=-180.0, hi=180.0))
        el = math.radians(s.number("elevation_deg", 0.0, lo=-90.0, hi=90.0))
        d = s.number("distance_m", positive=True)
        pos = (d * math.cos(el) * math.sin(az), -d * math.sin(el), d * math.cos(el) * math.cos(az))
    if pos is not None and float(np.linalg.norm(pos)) < _MIN_CLEARANCE_M:
        raise s.fail("position_m", f"source {name!r} is within {_MIN_CLEARANCE_M} m of the head")
    start = s.number("start_s", 0.0, lo=0.0)
    stop = s.get("stop_s")
    if stop is not None:
        stop = s.number("stop_s")
        if stop <= start:
            raise s.fail("stop_s", f"must be later than start_s ({start} s), got {stop}")
    spec = SourceSpec(name=name, files=tuple(files), level_db_spl=s.number("level_db_spl", lo=0.0, hi=130.0),
                      object=obj, position_m=pos, start_s=start, stop_s=stop,
                      loop=s.boolean("loop", True), gap_s=s.number("gap_s", 0.4, lo=0.0),
                      start_jitter_s=s.number("start_jitter_s", 0.0, lo=0.0), shuffle=s.boolean("shuffle", False))
    s.finish(("name", "files", "object", "position_m", "azimuth_deg", "elevation_deg", "distance_m",
              "level_db_spl", "start_s", "stop_s", "loop", "gap_s", "start_jitter_s", "shuffle"))
    return spec


def parse_scenario(data: dict[str, Any], *, source: str = "<scenario>") -> Scenario:
    """Validate a parsed TOML document (a dict) into a ``Scenario``."""
    top = _Table(data, "", source)
    name = top.string("name")
    description = top.string("description", "(no description)")
    duration = top.number("duration_s", 30.0, positive=True)
    try:
        sim = SimConfig.from_dict(top.get("sim", {}))
    except (TypeError, ValueError) as exc:
        raise top.fail("sim", str(exc)) from exc
    turntable = Turntable()
    if top.has("turntable"):
        t = _Table(top.get("turntable"), "turntable", source)
        turntable = Turntable(amplitude_deg=t.number("amplitude_deg", 0.0, lo=-180.0, hi=180.0),
                              period_s=t.number("period_s", 8.0, positive=True), start_s=t.number("start_s", 0.0, lo=0.0))
        t.finish(("amplitude_deg", "period_s", "start_s"))
    r = _Table(top.get("room", {}), "room", source)
    default_room = Room()
    try:
        room = Room(size_m=r.vector("size_m", 3, positive=True) if r.has("size_m") else default_room.size_m,
                    center_m=r.vector("center_m", 3) if r.has("center_m") else default_room.center_m,
                    texture=_texture(r, "texture", default_room.texture))
    except ValueError as exc:
        if isinstance(exc, ScenarioError):
            raise
        raise top.fail("room", str(exc)) from exc
    r.finish(("size_m", "center_m", "texture"))
    raw_objects = top.get("objects", [])
    if not isinstance(raw_objects, list):
        raise top.fail("objects", "expected an array of tables ([[objects]])")
    objects = tuple(_object(o, i, room, source) for i, o in enumerate(raw_objects))
    names = [o.name for o in objects]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise top.fail("objects", f"object names must be unique; repeated: {dup}")
    raw_sources = top.get("sources", [])
    if not isinstance(raw_sources, list):
        raise top.fail("sources", "expected an array of tables ([[sources]])")
    sources = tuple(_source(s, i, objects, source) for i, s in enumerate(raw_sources))
    snames = [s.name for s in sources]
    if len(set(snames)) != len(snames):
        raise top.fail("sources", f"source names must be unique, got {snames}")
    top.finish(("name", "description", "duration_s", "sim", "turntable", "room", "objects", "sources"))
    return Scenario(name=name, description=description, duration_s=duration, sim=sim, room=room,
                    objects=objects, sources=sources, turntable=turntable, path=source)
