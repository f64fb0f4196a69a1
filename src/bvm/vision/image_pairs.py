"""Find the left/right image pairs of a calibration folder, whatever the common naming.

Understood layouts (case-insensitive; png, jpg, jpeg, bmp, tif, tiff):

- one folder, the side as a word in the name: ``left01.jpg`` / ``right01.jpg``,
  ``left_01.png`` / ``right_01.png``, ``img_left_3.png`` / ``img_right_3.png``,
  ``01_left.png`` / ``01_right.png``;
- one folder, the side as a single letter set off by ``_``, ``-`` or ``.`` or at the start
  before a digit: ``L_0001.png`` / ``R_0001.png``, ``L0001.png`` / ``R0001.png``,
  ``0001_l.png`` / ``0001_r.png``;
- two sub-folders with the same file names: ``left/`` + ``right/``, ``L/`` + ``R/``,
  ``cam0/`` + ``cam1/``, ``image_0/`` + ``image_1/``.

Images are paired by the rest of their name; files of one side without a partner are
reported (:attr:`ImagePairs.unpaired`).

>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> for n in ("left01.jpg", "right01.jpg", "left02.jpg", "right02.jpg", "left03.jpg"):
...     _ = (d / n).write_bytes(b"")
>>> p = find_image_pairs(d)
>>> [(a.name, b.name) for a, b in p.pairs], [u.name for u in p.unpaired]
([('left01.jpg', 'right01.jpg'), ('left02.jpg', 'right02.jpg')], ['left03.jpg'])
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

__all__ = ["IMAGE_SUFFIXES", "ImagePairs", "find_image_pairs", "natural_key"]

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")
#: Sub-folder name pairs (left, right), tried in this order.
_SUBFOLDERS = (("left", "right"), ("l", "r"), ("cam0", "cam1"), ("image_0", "image_1"), ("image_00", "image_01"))
#: Side words anywhere in the name, then single letters set off by a separator (or at the start before a digit).
_WORD = re.compile(r"(left|right)", re.IGNORECASE)
_LETTER = re.compile(r"(?:^|(?<=[_\-.]))([lr])(?=[_\-.]|\d|$)", re.IGNORECASE)
_SIDE = {"left": 0, "right": 1, "l": 0, "r": 1}


@dataclass(frozen=True)
class ImagePairs:
    """The pairs found (left path, right path), sorted naturally, and how they were found."""

    pairs: tuple[tuple[Path, Path], ...]
    layout: str
    unpaired: tuple[Path, ...]


def natural_key(name: str) -> tuple:
    """Sort key that orders ``img2`` before ``img10``.

    >>> sorted(["a10", "a2", "a1"], key=natural_key)
    ['a1', 'a2', 'a10']
    """
    return tuple(int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", name))


def _images(folder: Path) -> list[Path]:
    return [f for f in folder.iterdir() if f.is_file() and f.suffix.lower() in IMAGE_SUFFIXES]


def _pair_by_pattern(files: list[Path], pattern: re.Pattern) -> tuple[list[tuple[Path, Path]], list[Path]]:
    sides: list[dict[str, Path]] = [{}, {}]
    for f in files:
        matches = list(pattern.finditer(f.stem))
        if len(matches) != 1:  # no side token, or an ambiguous name such as "left_right_01"
            continue
        m = matches[0]
        key = (f.stem[:m.start()] + "\0" + f.stem[m.end():]).lower() + f.suffix.lower()
        sides[_SIDE[m.group(1).lower()]][key] = f
    common = sorted(set(sides[0]) & set(sides[1]), key=natural_key)
    unpaired = [f for s in sides for k, f in s.items() if k not in common]
    return [(sides[0][k], sides[1][k]) for k in common], sorted(unpaired, key=lambda p: natural_key(p.name))


def find_image_pairs(folder: str | Path) -> ImagePairs:
    """The stereo pairs in ``folder`` (module doc); raises ``ValueError`` naming what it saw if none."""
    root = Path(folder)
    if not root.is_dir():
        raise ValueError(f"{root} is not a folder")
    subdirs = {d.name.lower(): d for d in root.iterdir() if d.is_dir()}
    for a, b in _SUBFOLDERS:
        if a in subdirs and b in subdirs:
            left = {f.name.lower(): f for f in _images(subdirs[a])}
            right = {f.name.lower(): f for f in _images(subdirs[b])}
            common = sorted(set(left) & set(right), key=natural_key)
            if common:
                unpaired = [f for d in (left, right) for k, f in d.items() if k not in common]
                return ImagePairs(tuple((left[k], right[k]) for k in common), f"{subdirs[a].name}/ + {subdirs[b].name}/",
                                  tuple(sorted(unpaired, key=lambda p: natural_key(p.name))))
    files = _images(root)
    for pattern, layout in ((_WORD, "left*/right* names"), (_LETTER, "L/R-letter names")):
        pairs, unpaired = _pair_by_pattern(files, pattern)
        if pairs:
            return ImagePairs(tuple(pairs), layout, tuple(unpaired))
    seen = ", ".join(sorted((f.name for f in files), key=natural_key)[:5]) or "no image files"
    dirs = ", ".join(sorted(subdirs)[:5])
    raise ValueError(
        f"no left/right image pairs in {root} (saw {seen}{'; folders ' + dirs if dirs else ''}); name them "
        "left01.jpg/right01.jpg, left_01.png/right_01.png, L_0001.png/R_0001.png, or put them in "
        "left/ + right/ (or L/ + R/, cam0/ + cam1/) sub-folders with the same file names"
    )
