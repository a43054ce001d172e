"""File input and output.

Output is atomic: write to a temporary file in the target's folder, then rename; a
reader never sees a half-written file and a failed write leaves nothing behind.
Input: :func:`read_json` / :func:`parse_json` read every JSON file a user gives,
turning any malformed document (bad syntax, nesting too deep for the parser, an
integer literal too long to convert) into one :class:`InputError` naming the file;
:func:`as_float` and :func:`brief` help validate the numbers inside.
:func:`captured_native_stderr` and :func:`native_excerpt` keep what C++ libraries
print (urdfdom, coal) out of the terminal and condense it into one line.
"""
from __future__ import annotations

import contextlib
import errno
import glob
import io
import json
import logging
import math
import os
import re
import shutil
import signal
import sys
import tempfile
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np

from . import limits
from ._errors import InputError, OutputError

logger = logging.getLogger(__name__)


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
        try:
            yield tmp_path
            os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual mode
            os.replace(tmp_path, path)
        except OSError as exc:                     # disk full, read-only, permissions: one line
            raise OutputError(path, exc) from None
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


STAGING_TAG = ".wavesync-staging-"
"""Staging folders are siblings of the output folder: ``.<out>.wavesync-staging-<pid>-<random>``."""
OLD_TAG = ".wavesync-old-"
"""The replaced output folder, for the instant of the swap: ``.<out>.wavesync-old-<pid>-<random>``."""
OWNED_MARKERS = ("schedule.json", "manifest.json", ("speech.wav", "timings.json"))
"""An existing folder is a wavesync output folder (and may be replaced as a whole) when
it holds one of these files (or both of a pair)."""
KILL_AT_ENV = "WAVESYNC_KILL_AT"
"""Test hook: a process whose environment names a stage here kills itself (SIGKILL)
when it reaches that stage (:func:`stage_hook`), so tests can check what a crash
there leaves behind."""


def stage_hook(name: str) -> None:
    """The test hook of :data:`KILL_AT_ENV` (does nothing unless the variable names ``name``)."""
    if os.environ.get(KILL_AT_ENV) == name:
        os.kill(os.getpid(), signal.SIGKILL)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:       # someone else's live process
        return True
    return True


def _owner_pid(name: str, tag: str) -> int | None:
    try:
        return int(name.split(tag, 1)[1].split("-", 1)[0])
    except (IndexError, ValueError):
        return None


def clean_stale(out_dir: str | os.PathLike) -> None:
    """Remove what killed runs left beside ``out_dir``: staging folders whose process is
    gone, and a replaced folder whose swap did not finish (put back when ``out_dir``
    is missing, so the old complete outputs return; else removed). Also removes the
    staging folders that older versions kept inside ``out_dir``."""
    out = Path(out_dir).absolute()
    parent = out.parent
    if not parent.is_dir():
        return
    for tag in (OLD_TAG, STAGING_TAG):
        for p in sorted(parent.glob(f".{glob.escape(out.name)}{tag}*")):
            pid = _owner_pid(p.name, tag)
            if pid is not None and pid != os.getpid() and _alive(pid):
                continue
            if tag == OLD_TAG and not out.exists():
                with contextlib.suppress(OSError):
                    os.rename(p, out)
                    logger.warning("%s: restored the outputs of an interrupted run", out)
                    continue
            shutil.rmtree(p, ignore_errors=True)
    if out.is_dir():
        for p in out.glob(f"{STAGING_TAG}*"):
            shutil.rmtree(p, ignore_errors=True)


def _is_owned(folder: Path) -> bool:
    for m in OWNED_MARKERS:
        names = (m,) if isinstance(m, str) else m
        if all((folder / n).is_file() for n in names):
            return True
    return False


