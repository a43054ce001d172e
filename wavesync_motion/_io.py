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
import io
import json
import math
import os
import re
import shutil
import sys
import tempfile
import zipfile
from collections.abc import Callable, Iterator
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
              object_pairs_hook: Callable[[list[tuple[str, Any]]], Any] | None = None) -> Any:
    """Read and parse a JSON file given by the user (see :func:`parse_json`).

    Args:
        path: the file.
        source: the name in error messages (default: ``path``).
        encoding: the text encoding (``"utf-8-sig"`` also accepts a byte-order mark).
        object_pairs_hook: as for :func:`json.loads`.

    Raises:
        InputError: an unreadable file or a malformed document, naming the file.
    """
    source = str(path) if source is None else source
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
