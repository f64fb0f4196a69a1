"""HDF5 persistence of a BVM (state, grid, filter parameters, format version), and atomic writes.

File layout (format ``"bvm-map"``, version :data:`FORMAT_VERSION`):

- dataset ``/state``: float32 ``(2, 7, n_rho, n_theta, n_phi)``, chunked per plane with the
  HDF5 Fletcher-32 checksum filter, so that a damaged chunk is detected on read;
- root attributes ``format`` (``"bvm-map"``), ``format_version`` (int), ``grid_spec`` and
  ``filter_config`` (JSON of their ``to_dict()``), ``rotation_remainder_cells`` (float64
  pair: the sub-cell azimuth and elevation remainders of :meth:`bvm.map.BVM.rotate`).

Every file bvm writes (maps, results, figures) goes through :func:`atomic_path` /
:func:`atomic_file`: it is written under a hidden temporary name in the target directory
(``.NAME.PID.RANDOM.tmp.SUFFIX``, the suffix kept for writers that go by it), flushed to disk and moved over the final name with
:func:`os.replace`, so a reader (or a run killed midway) sees the old file or the new one,
never half of one. The result gets the mode of the file it replaces, or ``0666`` less the
umask for a new file (like any other file the process creates). Temporary files left by a
process that died (``kill -9``, power loss) are removed by the next write of the same name
(:func:`clean_stale_temps`).

>>> import os, tempfile
>>> d = tempfile.mkdtemp()
>>> write_text_atomic(os.path.join(d, "a.txt"), "hello")
PosixPath('...a.txt')
>>> open(os.path.join(d, "a.txt")).read(), os.listdir(d)
('hello', ['a.txt'])
"""

from __future__ import annotations

import json
import math
import os
import re
import secrets
import stat
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import IO

import numpy as np
from numpy.typing import NDArray

from bvm.filter import FilterConfig, validate_state
from bvm.grid import GridSpec

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "save_state", "load_state", "atomic_path", "atomic_file",
           "write_text_atomic", "clean_stale_temps"]

FORMAT_NAME = "bvm-map"
FORMAT_VERSION = 1
#: Largest sub-cell rotation remainder a saved map may hold, cells (BVM.rotate keeps |r| <= 0.5).
_MAX_REMAINDER_CELLS = 0.5 + 1e-9
#: ``.NAME.PID.TOKEN.tmp.SUFFIX``: a temporary file of :func:`atomic_path`.
_TEMP_RE = re.compile(r"^\.(?P<name>.+)\.(?P<pid>\d+)\.(?P<token>[0-9a-f]{8})\.tmp(\.[^.]*)?$")


