"""The simulated room: textured objects built from primitives, some of them moving.

Everything is in the room frame {W}: X right, Y **down**, Z forward, origin at the head's
cyclopean point at t = 0 (so "up" is -Y and the floor is at ``Y = +floor_depth_m``).

An object is a set of primitives (box, sphere, cylinder) in its own frame, whose origin is
the object's *bottom centre* and whose +Z axis is its front; the object stands at
``position(t)`` (piecewise-linear waypoints) turned by ``yaw_deg`` about the vertical.
A ``person`` is built from primitives: legs, torso, arms, neck and a head sphere; its
mouth (the speech source) is at the front of the head.

Meshes (trimesh) of all objects are merged into one triangle soup with a per-triangle
object id and traced with Embree (``embreex``, the backend of ``trimesh.ray``); inside
tests for the ground truth use the exact primitive shapes.

>>> scene = Scene(room=Room(), objects=(SceneObject("box", (Primitive("box", (0.5, 0.5, 0.5)),),
...                                                 position_m=(0.0, 1.4, 2.0)),))
>>> bool(scene.inside([[0.0, 1.2, 2.0], [0.0, 0.5, 2.0]], t=0.0, include_room=False)[0])
True
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import trimesh
from embreex import rtcore_scene
from embreex.mesh_construction import TriangleMesh
from numpy.typing import ArrayLike, NDArray

from bvm.geometry import rot_y

__all__ = [
    "Primitive",
    "Texture",
    "Motion",
    "SceneObject",
    "Room",
    "Scene",
    "person_primitives",
    "TEXTURE_KINDS",
    "PRIMITIVE_KINDS",
]

TEXTURE_KINDS = ("noise", "checker")
PRIMITIVE_KINDS = ("box", "sphere", "cylinder")
#: Subdivisions of the icosphere used for spheres (320 triangles).
_SPHERE_SUBDIVISIONS = 2
#: Facets around a cylinder.
_CYLINDER_SECTIONS = 24
#: Corner pairs of a box's 12 edges, for corners ordered as in ``Primitive.box_corners``
#: (sign of x slowest, then y, then z): corners differing in exactly one sign.
_BOX_EDGES = np.array([(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1])


@dataclass(frozen=True)
class Primitive:
    """A solid in its object's frame. ``size_m``: box (width X, height Y, depth Z); sphere (radius,);
    cylinder (radius, height) with a vertical axis. ``offset_m`` is the centre in the object frame."""

    kind: str
    size_m: tuple[float, ...]
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        n = {"box": 3, "sphere": 1, "cylinder": 2}.get(self.kind)
        if n is None:
            raise ValueError(f"primitive kind must be one of {PRIMITIVE_KINDS}, got {self.kind!r}")
        object.__setattr__(self, "size_m", tuple(float(v) for v in self.size_m))
        object.__setattr__(self, "offset_m", tuple(float(v) for v in self.offset_m))
        if len(self.size_m) != n or not all(math.isfinite(v) and v > 0 for v in self.size_m):
            raise ValueError(f"a {self.kind} needs size_m of {n} positive number(s) in metres, got {self.size_m}")

    def mesh(self) -> trimesh.Trimesh:
        if self.kind == "box":
            m = trimesh.creation.box(extents=self.size_m)
        elif self.kind == "sphere":
            m = trimesh.creation.icosphere(subdivisions=_SPHERE_SUBDIVISIONS, radius=self.size_m[0])
        else:
            m = trimesh.creation.cylinder(radius=self.size_m[0], height=self.size_m[1], sections=_CYLINDER_SECTIONS)
            m.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))  # axis -> Y
        m.apply_translation(self.offset_m)
        return m

    def contains(self, p: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Exact inside test for points ``(n, 3)`` in the object frame."""
        q = p - np.asarray(self.offset_m)
        if self.kind == "box":
            return np.all(np.abs(q) <= 0.5 * np.asarray(self.size_m), axis=1)
        if self.kind == "sphere":
            return np.einsum("ij,ij->i", q, q) <= self.size_m[0] ** 2
        r, h = self.size_m
        return (q[:, 0] ** 2 + q[:, 2] ** 2 <= r * r) & (np.abs(q[:, 1]) <= 0.5 * h)

    def box_corners(self) -> NDArray[np.float64]:
        """The 8 corners ``(8, 3)`` of the primitive's bounding box in the object frame (exact for a
        box; a sphere's and a vertical cylinder's enclosing boxes), for outlines in figures."""
        if self.kind == "box":
            half = 0.5 * np.asarray(self.size_m)
        elif self.kind == "sphere":
            half = np.full(3, self.size_m[0])
        else:
            half = np.array([self.size_m[0], 0.5 * self.size_m[1], self.size_m[0]])
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=np.float64)
        return np.asarray(self.offset_m) + signs * half

    def bounding_radius(self) -> float:
        """Radius of a sphere about ``offset_m`` enclosing the primitive."""
        if self.kind == "box":
            return 0.5 * float(np.linalg.norm(self.size_m))
        if self.kind == "sphere":
            return self.size_m[0]
        return math.hypot(self.size_m[0], 0.5 * self.size_m[1])


