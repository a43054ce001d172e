"""Preview meshes: a mesh file read (STL, or OBJ/DAE through coal), decimated to a
triangle budget and cached.

A mesh is read once at full resolution, its scale applied, decimated with
``fast_simplification`` to about :data:`DEFAULT_MAX_FACES` triangles (vertex
clustering where the quadric collapse stalls) and cached under
``$XDG_CACHE_HOME/wavesync-motion/preview/meshes/`` (keyed by the sha256 of the mesh
file, its scale and the decimation settings). A warm export therefore never parses or
decimates a full-resolution mesh. Vertices are (V, 3) float32 [m], triangles (F, 3)
uint32.
"""
from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import math
import os
from collections.abc import Sequence
from pathlib import Path

import fast_simplification
import numpy as np

from ..._errors import InputError
from ..._io import captured_native_stderr, native_excerpt, write_npz_atomic

logger = logging.getLogger(__name__)

__all__ = ["DEFAULT_MAX_FACES", "cache_root", "check_mesh", "preview_mesh"]

#: Triangle budget of one preview mesh. 2,000 keeps the G1 (35 visuals, 290k
#: triangles at full resolution) at ~65k triangles, ~1.6 MB of base64 in the page.
DEFAULT_MAX_FACES = 2000

#: Bump when the cache layout or the decimation algorithm changes.
_CACHE_VERSION = 2


def cache_root() -> Path:
    """The preview cache folder: ``$XDG_CACHE_HOME/wavesync-motion/preview`` (default ``~/.cache``)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "wavesync-motion" / "preview"


def preview_mesh(path: Path, scale: Sequence[float], max_faces: int, mesh_cache: Path,
                 where: str) -> tuple[np.ndarray, np.ndarray]:
    """A decimated mesh, vertices (V, 3) [m] with ``scale`` applied and faces (F, 3), from the cache if there."""
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise InputError(str(path), "", f"cannot read the mesh of {where} ({exc})") from None
    scale_xyz = np.asarray(scale, dtype=float)
    settings = json.dumps([_CACHE_VERSION, max_faces, scale_xyz.round(9).tolist()]).encode()
    key = hashlib.sha256(data + settings).hexdigest()[:32]
    cached = mesh_cache / f"{key}.npz"
    if cached.is_file():
        try:
            with np.load(cached, allow_pickle=False) as npz:
                vertices, faces = npz["vertices"], npz["faces"]
        except (OSError, ValueError, KeyError):
            logger.warning("ignoring unreadable preview mesh cache %s", cached)
        else:                 # the same bytes: the same verdict (an older cache may hold an empty mesh)
            check_mesh(vertices, faces, path, where)
            return vertices, faces
    if path.suffix.lower() == ".stl":
        vertices, faces = _read_stl(data, path)
        vertices = (vertices * scale_xyz).astype(np.float32)
    else:  # OBJ, DAE, ...: let coal (assimp, as Pinocchio does) read it, with the scale applied
        vertices, faces = _read_with_coal(path, scale_xyz)
    check_mesh(vertices, faces, path, where)
    vertices, faces = _decimate(vertices, faces, max_faces)
    with contextlib.suppress(OSError):
        write_npz_atomic(cached, vertices=vertices, faces=faces)
    return vertices, faces


def check_mesh(vertices: np.ndarray, faces: np.ndarray, path: Path, where: str) -> None:
    """Reject what parsed but is not a mesh: no triangle left (an empty or all-degenerate
    file, garbage that happens to parse) or a vertex that is not a finite number.

    Args:
        vertices: (V, 3) [m]; faces: (F, 3) vertex indices.
        path: the mesh file, named in the error; where: the URDF link it belongs to.

    Raises:
        InputError: one line naming the file.
    """
    if len(faces) == 0 or len(vertices) == 0:
        raise InputError(str(path), "", f"no triangles: not a mesh (the mesh of {where})")
    if not np.isfinite(vertices).all():
        raise InputError(str(path), "vertex", f"coordinates that are not finite numbers: not a mesh "
                                              f"(the mesh of {where})")


def _read_stl(data: bytes, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Binary or ASCII STL → merged vertices (V, 3) float32 and triangles (F, 3) uint32."""
    n = int.from_bytes(data[80:84], "little") if len(data) >= 84 else -1
    if n >= 0 and len(data) == 84 + 50 * n:
        rec = np.frombuffer(data, dtype=np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")]),
                            count=n, offset=84)
        corners = rec["v"].reshape(-1, 3)
    elif data.lstrip()[:5].lower() == b"solid":
        text = data.decode("ascii", errors="replace").split()
        vals = [text[i + 1:i + 4] for i, tok in enumerate(text) if tok == "vertex"]
        try:
            corners = np.array(vals, dtype=np.float32).reshape(-1, 3)
        except ValueError as exc:
            raise InputError(str(path), "vertex", f"malformed ASCII STL ({exc})") from None
        if len(corners) % 3:
            raise InputError(str(path), "facet", "ASCII STL vertex count is not a multiple of 3")
    else:
        raise InputError(str(path), "", "not a valid STL file (neither binary nor ASCII)")
    return _merge(corners.astype(np.float32))