def _new_file_mode() -> int:
    """``0666`` less the process umask: the mode ``open()`` gives a new file."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's
        return True
    return True


def clean_stale_temps(directory: str | os.PathLike, name: str | None = None) -> list[Path]:
    """Remove :func:`atomic_path` temporaries in ``directory`` (of target ``name``, or all)
    whose writing process no longer runs; returns the removed paths."""
    removed = []
    try:
        entries = list(Path(directory).iterdir())
    except OSError:
        return removed
    for p in entries:
        m = _TEMP_RE.match(p.name)
        if m is None or (name is not None and m["name"] != name) or _pid_alive(int(m["pid"])):
            continue
        try:
            p.unlink()
            removed.append(p)
        except OSError:
            pass
    return removed


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yields a temporary path beside ``path`` to write; on success it replaces ``path``.

    On any exception (KeyboardInterrupt included) the temporary file is removed and
    ``path`` is left as it was.
    """
    path = Path(path)
    directory = path.parent
    if path.is_dir():
        raise IsADirectoryError(f"cannot write {path}: it is a folder")
    clean_stale_temps(directory, path.name)
    tmp = directory / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp{path.suffix}"
    try:
        mode = stat.S_IMODE(path.stat().st_mode)
    except OSError:
        mode = _new_file_mode()
    try:
        yield tmp
        with open(tmp, "rb+") as fh:
            os.fsync(fh.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


@contextmanager
def atomic_file(path: str | os.PathLike, mode: str = "wb") -> Iterator[IO]:
    """:func:`atomic_path` as an open file (``mode`` "wb" or "w"; text is UTF-8)."""
    if mode not in ("wb", "w"):
        raise ValueError(f"mode must be 'wb' or 'w', got {mode!r}")
    with atomic_path(path) as tmp:
        with open(tmp, mode, **({} if mode == "wb" else {"encoding": "utf-8", "newline": ""})) as fh:
            yield fh


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns the path."""
    with atomic_file(path, "w") as fh:
        fh.write(text)
    return Path(path)


def save_state(path: str | os.PathLike, state: NDArray[np.float32], spec: GridSpec,
               config: FilterConfig, rotation_remainder_cells: tuple[float, float]) -> Path:
    """Write a map atomically to ``path`` (HDF5); returns the final path.

    The state is checked first (finite, >= 0, each cell summing to 1): a damaged map is
    refused with ValueError rather than written.
    """
    import h5py

    path = Path(path)
    try:
        state = validate_state(state, spec, name="the map state")
    except ValueError as exc:
        raise ValueError(f"refusing to save {path}: {exc}") from None
    remainder = np.asarray(rotation_remainder_cells, dtype=np.float64)
    if remainder.shape != (2,) or not np.all(np.isfinite(remainder)):
        raise ValueError(f"refusing to save {path}: rotation remainder must be 2 finite numbers, got {remainder}")
    with atomic_path(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = FORMAT_NAME
            f.attrs["format_version"] = FORMAT_VERSION
            f.attrs["grid_spec"] = json.dumps(spec.to_dict())
            f.attrs["filter_config"] = json.dumps(config.to_dict())
            f.attrs["rotation_remainder_cells"] = remainder
            f.create_dataset("state", data=state, chunks=(1, 1, *state.shape[2:]), fletcher32=True)
    return path


def load_state(path: str | os.PathLike) -> tuple[NDArray[np.float32], GridSpec, FilterConfig, tuple[float, float]]:
    """Read a map written by :func:`save_state`: ``(state, spec, config, remainder)``.

    Raises FileNotFoundError for a missing file and ValueError for anything that is not an
    intact BVM map file (foreign HDF5, truncated or corrupted file, newer format version).
    """
    import h5py

    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no BVM map file at {path}")
    try:
        f = h5py.File(path, "r")
    except OSError as exc:
        raise ValueError(f"{path} is not a readable HDF5 file (truncated or not HDF5): {exc}") from exc
    with f:
        try:
            fmt = f.attrs.get("format")
            has_state = "state" in f
            version = f.attrs.get("format_version", -1)
        except (KeyError, OSError, RuntimeError) as exc:
            raise ValueError(f"{path} is a damaged HDF5 file: {exc}") from exc
        if fmt != FORMAT_NAME or not has_state:
            raise ValueError(
                f"{path} is an HDF5 file but not a BVM map (no '{FORMAT_NAME}' format attribute and state)"
            )
        if not isinstance(version, (int, np.integer)) or version != FORMAT_VERSION:
            shown = int(version) if isinstance(version, (int, np.integer)) else repr(version)
            raise ValueError(f"{path} has BVM map format version {shown}; this bvm reads version {FORMAT_VERSION}")
        try:
            spec = GridSpec.from_dict(json.loads(f.attrs["grid_spec"]))
            config = FilterConfig.from_dict(json.loads(f.attrs["filter_config"]))
            remainder = tuple(float(x) for x in f.attrs["rotation_remainder_cells"])
            state = f["state"][...]
        except (KeyError, OSError, RuntimeError, TypeError, ValueError) as exc:
            # ValueError includes json.JSONDecodeError and a grid or filter config out of range.
            raise ValueError(f"{path} is a damaged BVM map file: {type(exc).__name__}: {exc}") from exc
    if state.dtype != np.float32:
        raise ValueError(f"{path}: state must be float32, found {state.dtype}")
    if len(remainder) != 2 or not all(math.isfinite(r) and abs(r) <= _MAX_REMAINDER_CELLS for r in remainder):
        raise ValueError(
            f"{path}: rotation_remainder_cells must hold 2 finite numbers in [-0.5, 0.5] cells, got {remainder}"
        )
    state = validate_state(state, spec, name=f"state in {path}")
    return state, spec, config, (remainder[0], remainder[1])