def person_primitives(height_m: float = 1.75) -> tuple[Primitive, ...]:
    """A standing person from primitives, bottom centre at the origin, facing +Z, ``height_m`` tall."""
    s = height_m / 1.75  # proportions of a 1.75 m adult
    leg_h, torso_h, head_r, neck_h = 0.85 * s, 0.55 * s, 0.11 * s, 0.08 * s
    torso_y = -(leg_h + 0.5 * torso_h)
    return (
        Primitive("cylinder", (0.075 * s, leg_h), (-0.1 * s, -0.5 * leg_h, 0.0)),
        Primitive("cylinder", (0.075 * s, leg_h), (0.1 * s, -0.5 * leg_h, 0.0)),
        Primitive("box", (0.40 * s, torso_h, 0.22 * s), (0.0, torso_y, 0.0)),
        Primitive("cylinder", (0.045 * s, 0.62 * s), (-0.25 * s, torso_y + 0.02 * s, 0.0)),
        Primitive("cylinder", (0.045 * s, 0.62 * s), (0.25 * s, torso_y + 0.02 * s, 0.0)),
        Primitive("cylinder", (0.05 * s, neck_h), (0.0, -(leg_h + torso_h + 0.5 * neck_h), 0.0)),
        Primitive("sphere", (head_r,), (0.0, -(height_m - head_r), 0.0)),
    )


@dataclass(frozen=True)
class Texture:
    """Procedural texture, evaluated at the 3-D hit point in the object frame (so it moves with it).

    ``noise``: band-limited value noise mixing ``color`` and ``color2`` with features of about
    ``scale_m``; ``checker``: 3-D checkerboard of cell ``scale_m`` plus a faint noise (so the pattern is
    not perfectly periodic, which would fool a stereo matcher). Colours are RGB in [0, 1].
    """

    kind: str = "noise"
    color: tuple[float, float, float] = (0.7, 0.6, 0.5)
    color2: tuple[float, float, float] = (0.2, 0.2, 0.25)
    scale_m: float = 0.03
    seed: int = 0

    def __post_init__(self) -> None:
        if self.kind not in TEXTURE_KINDS:
            raise ValueError(f"texture kind must be one of {TEXTURE_KINDS}, got {self.kind!r}")
        for name in ("color", "color2"):
            c = tuple(float(v) for v in getattr(self, name))
            if len(c) != 3 or not all(0.0 <= v <= 1.0 for v in c):
                raise ValueError(f"texture {name} must be 3 numbers in [0, 1] (RGB), got {getattr(self, name)}")
            object.__setattr__(self, name, c)
        if not (math.isfinite(self.scale_m) and self.scale_m > 0):
            raise ValueError(f"texture scale_m must be > 0 metres, got {self.scale_m}")


@dataclass(frozen=True)
class Motion:
    """Piecewise-linear motion through ``waypoints_m`` (room frame, bottom centre) at ``times_s``.

    Before the first time the object is at the first waypoint, after the last at the last one.
    """

    times_s: tuple[float, ...]
    waypoints_m: tuple[tuple[float, float, float], ...]

    def __post_init__(self) -> None:
        t = tuple(float(v) for v in self.times_s)
        w = tuple(tuple(float(c) for c in p) for p in self.waypoints_m)
        if len(t) < 1 or len(t) != len(w):
            raise ValueError(f"motion needs as many times_s as waypoints_m (>= 1), got {len(t)} and {len(w)}")
        if any(len(p) != 3 for p in w):
            raise ValueError("every motion waypoint must be (x, y, z) in metres")
        if any(b <= a for a, b in zip(t[:-1], t[1:])):
            raise ValueError(f"motion times_s must increase strictly, got {t}")
        object.__setattr__(self, "times_s", t)
        object.__setattr__(self, "waypoints_m", w)

    def position(self, t: float) -> NDArray[np.float64]:
        w = np.asarray(self.waypoints_m)
        return np.array([np.interp(t, self.times_s, w[:, k]) for k in range(3)])


