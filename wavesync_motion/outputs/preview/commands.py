"""Meshcat commands: the msgpack dictionaries Meshcat's viewer handles, for the scene's
objects, properties and transforms.

Typed arrays travel as Meshcat's msgpack extensions (float32, uint32); a transform
(4, 4) goes column-major; object, geometry and material UUIDs are deterministic
(uuid5 of the visual's name), so the same inputs give the same page.
"""
from __future__ import annotations

import uuid
from collections.abc import Mapping
from typing import Any

import numpy as np
import umsgpack

from ..._errors import InputError
from .visuals import Visual

__all__ = ["f32", "pack", "set_object", "set_property", "set_transform"]


def _uuid(*parts: str) -> str:
    """Deterministic UUIDs so the same inputs give the same page."""
    return str(uuid.uuid5(uuid.NAMESPACE_URL, "wavesync-motion/" + "/".join(parts)))


def set_property(path: str, key: str, value: Any) -> dict[str, Any]:
    """Set a property of the node at ``path``."""
    return {"type": "set_property", "path": path, "property": key, "value": value}


def set_transform(path: str, T: np.ndarray) -> dict[str, Any]:
    """Place the node at ``path``: ``T`` (4, 4), sent column-major as float32."""
    return {"type": "set_transform", "path": path, "matrix": f32(np.asarray(T).T.ravel())}


def f32(a: np.ndarray):
    """A float32 typed array as Meshcat's msgpack extension (0x17 → Float32Array)."""
    return umsgpack.Ext(0x17, np.ascontiguousarray(a, dtype="<f4").tobytes())


def _u32(a: np.ndarray):
    return umsgpack.Ext(0x16, np.ascontiguousarray(a, dtype="<u4").tobytes())


def set_object(path: str, v: Visual) -> dict[str, Any]:
    """The visual ``v`` as a three.js mesh object at ``path`` (its geometry and material)."""
    geom_uuid, mat_uuid, obj_uuid = (_uuid(v.name, part) for part in ("geometry", "material", "object"))
    geometry: dict[str, Any]
    if v.kind == "mesh":
        if v.vertices is None or v.faces is None:
            raise InputError(v.name, "vertices", "a mesh visual has no vertices or faces")
        geometry = {"uuid": geom_uuid, "type": "BufferGeometry",
                    "data": {"attributes": {"position": {"itemSize": 3, "type": "Float32Array",
                                                         "array": f32(v.vertices.ravel()), "normalized": False}},
                             "index": {"itemSize": 1, "type": "Uint32Array", "array": _u32(v.faces.ravel()),
                                       "normalized": False}}}
    elif v.kind == "box":
        geometry = {"uuid": geom_uuid, "type": "BoxGeometry",
                    "width": v.size[0], "height": v.size[1], "depth": v.size[2]}
    elif v.kind == "sphere":
        geometry = {"uuid": geom_uuid, "type": "SphereGeometry", "radius": v.size[0],
                    "widthSegments": 20, "heightSegments": 20}
    else:
        geometry = {"uuid": geom_uuid, "type": "CylinderGeometry", "radiusTop": v.size[0],
                    "radiusBottom": v.size[0], "height": v.size[1], "radialSegments": 32}
    r, g, b, a = (float(c) for c in v.rgba)
    color = (int(round(255 * r)) << 16) | (int(round(255 * g)) << 8) | int(round(255 * b))
    material = {"uuid": mat_uuid, "type": "MeshPhongMaterial", "color": color, "reflectivity": 0.5,
                "side": 2, "transparent": a < 1.0, "opacity": a}
    return {"type": "set_object", "path": path,
            "object": {"metadata": {"version": 4.5, "type": "Object"},
                       "geometries": [geometry], "materials": [material],
                       "object": {"uuid": obj_uuid, "type": "Mesh", "geometry": geom_uuid, "material": mat_uuid,
                                  "matrix": [1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0]}}}


def pack(cmd: Mapping[str, Any]) -> bytes:
    """A command as msgpack bytes, floats in single precision."""
    return umsgpack.packb(cmd, force_float_precision="single")
