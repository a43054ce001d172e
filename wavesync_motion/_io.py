"""Atomic file output: write to a temporary file in the target's folder, then rename.

A reader never sees a half-written file and a failed write leaves nothing behind.
"""
from __future__ import annotations

import contextlib
import io
import json
import os
import shutil
import tempfile
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from ._errors import InputError


def _unwritable(path: Path, exc: OSError) -> InputError:
    return InputError(path, "", f"cannot write here ({exc.strerror or exc})")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path next to ``path``; rename it onto ``path`` on success.

    On any exception the temporary file is removed and ``path`` is untouched. A
    folder that cannot be created or written is an :class:`InputError` naming it.
    ``suffix`` defaults to ``path``'s own suffix (some writers, e.g. numpy, care).
    """
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=suffix if suffix is not None else path.suffix,
                                   dir=path.parent)
    except OSError as exc:
        raise _unwritable(path.parent, exc) from None
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual mode
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


@contextlib.contextmanager
def staged_outputs(out_dir: str | os.PathLike) -> Iterator[Path]:
    """Write a set of output files all or nothing.

    Yields a staging folder inside ``out_dir``; when the block succeeds, every file in
    it is renamed into ``out_dir`` (each rename atomic). On any exception the staging
    folder is removed, ``out_dir``'s earlier files are untouched, and ``out_dir``
    itself is removed again if this call created it. A folder that cannot be
    created or written is an :class:`InputError` naming it.
    """
    out = Path(out_dir)
    created = not out.exists()
    try:
        out.mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=".wavesync-staging-", dir=out))
    except OSError as exc:
        raise _unwritable(out, exc) from None
    try:
        yield staging
        for f in sorted(staging.iterdir()):
            if f.is_file():
                os.replace(f, out / f.name)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        if created:
            with contextlib.suppress(OSError):
                out.rmdir()  # only if empty
        raise
    shutil.rmtree(staging, ignore_errors=True)


def open_npz(path: str | os.PathLike):
    """Open an ``.npz`` archive for reading (``allow_pickle=False``).

    A missing file, a file that is not a zip archive (a text file, a single ``.npy``
    array) or a truncated archive is an :class:`InputError` naming the file.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "", "file not found")
    if not zipfile.is_zipfile(path):
        raise InputError(path, "", "not an .npz archive (no zip signature: a text file or a single .npy array?)")
    try:
        return np.load(path, allow_pickle=False)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise InputError(path, "", f"not a readable .npz archive ({exc.__class__.__name__}: {exc})") from None


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    write_bytes_atomic(path, text.encode("utf-8"))


def write_json_atomic(path: str | os.PathLike, obj: Any) -> None:
    """Write ``obj`` as indented, key-sorted JSON (deterministic bytes) atomically."""
    write_text_atomic(path, json.dumps(obj, indent=2, sort_keys=True, allow_nan=False) + "\n")


def write_npz_atomic(path: str | os.PathLike, **arrays: Any) -> None:
    """Write arrays to an uncompressed ``.npz`` atomically, with deterministic bytes.

    ``np.savez`` stamps zip entries with the current time; we write through an
    in-memory buffer and fix the timestamps so the same arrays give the same file.
    """
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:
        for name in sorted(arrays):
            arr = np.asanyarray(arrays[name])
            member = io.BytesIO()
            np.lib.format.write_array(member, arr, allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            zf.writestr(info, member.getvalue())
    write_bytes_atomic(path, buf.getvalue())