@dataclass(frozen=True)
class SceneObject:
    """A named object: primitives in its frame, a texture, a pose and optional motion."""

    name: str
    primitives: tuple[Primitive, ...]
    position_m: tuple[float, float, float] = (0.0, 0.0, 2.0)
    yaw_deg: float = 0.0
    texture: Texture = field(default_factory=Texture)
    motion: Motion | None = None
    #: Where the object's sound comes from, in its frame (a person's mouth); None: its centre.
    sound_offset_m: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        if not self.primitives:
            raise ValueError(f"object {self.name!r} needs at least one primitive")
        object.__setattr__(self, "position_m", tuple(float(v) for v in self.position_m))

    @property
    def moves(self) -> bool:
        return self.motion is not None and len(self.motion.times_s) > 1

    def position(self, t: float) -> NDArray[np.float64]:
        return self.motion.position(t) if self.motion is not None else np.asarray(self.position_m)

    def rotation(self) -> NDArray[np.float64]:
        """Object frame to room frame (a turn about the vertical)."""
        return rot_y(math.radians(self.yaw_deg))

    def local_mesh(self) -> trimesh.Trimesh:
        return trimesh.util.concatenate([p.mesh() for p in self.primitives])

    def sound_position(self, t: float) -> NDArray[np.float64]:
        """Room-frame position of the object's sound at time ``t``."""
        if self.sound_offset_m is not None:
            local = np.asarray(self.sound_offset_m)
        else:
            local = np.mean([p.offset_m for p in self.primitives], axis=0)
        return self.position(t) + self.rotation() @ local


@dataclass(frozen=True)
class Room:
    """An empty box room around the head: ``size_m`` (width X, height Y, depth Z), ``center_m`` its centre.

    The floor is at ``Y = center_m[1] + size_m[1] / 2``. Outside the box counts as solid (walls).
    """

    size_m: tuple[float, float, float] = (6.0, 3.0, 6.0)
    center_m: tuple[float, float, float] = (0.0, -0.1, 0.5)
    texture: Texture = field(default_factory=lambda: Texture("noise", (0.75, 0.72, 0.65), (0.35, 0.33, 0.3), 0.05, 1))

    def __post_init__(self) -> None:
        object.__setattr__(self, "size_m", tuple(float(v) for v in self.size_m))
        object.__setattr__(self, "center_m", tuple(float(v) for v in self.center_m))
        if len(self.size_m) != 3 or min(self.size_m) <= 0:
            raise ValueError(f"room size_m must be 3 positive lengths in metres, got {self.size_m}")
        half = 0.5 * np.asarray(self.size_m)
        if np.any(np.abs(np.asarray(self.center_m)) >= half):
            raise ValueError(f"the head (origin) must be inside the room; centre {self.center_m}, size {self.size_m}")

    @property
    def floor_y_m(self) -> float:
        return self.center_m[1] + 0.5 * self.size_m[1]

    def mesh(self) -> trimesh.Trimesh:
        m = trimesh.creation.box(extents=self.size_m)
        m.apply_translation(self.center_m)
        m.invert()  # normals point into the room
        return m

    def outside(self, p: NDArray[np.float64]) -> NDArray[np.bool_]:
        return np.any(np.abs(p - np.asarray(self.center_m)) > 0.5 * np.asarray(self.size_m), axis=1)


