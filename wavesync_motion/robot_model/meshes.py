"""Mesh resolution: the files a URDF's ``<mesh filename>`` values name, found once.

``package://pkg/rel`` (and Gazebo's ``model://``) is searched in the URDF's
ancestors, ``ROS_PACKAGE_PATH``, ``AMENT_PREFIX_PATH`` and example-robot-data
(:func:`package_roots`); any other path is read relative to the URDF's own folder.
Every native loader (Pinocchio's geometry, PlaCo, the preview) reads the URDF as
:func:`urdf_with_resolved_meshes` rewrites it, every mesh path absolute, so all of
them find the same files, and a missing mesh is one :class:`~._errors.ProfileError`
line naming the URDF, the link and the places looked in
(:func:`mesh_not_found`), before any C++ code runs. :func:`native_loading` turns
what that C++ code prints and raises into the same one-line errors.
"""
from __future__ import annotations

import contextlib
import logging
import os
import re
from collections.abc import Iterator, Sequence
from pathlib import Path

from .. import _paths
from .._errors import InputError, ProfileError, WavesyncError
from .._io import captured_native_stderr, native_excerpt

logger = logging.getLogger(__name__)

#: The URDF geometry elements that hold meshes.
MESH_KINDS = ("visual", "collision")

#: URI schemes naming a file inside a package (``model://`` is Gazebo's spelling;
#: Pinocchio reads it like ``package://``).
PACKAGE_SCHEMES = ("package://", "model://")

_FILENAME_ATTRIBUTE = re.compile(r"""(\bfilename\s*=\s*)(["'])(.*?)\2""", re.DOTALL)


def resolved_package_dirs() -> list[str]:
    """Pinocchio's ``package_dirs`` for a URDF already rewritten by
    :func:`urdf_with_resolved_meshes` (every mesh absolute, so none is searched)."""
    return [str(_paths.cmeel_share())]


def package_roots(package: str, urdf_path: str | os.PathLike) -> list[Path]:
    """Candidate folders of the package ``package``, in search order.

    1. the URDF's ancestors, nearest first: an ancestor named ``package``, or an
       ancestor's sub-folder named ``package`` (a package beside the description);
    2. each entry of ``ROS_PACKAGE_PATH`` (``os.pathsep``-separated): the entry
       itself when named ``package``, else ``entry/package``;
    3. each prefix of ``AMENT_PREFIX_PATH`` (ROS 2): ``prefix/share/package``;
    4. example-robot-data's ``cmeel.prefix/share/package``.

    Only folders that exist are returned.
    """
    out: list[Path] = []

    def add(folder: Path) -> None:
        if folder not in out and folder.is_dir():
            out.append(folder)

    for folder in [*Path(urdf_path).resolve().parents,
                   *map(Path, filter(None, os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep)))]:
        add(folder if folder.name == package else folder / package)
    for prefix in filter(None, os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)):
        add(Path(prefix) / "share" / package)
    with contextlib.suppress(InputError):   # example-robot-data missing: the other roots still count
        add(_paths.cmeel_share() / package)
    return out


def resolve_mesh(uri: str, urdf_path: str | os.PathLike) -> tuple[Path | None, list[Path]]:
    """The file a URDF ``<mesh filename>`` names, and the paths tried.

    ``package://pkg/rel`` (or ``model://``) is ``root/rel`` for the first root of
    :func:`package_roots` that has the file; ``file:///abs`` and absolute paths are
    themselves; any other path is relative to the URDF's own folder (where a URDF
    with ``./meshes/x.stl`` keeps its meshes).

    Returns:
        ``(path, tried)``: the resolved absolute path, or None when no candidate is a
        file; ``tried`` lists every candidate looked at, in order.
    """
    urdf = Path(urdf_path).resolve()
    for scheme in PACKAGE_SCHEMES:
        if uri.startswith(scheme):
            # "package:///pkg/..." (an extra slash, seen in example-robot-data) reads like "package://pkg/..."
            package, _, rel = uri[len(scheme):].lstrip("/").partition("/")
            tried = [root / rel for root in package_roots(package, urdf)] if package and rel else []
            return next((p.resolve() for p in tried if p.is_file()), None), tried
    path = Path(uri[len("file://"):] if uri.startswith("file://") else uri)
    path = path if path.is_absolute() else urdf.parent / path
    return (path.resolve() if path.is_file() else None), [path]


