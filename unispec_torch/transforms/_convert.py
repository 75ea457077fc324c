"""Conversions between torch-geometric ``Data(pos, face)`` and ``unispec_torch.mesh.TriMesh``."""

from __future__ import annotations

import hashlib
import weakref
from collections import OrderedDict

import numpy as np
import torch
from torch_geometric.data import Data

from unispec_torch.errors import MeshError

__all__ = ["data_to_mesh", "mesh_to_data", "check_mesh_data", "as_cache"]


def as_cache(cache):
    """``None``, an :class:`~unispec_torch.mesh.OperatorCache` or a folder path -> cache/None."""
    if cache is None:
        return None
    from unispec_torch.mesh import OperatorCache

    if isinstance(cache, OperatorCache):
        return cache
    return OperatorCache(cache)


def check_mesh_data(data: Data, transform: str) -> tuple[int, int]:
    """Validate ``data.pos [N, 3]`` and ``data.face [3, F]``; return ``(N, F)``."""
    pos = getattr(data, "pos", None)
    face = getattr(data, "face", None)
    if not isinstance(pos, torch.Tensor) or pos.dim() != 2 or pos.shape[1] != 3:
        shape = None if not isinstance(pos, torch.Tensor) else list(pos.shape)
        raise MeshError(f"{transform} needs data.pos of shape [N, 3], got {shape}")
    if not isinstance(face, torch.Tensor) or face.dim() != 2 or face.shape[0] != 3:
        shape = None if not isinstance(face, torch.Tensor) else list(face.shape)
        raise MeshError(f"{transform} needs data.face of shape [3, F], got {shape}")
    return int(pos.shape[0]), int(face.shape[1])


def data_to_mesh(data: Data, transform: str = "transform"):
    """``Data(pos [N,3], face [3,F])`` -> TriMesh with the same vertices in the same order.

    Transforms must keep vertex ``i`` of the data as vertex ``i`` of every stored attribute:
    face repairs (duplicated or zero-area faces, winding) are applied, but a mesh whose
    repair would remove vertices is rejected; load such a file with
    :func:`unispec_torch.mesh.load_mesh` and convert it with :func:`mesh_to_data` first.
    """
    from unispec_torch.mesh import load_mesh

    check_mesh_data(data, transform)
    # a Compose of transforms asks for the same mesh several times: validate it once
    key = (_tensor_key(data.pos), _tensor_key(data.face))
    for cached_key, cached_mesh in _RECENT:
        if _same_key(cached_key, key):
            return cached_mesh
    vertices = data.pos.detach().cpu().double().numpy()
    faces = data.face.detach().cpu().long().numpy().T.copy()
    mesh = load_mesh((vertices, faces))
    if mesh.num_vertices != len(vertices):
        raise MeshError(
            f"{transform}: the mesh changed from {len(vertices)} to {mesh.num_vertices} vertices "
            "while loading; load it with unispec_torch.mesh.load_mesh and mesh_to_data first"
        )
    _RECENT.insert(0, (key, mesh))
    del _RECENT[4:]
    return mesh


# (weak reference, in-place version counter) of pos and face -> the TriMesh made from them
_RECENT: list = []


def _tensor_key(tensor: torch.Tensor):
    return weakref.ref(tensor), tensor._version


def _same_key(a, b) -> bool:
    return all(x[0]() is not None and x[0]() is y[0]() and x[1] == y[1] for x, y in zip(a, b))


def mesh_to_data(mesh, **attributes) -> Data:
    """TriMesh -> ``Data(pos float32 [N,3], face int64 [3,F], vertex_map int64 [N])``.

    ``vertex_map[i]`` is the index of vertex ``i`` in the file the mesh was loaded from (repair
    may drop vertices), which is what file-based ground truth refers to.
    """
    data = Data(
        pos=torch.from_numpy(np.asarray(mesh.vertices, dtype=np.float32)),
        face=torch.from_numpy(np.asarray(mesh.faces, dtype=np.int64).T.copy()),
        vertex_map=torch.from_numpy(np.asarray(mesh.vertex_map, dtype=np.int64)),
        **attributes,
    )
    if getattr(mesh, "name", None):
        data.name = mesh.name
    return data


#: the last sample distance fields SamplePoints computed or loaded, for SampleGeodesics
_RECENT_FIELDS: OrderedDict = OrderedDict()
_RECENT_LIMIT = 4


def _fields_key(mesh, method: str, index: np.ndarray) -> str:
    digest = hashlib.sha1()
    for array in (mesh.vertices, mesh.faces, np.asarray(index, dtype=np.int64)):
        digest.update(np.ascontiguousarray(array).tobytes())
    return f"{method}:{digest.hexdigest()}"


def remember_fields(mesh, method: str, index: np.ndarray, distances: np.ndarray) -> None:
    """Keep the ``[n, N]`` fields of ``index`` on ``mesh`` (the last few only), so that a
    ``SampleGeodesics`` after ``SamplePoints`` does not solve them again."""
    key = _fields_key(mesh, method, index)
    _RECENT_FIELDS[key] = distances
    _RECENT_FIELDS.move_to_end(key)
    while len(_RECENT_FIELDS) > _RECENT_LIMIT:
        _RECENT_FIELDS.popitem(last=False)


def recall_fields(mesh, method: str, index: np.ndarray):
    """The fields :func:`remember_fields` kept for exactly this mesh, method and samples, or
    None."""
    return _RECENT_FIELDS.get(_fields_key(mesh, method, index))
