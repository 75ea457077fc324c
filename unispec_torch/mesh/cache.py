"""On-disk cache of per-mesh results, keyed by mesh content and parameters.

The key is ``sha256(mesh_hash(mesh), kind, params)``: the same vertices and faces (byte for
byte, float64 / int64) with the same parameters hit the cache whatever the file name; any
change to a coordinate, the face order or a parameter misses. Values are stored as
``.npz`` files without pickle (safe to load from a shared folder) and written atomically
(a temporary file renamed into place), so an interrupted run never leaves a half file; a
file that cannot be read anyway (corrupt, truncated, foreign) is recomputed and replaced
with a warning.

Storable values: numpy arrays, Python scalars and strings, ``None``, scipy sparse matrices,
torch tensors (stored as numpy, restored on the CPU), :class:`MeshOperators`, and tuples /
lists / ``str``-keyed dicts of these (nested).

Example:
    >>> import tempfile, trimesh
    >>> from unispec_torch.mesh import load_mesh, compute_operators, OperatorCache
    >>> mesh = load_mesh(trimesh.creation.icosphere(subdivisions=2))
    >>> cache = OperatorCache(tempfile.mkdtemp())
    >>> first = compute_operators(mesh, k=5, cache=cache)
    >>> again = compute_operators(mesh, k=5, cache=cache)      # read from disk
    >>> cache.hits, cache.misses
    (1, 1)
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import scipy.sparse as sp

from unispec_torch.errors import CacheWarning, ConfigError
from unispec_torch.mesh.io import TriMesh
from unispec_torch.mesh.operators import MeshOperators

__all__ = ["OperatorCache", "mesh_hash", "CacheWarning"]

# MeshOperators fields stored in a cache file (encode and decode must agree).
_OPERATOR_FIELDS = (
    "stiffness",
    "mass",
    "evals",
    "evecs",
    "num_components",
    "component_labels",
    "vertex_indices",
    "method",
)
_FORMAT_VERSION = "1"
_KIND = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


def mesh_hash(mesh: TriMesh) -> str:
    """Hex SHA-256 of the mesh content (vertex float64 bytes, face int64 bytes, shapes)."""
    digest = hashlib.sha256(b"unispec-mesh-v1")
    vertices = np.ascontiguousarray(mesh.vertices, dtype=np.float64)
    faces = np.ascontiguousarray(mesh.faces, dtype=np.int64)
    digest.update(np.asarray(vertices.shape + faces.shape, dtype=np.int64).tobytes())
    digest.update(vertices.tobytes())
    digest.update(faces.tobytes())
    return digest.hexdigest()


def _encode(value, prefix: str, out: dict) -> None:
    def tag(name: str) -> None:
        out[prefix + "#type"] = np.array(name)

    if value is None:
        tag("none")
    elif isinstance(value, MeshOperators):
        tag("MeshOperators")
        for name in _OPERATOR_FIELDS:
            _encode(getattr(value, name), f"{prefix}.{name}", out)
    elif sp.issparse(value):
        tag("csr")
        csr = sp.csr_matrix(value)
        out[prefix + ".data"], out[prefix + ".indices"] = csr.data, csr.indices
        out[prefix + ".indptr"] = csr.indptr
        out[prefix + ".shape"] = np.asarray(csr.shape, dtype=np.int64)
    elif hasattr(value, "detach") and hasattr(value, "numpy"):
        tag("tensor")
        out[prefix + ".value"] = value.detach().cpu().numpy()
    elif isinstance(value, np.ndarray):
        if value.dtype == object:
            raise ConfigError(f"cannot cache an object array at {prefix!r}")
        tag("ndarray")
        out[prefix + ".value"] = value
    elif isinstance(value, (bool, int, float, str, np.generic)):
        tag(type(value).__name__ if isinstance(value, (bool, int, float, str)) else "scalar")
        out[prefix + ".value"] = np.asarray(value)
    elif isinstance(value, (tuple, list)):
        tag(type(value).__name__)
        out[prefix + ".len"] = np.asarray(len(value))
        for i, item in enumerate(value):
            _encode(item, f"{prefix}.{i}", out)
    elif isinstance(value, dict):
        if not all(isinstance(key, str) and "." not in key and "#" not in key for key in value):
            raise ConfigError("cached dicts need str keys without '.' or '#'")
        tag("dict")
        out[prefix + ".keys"] = np.array(list(value.keys()), dtype=str)
        for key, item in value.items():
            _encode(item, f"{prefix}.{key}", out)
    else:
        raise ConfigError(f"cannot cache a value of type {type(value).__name__} at {prefix!r}")


def _decode(data, prefix: str):
    kind = str(data[prefix + "#type"])
    if kind == "none":
        return None
    if kind == "MeshOperators":
        fields = {
            name: _decode(data, f"{prefix}.{name}")
            for name in _OPERATOR_FIELDS
        }
        return MeshOperators(**fields)
    if kind == "csr":
        shape = tuple(int(s) for s in data[prefix + ".shape"])
        return sp.csr_matrix(
            (data[prefix + ".data"], data[prefix + ".indices"], data[prefix + ".indptr"]),
            shape=shape,
        )
    if kind == "tensor":
        import torch

        return torch.from_numpy(np.array(data[prefix + ".value"]))
    if kind == "ndarray":
        return np.array(data[prefix + ".value"])
    if kind in ("bool", "int", "float", "str"):
        return {"bool": bool, "int": int, "float": float, "str": str}[kind](
            data[prefix + ".value"][()]
        )
    if kind == "scalar":
        return data[prefix + ".value"][()]
    if kind in ("tuple", "list"):
        items = [_decode(data, f"{prefix}.{i}") for i in range(int(data[prefix + ".len"]))]
        return tuple(items) if kind == "tuple" else items
    if kind == "dict":
        return {str(key): _decode(data, f"{prefix}.{key}") for key in data[prefix + ".keys"]}
    raise ValueError(f"unknown cached type {kind!r}")


class OperatorCache:
    """A folder of cached per-mesh results.

    Args:
        folder: where the ``.npz`` files live (created if missing).

    Attributes:
        hits, misses: counters since construction (a corrupt file counts as a miss).
    """

    def __init__(self, folder: str | os.PathLike):
        self.folder = Path(folder).expanduser()
        self.folder.mkdir(parents=True, exist_ok=True)
        self.hits = 0
        self.misses = 0

    def key(self, mesh: TriMesh, kind: str, params: dict) -> str:
        """The content key of ``(mesh, kind, params)`` (hex)."""
        if not isinstance(kind, str) or not _KIND.match(kind):
            raise ConfigError(f"cache kind must match {_KIND.pattern}, got {kind!r}")
        try:
            text = json.dumps(params, sort_keys=True, default=repr)
        except TypeError as exc:
            raise ConfigError(f"cache params must be JSON-like: {exc}") from exc
        digest = hashlib.sha256(f"{_FORMAT_VERSION}|{mesh_hash(mesh)}|{kind}|{text}".encode())
        return digest.hexdigest()[:40]

    def path(self, mesh: TriMesh, kind: str, params: dict) -> Path:
        return self.folder / f"{kind}-{self.key(mesh, kind, params)}.npz"

    def get_or_compute(
        self, mesh: TriMesh, kind: str, params: dict, compute: Callable[[], Any]
    ) -> Any:
        """The cached value for ``(mesh, kind, params)``, or ``compute()`` stored for next time.

        Args:
            mesh: the mesh the value belongs to (only its content is hashed).
            kind: a short name of what is stored (``"operators"``, ``"fps"``, ...).
            params: every parameter the value depends on (JSON-serialisable).
            compute: zero-argument function producing the value on a miss.
        """
        path = self.path(mesh, kind, params)
        if path.exists():
            try:
                with np.load(path, allow_pickle=False) as data:
                    value = _decode(data, "root")
                self.hits += 1
                return value
            except Exception as exc:  # corrupt / truncated / foreign file: recompute
                warnings.warn(
                    f"cache file {path.name} is unreadable ({exc}); recomputing", CacheWarning,
                    stacklevel=2,
                )
        self.misses += 1
        value = compute()
        entries: dict = {}
        _encode(value, "root", entries)
        handle, tmp = tempfile.mkstemp(dir=self.folder, suffix=".tmp.npz")
        try:
            with os.fdopen(handle, "wb") as file:
                np.savez(file, **entries)
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return value

    def clear(self) -> int:
        """Delete every cached file; returns how many were removed."""
        removed = 0
        for file in self.folder.glob("*.npz"):
            file.unlink(missing_ok=True)
            removed += 1
        return removed

    def __repr__(self) -> str:
        return f"OperatorCache({str(self.folder)!r}, hits={self.hits}, misses={self.misses})"