class Scene:
    """Room plus objects; the merged triangle mesh at time ``t`` and its Embree scene.

    Object id 0 is the room, ``i + 1`` is ``objects[i]``.
    """

    def __init__(self, *, room: Room, objects: tuple[SceneObject, ...]) -> None:
        names = [o.name for o in objects]
        if len(set(names)) != len(names):
            raise ValueError(f"object names must be unique, got {names}")
        self.room = room
        self.objects = tuple(objects)
        room_mesh = room.mesh()
        local = [o.local_mesh() for o in self.objects]
        self._local_vertices = [room_mesh.vertices] + [m.vertices for m in local]
        faces, ids, offset = [], [], 0
        for k, m in enumerate([room_mesh] + local):
            faces.append(m.faces + offset)
            ids.append(np.full(len(m.faces), k, dtype=np.int32))
            offset += len(m.vertices)
        self.faces = np.concatenate(faces).astype(np.int32)
        self.face_object = np.concatenate(ids)
        self.textures = (room.texture,) + tuple(o.texture for o in self.objects)
        self._cache_key: tuple | None = None
        self._embree: rtcore_scene.EmbreeScene | None = None

    @property
    def n_objects(self) -> int:
        """Objects including the room (id 0)."""
        return len(self.objects) + 1

    def object(self, name: str) -> SceneObject:
        for o in self.objects:
            if o.name == name:
                return o
        raise KeyError(f"no object named {name!r}; objects: {[o.name for o in self.objects]}")

    @property
    def is_static(self) -> bool:
        return not any(o.moves for o in self.objects)

    def transforms(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Per object id: rotation ``(n, 3, 3)`` object-to-room and position ``(n, 3)`` at time ``t``."""
        rot = np.stack([np.eye(3)] + [o.rotation() for o in self.objects])
        pos = np.stack([np.zeros(3)] + [o.position(t) for o in self.objects])
        return rot, pos

    def vertices(self, t: float) -> NDArray[np.float64]:
        """Merged room-frame vertices ``(V, 3)`` at time ``t``."""
        rot, pos = self.transforms(t)
        return np.concatenate([v @ rot[k].T + pos[k] for k, v in enumerate(self._local_vertices)])

    def mesh(self, t: float) -> trimesh.Trimesh:
        """The merged scene as one trimesh (for reference ray casts and figures)."""
        return trimesh.Trimesh(self.vertices(t), self.faces, process=False)

    def embree(self, t: float) -> rtcore_scene.EmbreeScene:
        """The Embree scene at time ``t``, rebuilt only when a moving object has moved."""
        key = tuple(np.round(self.transforms(t)[1], 9).ravel()) if not self.is_static else ()
        if self._embree is None or key != self._cache_key:
            scene = rtcore_scene.EmbreeScene()
            TriangleMesh(scene=scene, vertices=self.vertices(t).astype(np.float32), indices=self.faces)
            self._embree, self._cache_key = scene, key
        return self._embree

    def primitive_arrays(self, t: float) -> dict[str, NDArray]:
        """All primitives at time ``t`` as flat arrays (for compiled kernels).

        ``kind`` (n,) int (index in ``PRIMITIVE_KINDS``), ``rot`` (n, 3, 3) object-to-room,
        ``centre`` (n, 3) room-frame centres, ``size`` (n, 3) (unused entries 0), ``radius`` (n,)
        bounding-sphere radii.
        """
        kind, rot, centre, size, radius = [], [], [], [], []
        for o in self.objects:
            R, c = o.rotation(), o.position(t)
            for p in o.primitives:
                kind.append(PRIMITIVE_KINDS.index(p.kind))
                rot.append(R)
                centre.append(c + R @ np.asarray(p.offset_m))
                size.append(list(p.size_m) + [0.0] * (3 - len(p.size_m)))
                radius.append(p.bounding_radius())
        return {"kind": np.array(kind, dtype=np.int64), "rot": np.array(rot).reshape(-1, 3, 3),
                "centre": np.array(centre).reshape(-1, 3), "size": np.array(size).reshape(-1, 3),
                "radius": np.array(radius, dtype=np.float64)}

    def outline_segments(self, t: float) -> NDArray[np.float64]:
        """Room-frame line segments ``(n, 2, 3)`` outlining every object at time ``t``: the 12 edges
        of each primitive's bounding box (a person reads as a figure of boxes); the room is left out."""
        segs = []
        for o in self.objects:
            R, c = o.rotation(), o.position(t)
            for prim in o.primitives:
                corners = prim.box_corners() @ R.T + c
                segs.append(corners[_BOX_EDGES])
        return np.concatenate(segs) if segs else np.zeros((0, 2, 3))

    def inside(self, points_m: ArrayLike, *, t: float, include_room: bool = True) -> NDArray[np.bool_]:
        """Whether room-frame points ``(n, 3)`` lie inside an object (or, with ``include_room``, in the walls)."""
        p = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        out = self.room.outside(p) if include_room else np.zeros(len(p), dtype=bool)
        for o in self.objects:
            local = (p - o.position(t)) @ o.rotation()  # R^T (p - c), row-wise
            for prim in o.primitives:
                near = np.linalg.norm(local - np.asarray(prim.offset_m), axis=1) <= prim.bounding_radius()
                if np.any(near):
                    out[near] |= prim.contains(local[near])
        return out