def urdf_meshes(urdf_path: str | os.PathLike, kinds: Sequence[str] = MESH_KINDS) -> dict[str, Path]:
    """The ``<mesh filename>`` values of a URDF that resolve → their files.

    Args:
        urdf_path: the URDF file.
        kinds: the geometry (``"visual"``, ``"collision"``) whose meshes must all be
            found; a missing mesh of another kind is left out (the collision model
            does not need the visual meshes).

    Raises:
        ProfileError: one line naming the URDF, the link and the mesh path, with the
            places looked in, for the first mesh of ``kinds`` that cannot be found
            (or a URDF that is not XML).
    """
    import xml.etree.ElementTree as ET

    urdf = Path(urdf_path)
    try:
        root = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ProfileError(urdf, "", f"cannot parse the URDF ({exc})") from None
    found: dict[str, Path] = {}
    for link in root.iter("link"):
        for kind in MESH_KINDS:
            for k, element in enumerate(link.findall(kind)):
                for mesh in element.iter("mesh"):
                    uri = mesh.get("filename", "")
                    if uri in found:
                        continue
                    path, tried = resolve_mesh(uri, urdf)
                    if path is not None:
                        found[uri] = path
                    elif kind in kinds:
                        raise ProfileError(urdf, f"link {link.get('name', '')}: {kind}[{k}]",
                                           mesh_not_found(uri, tried))
    return found


def mesh_not_found(uri: str, tried: Sequence[Path]) -> str:
    """The message (one line) of a mesh :func:`resolve_mesh` did not find: where it looked, and
    the rule, so that the fix (the filename, the file, or a package path) is clear."""
    if not uri:
        return "mesh has an empty filename"
    looked = ", ".join(str(t) for t in tried[:4]) + (f" and {len(tried) - 4} more" if len(tried) > 4 else "")
    if uri.startswith(PACKAGE_SCHEMES):
        where = f"looked for {looked}" if tried else "no folder of that package name found"
        rule = ("package:// is searched in the URDF's ancestors, ROS_PACKAGE_PATH, AMENT_PREFIX_PATH and "
                "example-robot-data")
    else:
        where = f"looked for {looked}"
        rule = "a relative path is read from the URDF's own folder"
    return f"mesh {uri[:300]!r} not found ({where}; {rule}): fix the filename or add the file"


def urdf_with_resolved_meshes(urdf_path: str | os.PathLike, kinds: Sequence[str] = MESH_KINDS) -> str:
    """The URDF's text with every mesh filename that resolves replaced by its absolute path.

    This is what every native loader (Pinocchio's geometry, PlaCo) reads, so meshes
    are resolved once, by :func:`resolve_mesh`, the same way for the IK, the
    collision model and the preview; nothing else of the file changes.

    Raises:
        ProfileError: a mesh of ``kinds`` that cannot be found (see :func:`urdf_meshes`).
    """
    from html import unescape
    from xml.sax.saxutils import quoteattr

    meshes = urdf_meshes(urdf_path, kinds)
    try:
        text = Path(urdf_path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ProfileError(urdf_path, "", f"cannot read the URDF ({exc})") from None

    def absolute(match: re.Match) -> str:
        path = meshes.get(unescape(match.group(3)))
        return match.group(0) if path is None else match.group(1) + quoteattr(str(path))

    return _FILENAME_ATTRIBUTE.sub(absolute, text)


@contextlib.contextmanager
def native_loading(profile_path: str | os.PathLike, field: str, what: str) -> Iterator[None]:
    """Run URDF or mesh loading in C++ (Pinocchio/urdfdom, coal, PlaCo, qhull) quietly.

    What the native code prints to stderr is captured (and logged at debug level when
    the block succeeds); a ``RuntimeError``/``ValueError`` it raises becomes one
    :class:`ProfileError` line ``profile: field: what: excerpt``, the excerpt
    condensed from the captured output and the exception's own multi-line message
    (:func:`~._io.native_excerpt`). Our own errors pass through unchanged.
    """
    failure: BaseException | None = None
    with captured_native_stderr() as err:
        try:
            yield
        except WavesyncError:
            raise
        except (RuntimeError, ValueError) as exc:  # scipy's QhullError is a RuntimeError
            failure = exc
    if failure is not None:
        detail = native_excerpt(err.text, str(failure)) or type(failure).__name__
        raise ProfileError(profile_path, field, f"{what}: {detail}") from None
    if err.text.strip():
        logger.debug("%s: native output while loading: %s", profile_path, native_excerpt(err.text))