def check_output_folder(out_dir: str | os.PathLike) -> None:
    """Whether ``out_dir`` may be written: absent, empty, or a wavesync output folder
    (which is then replaced as a whole), inside a folder that can be created.

    Raises:
        InputError: naming the folder (not a folder; a foreign non-empty folder;
            unwritable parent).
    """
    out = Path(out_dir)
    if out.exists():
        if not out.is_dir():
            raise InputError(out, "", "exists and is not a folder")
        try:
            empty = not any(p for p in out.iterdir() if not p.name.startswith(STAGING_TAG))
        except OSError as exc:
            raise InputError(out, "", f"cannot read it ({exc.strerror or exc})") from None
        if not empty and not _is_owned(out):
            raise InputError(out, "", "exists and is not a wavesync output folder (no schedule.json, "
                                      "manifest.json or speech.wav + timings.json): choose a new or empty folder")
    parent = out.absolute().parent
    probe = parent
    while not probe.exists() and probe != probe.parent:
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        raise InputError(parent, "", "cannot create the output folder here (not a writable folder)")


@contextlib.contextmanager
def staged_outputs(out_dir: str | os.PathLike, *, replace: bool = True) -> Iterator[Path]:
    """Write a set of output files all or nothing.

    Yields a staging folder beside ``out_dir`` (same filesystem, so the renames are
    atomic), created only now. When the block succeeds:

    * ``replace`` (outputs of a command): ``out_dir`` becomes the staging folder as a
      whole: a new folder is one rename; an existing one (absent, empty or a wavesync
      output folder, :func:`check_output_folder`) is renamed aside, the staging
      folder renamed into place, the old one removed. Old and new files never mix.
    * not ``replace`` (a library folder, which keeps other files; created at once):
      every staged file still in the staging folder is renamed into ``out_dir``
      (each rename atomic).

    On any exception the staging folder is removed and ``out_dir`` is as it was. A
    process killed at any point leaves ``out_dir`` absent, complete from before, or
    complete from this run; the next run cleans up (:func:`clean_stale`).

    Raises:
        InputError: ``out_dir`` may not be written (see :func:`check_output_folder`).
        OutputError: an I/O error (disk full, read-only, permissions) while writing.
    """
    out = Path(out_dir).absolute()
    clean_stale(out)
    if replace:
        check_output_folder(out)
    try:
        (out.parent if replace else out).mkdir(parents=True, exist_ok=True)
        staging = Path(tempfile.mkdtemp(prefix=f".{out.name}{STAGING_TAG}{os.getpid()}-", dir=out.parent))
    except OSError as exc:
        raise _unwritable(out.parent, exc) from None
    try:
        try:
            yield staging
            stage_hook("staged")
            if replace:
                _swap(staging, out)
            else:
                out.mkdir(exist_ok=True)
                for f in sorted(staging.iterdir()):
                    if f.is_file():
                        os.replace(f, out / f.name)
        except OSError as exc:
            raise OutputError(getattr(exc, "filename", None) or out, exc) from None
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _swap(staging: Path, out: Path) -> None:
    """Put ``staging`` in the place of ``out`` (see :func:`staged_outputs`)."""
    os.chmod(staging, 0o777 & ~_umask())           # mkdtemp makes 0700; give the usual mode
    for _ in range(3):                             # a concurrent run may swap in between
        if out.is_dir() and not any(out.iterdir()):
            with contextlib.suppress(OSError):
                out.rmdir()
        if not out.exists():
            try:
                os.rename(staging, out)
                return
            except OSError as exc:
                if exc.errno not in (errno.EEXIST, errno.ENOTEMPTY):
                    raise
                continue
        old = Path(tempfile.mkdtemp(prefix=f".{out.name}{OLD_TAG}{os.getpid()}-", dir=out.parent))
        os.rmdir(old)
        try:
            os.rename(out, old)
        except FileNotFoundError:
            continue
        stage_hook("swapped")
        try:
            os.rename(staging, out)
        except OSError:
            os.rename(old, out)                    # put the old outputs back
            raise
        shutil.rmtree(old, ignore_errors=True)
        return
    raise OSError(errno.EBUSY, "another run kept replacing the folder", str(out))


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
    _check_npz_members(path)
    try:
        return np.load(path, allow_pickle=False)
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise InputError(path, "", f"not a readable .npz archive ({exc.__class__.__name__}: {exc})") from None


