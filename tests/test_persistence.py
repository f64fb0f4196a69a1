"""Atomic, umask-respecting writes, stale temporaries, and loaders of crafted map files (issue 15)."""

from __future__ import annotations

import json
import math
import os
import stat
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from bvm.grid import GridSpec
from bvm.map import BVM
import bvm.persistence as persistence

SPEC = GridSpec(n_rho=2, rho_min=1.0, rho_max=2.0, theta_range_deg=(-180.0, 180.0), d_theta_deg=90.0,
                phi_range_deg=(-10.0, 10.0), d_phi_deg=10.0)


def _mode(path):
    return stat.S_IMODE(os.stat(path).st_mode)


@pytest.fixture
def umask():
    """Sets the umask for one test and restores it."""
    old = os.umask(0o022)
    yield lambda mask: os.umask(mask)
    os.umask(old)


@pytest.mark.parametrize("mask, expected", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_a_new_map_gets_the_mode_the_umask_gives(tmp_path, umask, mask, expected):
    # Before: map.h5 was 0600 whatever the umask, while the other results were 0644.
    umask(mask)
    BVM(SPEC).save(tmp_path / "map.h5")
    persistence.write_text_atomic(tmp_path / "metrics.json", "{}")
    assert _mode(tmp_path / "map.h5") == expected == _mode(tmp_path / "metrics.json")


def test_a_replaced_file_keeps_its_mode(tmp_path, umask):
    # Before: a 0444 target became 0600.
    target = tmp_path / "map.h5"
    BVM(SPEC).save(target)
    os.chmod(target, 0o444)
    BVM(SPEC).save(target)
    assert _mode(target) == 0o444


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "a.txt"
    persistence.write_text_atomic(target, "old")
    with pytest.raises(KeyboardInterrupt):
        with persistence.atomic_file(target, "w") as fh:
            fh.write("half of the new")
            raise KeyboardInterrupt  # Ctrl-C in the middle of a write
    assert target.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["a.txt"]


def _dead_pid():
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_temporaries_of_a_killed_save_are_removed_by_the_next_save(tmp_path):
    # Before: a save killed midway left a hidden .map.h5.*.tmp (up to 281 MB) that nothing cleaned.
    stale = tmp_path / f".map.h5.{_dead_pid()}.0badc0de.tmp.h5"
    stale.write_bytes(b"\0" * 1000)
    alive = tmp_path / f".map.h5.{os.getppid()}.0badc0de.tmp.h5"  # a running process's write: kept
    alive.write_bytes(b"\0")
    other = tmp_path / ".notes.txt"
    other.write_text("not ours")
    BVM(SPEC).save(tmp_path / "map.h5")
    assert not stale.exists() and alive.exists() and other.exists()
    assert persistence.clean_stale_temps(tmp_path) == []


def test_a_save_killed_by_sigkill_leaves_no_partial_map(tmp_path):
    # A child saving a large map is killed hard midway: the final name never holds half a file.
    code = ("import sys, numpy as np; from bvm import GridSpec, BVM; "
            "m = BVM(GridSpec(d_theta_deg=0.5)); print('ready', flush=True); "
            "[m.save(sys.argv[1]) for _ in range(100)]")
    target = tmp_path / "map.h5"
    proc = subprocess.Popen([sys.executable, "-c", code, str(target)], stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "ready"
    for _ in range(200):  # until the first save has landed and another is under way
        if target.exists() and any(p.name.startswith(".map.h5.") for p in tmp_path.iterdir()):
            break
        time.sleep(0.05)
    proc.kill()
    proc.wait()
    if target.exists():
        assert BVM.load(target).spec == GridSpec(d_theta_deg=0.5)
    BVM(SPEC).save(target)  # the next save cleans what the killed one left
    assert [p.name for p in tmp_path.iterdir()] == ["map.h5"]


# --------------------------------------------------------------------- crafted files
def crafted_map(tmp_path, **attrs):
    """A map file saved by BVM.save, then with ``attrs`` written over its root attributes."""
    path = tmp_path / "m.h5"
    BVM(SPEC).save(path)
    with h5py.File(path, "r+") as f:
        for k, v in attrs.items():
            f.attrs[k] = v
    return path


@pytest.mark.parametrize("attrs, message", [
    ({"grid_spec": "{not json"}, r"m\.h5 is a damaged BVM map file: JSONDecodeError"),
    ({"grid_spec": json.dumps({**SPEC.to_dict(), "n_rho": "2"})}, r"m\.h5 .*GridSpec\.n_rho must be an integer"),
    ({"grid_spec": json.dumps({**SPEC.to_dict(), "extra": 1})}, r"m\.h5 .*unknown GridSpec keys \['extra'\]"),
    ({"filter_config": json.dumps({"eps": "0.1"})}, r"m\.h5 .*FilterConfig\.eps must be a number"),
    ({"rotation_remainder_cells": np.array([math.nan, 0.0])}, r"m\.h5: rotation_remainder_cells must hold"),
    ({"rotation_remainder_cells": np.array([0.7, 0.0])}, r"in \[-0\.5, 0\.5\] cells"),
    ({"rotation_remainder_cells": np.array([0.0])}, r"rotation_remainder_cells must hold 2"),
    ({"format_version": "1"}, r"format version '1'"),
])
def test_crafted_map_files_are_refused_with_the_file_named(tmp_path, attrs, message):
    # Before: a raw JSONDecodeError, and a NaN remainder accepted (failing later in rotate).
    with pytest.raises(ValueError, match=message):
        BVM.load(crafted_map(tmp_path, **attrs))
