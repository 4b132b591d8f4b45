"""Maps from real voxel volumes: a thresholded scan saved as .npy, or a Moving AI Lab .3dmap file.

The path from a file to a data set: `load_volume` -> `prepare` (crop a box, then max-pool down to the
map size: a coarse voxel is blocked if any fine voxel in it is) -> `dataset.mapset_from_volumes`, which plans
each map's optimal path and draws its start set as `dataset.generate` does for random maps. A map
that the paper's setting cannot use (start or target blocked, no path, too few free start cells) is
refused with the reason, never silently edited: clearing the two corners is the caller's choice.

.3dmap (Moving AI Lab 3D voxel benchmarks, e.g. Warframe): a header line `voxel X Y Z`, then one
line `x y z` per blocked voxel, zero-based, 0 <= x < X. Blank lines and extra spaces are allowed;
anything else is an error naming the file, the line and the reason. A voxel listed twice is blocked.
The lines are parsed by one compiled pass over the file's bytes (faster than np.loadtxt); a map of
more than MAX_MAP_VOXELS is refused from its header, before anything is allocated.
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Sequence
from pathlib import Path

import numba
import numpy as np

from swarm_ppo.core.atomic import atomic_write
from swarm_ppo.core.config import ConfigError, DatasetError

SUFFIXES = (".npy", ".3dmap")
_HEADER = re.compile(rb"\s*voxel\s+(-?[0-9]+)\s+(-?[0-9]+)\s+(-?[0-9]+)\s*")
_LINE = re.compile(rb"([^\r\n]*)(\r\n|\r|\n|$)")
# The largest map a file may describe, checked before anything is allocated: 2**30 voxels (1024^3) is a
# 1 GiB occupancy volume and 16 GiB of planner workspace (docs/maps.md), 16x the largest Warframe map.
MAX_MAP_VOXELS = 1 << 30


class MapFileError(DatasetError):
    """A map file that does not parse; the message reads `file:line: why` (a DatasetError, so a ValueError)."""


# ---------------------------------------------------------------- reading files
def load_volume(path: str | os.PathLike) -> np.ndarray:
    """(X, Y, Z) bool occupancy (True = blocked) of a .npy or .3dmap file."""
    path = Path(path)
    if path.suffix not in SUFFIXES:
        raise MapFileError(f"{path}: unknown map file type {path.suffix!r}; expected one of {', '.join(SUFFIXES)}")
    if not path.is_file():
        raise MapFileError(f"{path}: no such file")
    return _read_npy(path) if path.suffix == ".npy" else _read_3dmap(path)


def _read_npy(path: Path) -> np.ndarray:
    try:
        array = np.load(path, mmap_mode="r", allow_pickle=False)  # the shape first, the voxels once it is checked
    except Exception as exc:  # NumPy raises several types on truncated or foreign bytes
        raise MapFileError(f"{path}: unreadable ({type(exc).__name__}: {exc})") from None
    if array.ndim != 3 or min(array.shape) < 1:
        raise MapFileError(f"{path}: expected a 3-D (X, Y, Z) array, got shape {array.shape}")
    if array.size > MAX_MAP_VOXELS:
        raise MapFileError(f"{path}: the {'x'.join(map(str, array.shape))} map has {array.size:,} voxels, more "
                           f"than the limit of {MAX_MAP_VOXELS:,} (volumes.MAX_MAP_VOXELS)")
    array = np.array(array)
    if array.dtype == bool:
        return array
    if not np.issubdtype(array.dtype, np.integer):
        raise MapFileError(f"{path}: expected a boolean or 0/1 integer array, got dtype {array.dtype} "
                           "(threshold the volume first, e.g. np.save(path, volume > level))")
    stray = array[(array != 0) & (array != 1)]
    if stray.size:
        raise MapFileError(f"{path}: a 0/1 occupancy array holds the value {stray[0]}")
    return array.astype(bool)


def _read_3dmap(path: Path) -> np.ndarray:
    raw = path.read_bytes()
    if not raw.isascii():
        try:
            raw.decode("utf-8")
        except UnicodeDecodeError:
            raise MapFileError(f"{path}: not a text file") from None
    pos, n = 0, 1
    while True:  # the header is the first line that is not blank
        line = _LINE.match(raw, pos)
        if line.group(1).strip() or line.end() == len(raw):
            break
        pos, n = line.end(), n + 1
    header = line.group(1)
    if not header.strip():
        raise MapFileError(f"{path}:1: expected the header 'voxel X Y Z', the file is empty")
    match = _HEADER.fullmatch(header)
    if not match or min(int(g) for g in match.groups()) < 1:
        raise MapFileError(f"{path}:{n}: expected the header 'voxel X Y Z' with three positive integers, "
                           f"got {_text(header)!r}")
    shape = tuple(int(g) for g in match.groups())
    if math.prod(shape) > MAX_MAP_VOXELS:
        raise MapFileError(f"{path}:{n}: the header's {shape[0]}x{shape[1]}x{shape[2]} map has {math.prod(shape):,} "
                           f"voxels, more than the limit of {MAX_MAP_VOXELS:,} (volumes.MAX_MAP_VOXELS)")
    volume = np.zeros(shape, dtype=bool)
    status, n, start, voxel = _fill_volume(np.frombuffer(raw, np.uint8), line.end(), n + 1, volume.reshape(-1),
                                           *shape)
    if status == _SYNTAX:
        raise MapFileError(f"{path}:{n}: expected three integers 'x y z', got {_text(_LINE.match(raw, start)[1])!r}")
    if status == _OUTSIDE:
        raise MapFileError(f"{path}:{n}: voxel {tuple(int(c) for c in voxel)} lies outside the "
                           f"{shape[0]}x{shape[1]}x{shape[2]} map of the header (coordinates are 0-based)")
    return volume


def _text(line: bytes) -> str:
    return line.decode("utf-8", errors="replace").strip()


_OK, _SYNTAX, _OUTSIDE = 0, 1, 2


@numba.njit(cache=True)
def _fill_volume(buf, pos, line, flat, nx, ny, nz):
    """Block the voxel of every line `x y z` of buf[pos:] (line numbers from `line`) in the flat volume.

    Returns (status, line number, offset of that line, voxel): _OK, or the first line that is not three
    integers (_SYNTAX) or lists a voxel outside the map (_OUTSIDE). One pass in compiled code: maps run
    to millions of lines, and this reads them at about the speed of np.loadtxt or faster (docs/maps.md)."""
    n = buf.shape[0]
    voxel = np.zeros(3, np.int64)
    i = pos
    while i < n:
        start = i
        count = 0
        while i < n and buf[i] != 10 and buf[i] != 13:  # \n and \r end a line
            c = buf[i]
            if c == 32 or c == 9 or c == 11 or c == 12:  # space, \t, \v, \f
                i += 1
                continue
            negative = c == 45  # '-'
            if negative:
                i += 1
            if count == 3 or i >= n or not 48 <= buf[i] <= 57:
                return _SYNTAX, line, start, voxel
            value = 0
            while i < n and 48 <= buf[i] <= 57:
                if value < 1 << 58:  # saturate rather than overflow: such a voxel is outside the map anyway
                    value = value * 10 + (buf[i] - 48)
                i += 1
            if i < n and not (buf[i] == 32 or 9 <= buf[i] <= 13):  # a token ends at white space or a line end
                return _SYNTAX, line, start, voxel
            voxel[count] = -value if negative else value
            count += 1
        if count == 3:
            x, y, z = voxel[0], voxel[1], voxel[2]
            if x < 0 or y < 0 or z < 0 or x >= nx or y >= ny or z >= nz:
                return _OUTSIDE, line, start, voxel
            flat[(x * ny + y) * nz + z] = True
        elif count:
            return _SYNTAX, line, start, voxel
        if i < n:
            i += 2 if buf[i] == 13 and i + 1 < n and buf[i + 1] == 10 else 1
        line += 1
    return _OK, line, i, voxel


def save_3dmap(volume: np.ndarray, path: str | os.PathLike) -> Path:
    """Write a (X, Y, Z) occupancy volume in the .3dmap format (x-major order of the blocked voxels), atomically."""
    path = Path(path)
    volume = np.ascontiguousarray(volume, dtype=bool)
    width = len(str(max(volume.shape) - 1))
    body = _format_voxels(volume, int(np.count_nonzero(volume)) * (3 * width + 3))
    with atomic_write(path) as fh:
        fh.write(f"voxel {' '.join(str(s) for s in volume.shape)}\n".encode())
        fh.write(body.tobytes())
    return path


@numba.njit(cache=True)
def _format_voxels(volume, capacity):
    """The lines `x y z\\n` of the blocked voxels as ASCII bytes (compiled: maps have millions of them)."""
    out = np.empty(capacity, np.uint8)
    digits = np.empty(20, np.uint8)
    k = 0
    nx, ny, nz = volume.shape
    for x in range(nx):
        for y in range(ny):
            for z in range(nz):
                if not volume[x, y, z]:
                    continue
                for axis, value in enumerate((x, y, z)):
                    d = 0
                    while True:
                        digits[d] = 48 + value % 10
                        value //= 10
                        d += 1
                        if value == 0:
                            break
                    for j in range(d - 1, -1, -1):
                        out[k] = digits[j]
                        k += 1
                    out[k] = 32 if axis < 2 else 10  # a space between coordinates, a newline after the last
                    k += 1
    return out[:k]


# ---------------------------------------------------------------- crop and down-sample
def crop_box(volume: np.ndarray, box: Sequence[int]) -> np.ndarray:
    """The sub-volume of `box` = (x0, y0, z0, sx, sy, sz): origin and extent, inside the volume."""
    if len(box) != 6:
        raise ConfigError(f"crop={list(box)} must be six integers: origin x0 y0 z0, then extent sx sy sz")
    origin, extent = np.array(box[:3]), np.array(box[3:])
    if (origin < 0).any() or (extent < 1).any() or (origin + extent > volume.shape).any():
        raise ConfigError(f"crop={list(box)} does not fit the {list(volume.shape)} volume: the box needs "
                          "origin >= 0, extent >= 1 and origin + extent <= the volume's shape per axis")
    x0, y0, z0 = origin
    sx, sy, sz = extent
    return volume[x0:x0 + sx, y0:y0 + sy, z0:z0 + sz]


def downsample(volume: np.ndarray, size: Sequence[int]) -> np.ndarray:
    """Max-pool a (X, Y, Z) occupancy volume down to `size` by integer factors X/size[0], ...

    Max-pool keeps every obstacle: a coarse voxel is blocked if any fine voxel in it is, so a coarse
    path never crosses a blocked fine voxel (thin walls survive; thin free channels may close).
    """
    size = tuple(int(s) for s in size)
    if len(size) != 3 or any(s < 1 or v % s for v, s in zip(volume.shape, size, strict=True)):
        raise ConfigError(f"size={list(size)} cannot be reached from the {list(volume.shape)} volume: each "
                          "extent must divide the volume's by an integer factor (crop the volume first)")
    (x, y, z), (fx, fy, fz) = size, (v // s for v, s in zip(volume.shape, size, strict=True))
    return volume.reshape(x, fx, y, fy, z, fz).any(axis=(1, 3, 5))


def prepare(volume: np.ndarray, crop: Sequence[int] | None = None, size: Sequence[int] | None = None) -> np.ndarray:
    """Crop (if a box is given), then down-sample to `size` (if given): (X, Y, Z) bool."""
    volume = np.asarray(volume, dtype=bool)
    if crop is not None:
        volume = crop_box(volume, crop)
    return volume if size is None else downsample(volume, size)