def _check_npz_members(path: Path) -> None:
    """Every member's declared size and its array header, before anything is loaded.

    The zip directory gives each member's uncompressed size (the reader never
    inflates more than that, so a zip bomb is caught here), and the ``.npy`` header
    gives the array's shape and dtype: both must stay within ``NPZ_MEMBER_BYTES``,
    and the array must fit in its member.

    Raises:
        InputError: naming the file and the member.
    """
    try:
        with zipfile.ZipFile(path) as zf:
            for info in zf.infolist():
                field = info.filename.removesuffix(".npy")
                limits.check("NPZ_MEMBER_BYTES", info.file_size, path, field, f"{info.file_size:,} bytes")
                if not info.filename.endswith(".npy"):
                    continue
                with zf.open(info) as f:
                    version = np.lib.format.read_magic(f)
                    header = (np.lib.format.read_array_header_1_0 if version == (1, 0)
                              else np.lib.format.read_array_header_2_0)
                    shape, _, dtype = header(f)
                need = int(np.prod(shape, dtype=object)) * dtype.itemsize
                limits.check("NPZ_MEMBER_BYTES", need, path, field, f"an array of {need:,} bytes")
                if need > info.file_size:
                    raise InputError(path, field, f"the header claims {need:,} bytes of data, the member holds "
                                                  f"{info.file_size:,}")
    except (zipfile.BadZipFile, OSError, ValueError, EOFError) as exc:
        raise InputError(path, "", f"not a readable .npz archive ({exc.__class__.__name__}: {exc})") from None


def parse_json(text: str, source: str | os.PathLike, *,
               object_pairs_hook: Callable[[list[tuple[str, Any]]], Any] | None = None) -> Any:
    """Parse a JSON document given by the user.

    Args:
        text: the document.
        source: the file (or other origin) named in error messages.
        object_pairs_hook: as for :func:`json.loads`.

    Raises:
        InputError: invalid JSON (with the line and column), arrays/objects nested
            too deeply for the parser (with where the nesting gets too deep), or an
            integer literal longer than Python converts (``sys.get_int_max_str_digits``).
    """
    try:
        return json.loads(text, object_pairs_hook=object_pairs_hook)
    except json.JSONDecodeError as exc:
        raise InputError(source, "", f"invalid JSON (line {exc.lineno}, column {exc.colno}): {exc.msg}") from None
    except RecursionError:
        line, column, depth = _deepest_point(text)
        raise InputError(source, "", f"invalid JSON (line {line}, column {column}): arrays/objects nested too "
                                     f"deeply ({depth} levels)") from None
    except ValueError as exc:  # e.g. "Exceeds the limit (4300 digits) for integer string conversion"
        raise InputError(source, "", f"invalid JSON: {exc}") from None


def read_json(path: str | os.PathLike, source: str | os.PathLike | None = None, *, encoding: str = "utf-8",
              object_pairs_hook: Callable[[list[tuple[str, Any]]], Any] | None = None,
              max_bytes: str = "json") -> Any:
    """Read and parse a JSON file given by the user (see :func:`parse_json`).

    Args:
        path: the file.
        source: the name in error messages (default: ``path``).
        encoding: the text encoding (``"utf-8-sig"`` also accepts a byte-order mark).
        object_pairs_hook: as for :func:`json.loads`.
        max_bytes: which size limit applies (:mod:`.limits`): ``"json"`` (``JSON_BYTES``)
            or ``"script"`` (``SCRIPT_BYTES``); checked before the file is read.

    Raises:
        InputError: an unreadable, too large or malformed file, naming the file.
    """
    source = str(path) if source is None else source
    try:
        size = Path(path).stat().st_size
    except OSError as exc:
        raise InputError(source, "", f"cannot read: {exc}") from None
    limits.check("SCRIPT_BYTES" if max_bytes == "script" else "JSON_BYTES", size, source, "",
                 f"{size:,} bytes")
    try:
        text = Path(path).read_text(encoding=encoding)
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(source, "", f"cannot read: {exc}") from None
    return parse_json(text, source, object_pairs_hook=object_pairs_hook)