def _merge(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangle soup (3F, 3) → shared vertices and non-degenerate triangles."""
    rows = np.ascontiguousarray(corners).view(np.dtype((np.void, 12))).ravel()
    _, first, inverse = np.unique(rows, return_index=True, return_inverse=True)
    vertices = corners[first]
    faces = inverse.reshape(-1, 3).astype(np.uint32)
    ok = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 0] != faces[:, 2])
    return vertices, faces[ok]


def _read_with_coal(path: Path, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    import coal

    with captured_native_stderr() as err:
        try:
            bvh = coal.MeshLoader().load(str(path), scale)
        except (RuntimeError, ValueError) as exc:
            failure: Exception | None = exc
        else:
            failure = None
    if failure is not None:
        detail = native_excerpt(err.text, str(failure)) or type(failure).__name__
        raise InputError(str(path), "", f"cannot read the mesh ({detail})")
    vertices = np.asarray(bvh.vertices(), dtype=np.float32)
    faces = np.array([[t[0], t[1], t[2]] for t in (bvh.tri_indices(i) for i in range(bvh.num_tris))],
                     dtype=np.uint32).reshape(-1, 3)
    return vertices, faces


def _decimate(vertices: np.ndarray, faces: np.ndarray, max_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """Quadric decimation (fast_simplification) to about ``max_faces`` triangles.

    The quadric collapse refuses to go on for a few meshes (the G1's pelvis contour stops
    at 8.9k of 19k triangles); those are then clustered on a coarsening vertex grid.
    """
    vertices = np.ascontiguousarray(vertices, dtype=np.float32)
    faces = np.ascontiguousarray(faces, dtype=np.uint32)
    if len(faces) > max_faces:
        v, f = fast_simplification.simplify(vertices, faces.astype(np.int32),
                                            target_reduction=1.0 - max_faces / len(faces))
        if len(f) > 0:
            vertices, faces = np.ascontiguousarray(v, dtype=np.float32), np.ascontiguousarray(f, dtype=np.uint32)
    if len(faces) > _CLUSTER_SLACK * max_faces:
        vertices, faces = _cluster(vertices, faces, max_faces)
    return vertices, faces


#: Decimation results above this multiple of the budget fall back to vertex clustering.
_CLUSTER_SLACK = 1.5


def _cluster(vertices: np.ndarray, faces: np.ndarray, max_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering: merge the vertices of each grid cell (coarser until within budget)."""
    diag = float(np.linalg.norm(np.ptp(vertices, axis=0))) or 1.0
    cells = 4.0 * math.sqrt(max_faces)  # a surface of n×n cells has ~2n² triangles; start finer
    while True:
        cell = diag / cells
        ijk = np.floor((vertices - vertices.min(axis=0)) / cell).astype(np.int64)
        keys = (ijk[:, 0] * (1 << 21) + ijk[:, 1]) * (1 << 21) + ijk[:, 2]
        _, inverse = np.unique(keys, return_inverse=True)
        counts = np.bincount(inverse).astype(np.float32)
        merged = np.stack([np.bincount(inverse, vertices[:, k]) for k in range(3)], axis=1) / counts[:, None]
        f = inverse[faces]
        f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
        fs = np.sort(f, axis=1).astype(np.int64)
        _, first = np.unique((fs[:, 0] * (1 << 21) + fs[:, 1]) * (1 << 21) + fs[:, 2], return_index=True)
        f = f[np.sort(first)]
        if len(f) <= max_faces or cells <= 8:
            return merged.astype(np.float32), f.astype(np.uint32)
        cells /= 1.25