def _deepest_point(text: str) -> tuple[int, int, int]:
    """(line, column, depth) of the first deepest bracket of a JSON text (strings skipped)."""
    depth = best = 0
    best_at = 0
    in_string = escaped = False
    for i, ch in enumerate(text):
        if in_string:
            if escaped:
                escaped = False
            elif ch == "\\":
                escaped = True
            elif ch == '"':
                in_string = False
        elif ch == '"':
            in_string = True
        elif ch in "[{":
            depth += 1
            if depth > best:
                best, best_at = depth, i
        elif ch in "]}":
            depth -= 1
    line = text.count("\n", 0, best_at) + 1
    column = best_at - (text.rfind("\n", 0, best_at) + 1) + 1
    return line, column, best


def as_float(value: Any) -> float | None:
    """A JSON number as a float: None when ``value`` is not a number (or is a bool);
    an integer too large for a float becomes ±inf (so range checks reject it)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    try:
        return float(value)
    except OverflowError:
        return math.inf if value > 0 else -math.inf


def brief(value: Any, limit: int = 40) -> str:
    """``repr(value)`` for a one-line message: an integer of many digits is described
    by its length, anything longer than ``limit`` characters is cut with an ellipsis."""
    if isinstance(value, int) and not isinstance(value, bool) and value.bit_length() > 64:
        try:
            return f"an integer of {len(str(abs(value)))} digits"
        except ValueError:  # beyond sys.get_int_max_str_digits
            return f"an integer of about {int(value.bit_length() * math.log10(2)) + 1} digits"
    text = repr(value)
    return text if len(text) <= limit else text[:limit] + "…"


class NativeOutput:
    """What native code wrote to stderr inside :func:`captured_native_stderr` (``text``,
    filled in when the block ends)."""

    def __init__(self) -> None:
        self.text = ""


@contextlib.contextmanager
def captured_native_stderr() -> Iterator[NativeOutput]:
    """Capture what is written to file descriptor 2 while the block runs.

    C and C++ libraries (urdfdom, coal's mesh loader) print straight to the process's
    stderr, bypassing ``sys.stderr``; for the block, descriptor 2 points at a
    temporary file (no pipe: a long message cannot block the writer), restored
    afterwards, also on an exception. Descriptor 2 is process-wide, so anything
    another thread prints meanwhile is captured too. When descriptor 2 cannot be
    duplicated (closed), nothing is captured.
    """
    out = NativeOutput()
    if sys.stderr is not None:
        sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:
        yield out
        return
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        try:
            yield out
        finally:
            if sys.stderr is not None:
                sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            out.text = tmp.read().decode("utf-8", "replace")


# Lines of a native message that say where in the C++ source it came from.
_NATIVE_NOISE = re.compile(r"^(from file:|in function:|at line\b|hint:)", re.IGNORECASE)
_NATIVE_PREFIX = re.compile(r"^(error|warning|message)\s*:\s*", re.IGNORECASE)


def native_excerpt(*texts: str, limit: int = 300) -> str:
    """One line from native messages: their lines without source locations and hints,
    ``Error:`` / ``message:`` prefixes dropped, duplicates removed, joined by "; "
    and cut to ``limit`` characters."""
    lines: list[str] = []
    for text in texts:
        for line in text.splitlines():
            line = line.strip()
            if not line or _NATIVE_NOISE.match(line):
                continue
            line = _NATIVE_PREFIX.sub("", line)
            if line and line not in lines:
                lines.append(line)
    out = "; ".join(lines)
    return out if len(out) <= limit else out[:limit - 1] + "…"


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
