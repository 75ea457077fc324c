"""``MeshPairDataset``: pairs of meshes from a folder with ground truth (a torch-geometric dataset).

Layout (``raw_dir`` is ``<root>/raw`` unless ``raw_folder`` points elsewhere, e.g. a
read-only data folder)::

    raw_dir/
        cat0.off, cat1.off, ...        meshes (.off .obj .ply .stl)
        cat0.vts, cat1.vts             ground_truth="vts": template points, one 1-based
                                       vertex index per line (FAUST / SCAPE convention);
                                       also read from raw_dir/corres/ (the FAUST_r layout)
        cat0.sym.vts                   optional: the template points' left-right mirrors,
                                       stored as gt_sym_index_t (target vertex per point)
        cat0__cat1.map                 ground_truth="map": one line per source vertex, the
                                       0-based target vertex (-1 = none)
        cat0.sym  or  symmetry=FILE    optional mirror map, 1-based, one line per vertex
    processed/
        mesh_<name>.pt                 one preprocessed Data per mesh (pre_transform applied)
        pairs.pt                       the pair list with ground truth

Ground truth (``ground_truth=``):

- ``"identity"``: the meshes share their vertex order (TOSCA families, the synthetic poses);
  vertex ``i`` of the source file is vertex ``i`` of the target file.
- ``"map"``: a per-pair map file ``<source>__<target>.map``.
- ``"vts"``: per-mesh ``.vts`` files; template point ``k`` is ``vts_s[k]`` on the source
  and ``vts_t[k]`` on the target.

Every ground-truth file is found and read when the dataset is opened, before any mesh is
processed. A ``processed/`` folder made by another ``pre_transform`` (its ``repr`` differs)
is rebuilt with a :class:`~unispec_torch.errors.CacheWarning`, never served stale.

All file indices refer to the *file's* vertices; meshes are loaded (and repaired) with
:func:`unispec_torch.mesh.load_mesh`, and ``vertex_map`` translates, so a repair that drops
vertices drops their ground truth instead of shifting it. Processing runs
:func:`~unispec_torch.data.preprocess.preprocess_collection` (worker processes, a tqdm bar,
resumable). Items are :class:`~unispec_torch.data.PairData`; ``gt_index_s``/``gt_index_t``
list the corresponding vertex pairs.

Example:
    >>> import tempfile, trimesh
    >>> from pathlib import Path
    >>> from unispec_torch.mesh.synthetic import synthetic_pair
    >>> root = Path(tempfile.mkdtemp())
    >>> (root / "raw").mkdir()
    >>> meshes = synthetic_pair(0, resolution=0)
    >>> for m in meshes:
    ...     _ = m.to_trimesh().export(root / "raw" / f"{m.name}.off")
    >>> dataset = MeshPairDataset(root, log=False)
    >>> len(dataset), dataset[0].gt_index_s.shape[0] == meshes[0].num_vertices
    (2, True)
"""

from __future__ import annotations

import os
from collections import OrderedDict
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch
from torch_geometric.data import Dataset

from unispec_torch._checks import check_choice
from unispec_torch.data.pair import PairData
from unispec_torch.data.preprocess import preprocess_collection
from unispec_torch.errors import ConfigError, MeshFileError
from unispec_torch.metrics.ground_truth import read_index_file

__all__ = ["MeshPairDataset", "read_index_file"]

MESH_SUFFIXES = (".off", ".obj", ".ply", ".stl")
GROUND_TRUTH = ("identity", "map", "vts")


def _file_to_mesh(vertex_map: np.ndarray, file_index: np.ndarray) -> np.ndarray:
    """File vertex indices -> mesh vertex indices (-1 for vertices the repair dropped)."""
    size = max(int(vertex_map.max(initial=-1)), int(file_index.max(initial=-1))) + 1
    inverse = np.full(size, -1, dtype=np.int64)
    inverse[vertex_map] = np.arange(len(vertex_map))
    out = np.full(len(file_index), -1, dtype=np.int64)
    valid = file_index >= 0
    out[valid] = inverse[file_index[valid]]
    return out


class MeshPairDataset(Dataset):
    """Pairs of meshes with ground truth (see the module docstring for the layout).

    Args:
        root: dataset folder (``processed/`` is written there).
        ground_truth: ``"identity"``, ``"map"`` or ``"vts"``.
        pairs: ``(source, target)`` mesh names (file stems); default: every ordered pair of
            distinct meshes (``identity``/``vts``) or every ``<s>__<t>.map`` file (``map``).
        meshes: restrict to these mesh names (default: every mesh file in ``raw_dir``).
        raw_folder: read the raw files from here instead of ``<root>/raw``.
        symmetry: a mirror map file (1-based) shared by every mesh; otherwise ``<name>.sym``
            next to a mesh is used when present. Stored as ``sym_s``/``sym_t``.
        transform: applied to each :class:`PairData` on access (e.g. ``PairAnchors``).
        pre_transform: applied to each mesh ``Data(pos, face, vertex_map)`` once, at
            processing time (e.g. ``Compose([ComputeOperators(), ...])``).
        num_workers: worker processes for processing (0 = in this process).
        log: print progress (a tqdm bar while processing).
        force_reload: reprocess even when ``processed/`` is complete.
        cache_size: preprocessed meshes kept in memory per process.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        *,
        ground_truth: str = "identity",
        pairs: Sequence[tuple[str, str]] | None = None,
        meshes: Sequence[str] | None = None,
        raw_folder: str | os.PathLike | None = None,
        symmetry: str | os.PathLike | None = None,
        transform: Callable | None = None,
        pre_transform: Callable | None = None,
        num_workers: int = 0,
        log: bool = True,
        force_reload: bool = False,
        cache_size: int = 8,
    ) -> None:
        check_choice(ground_truth, "ground_truth", GROUND_TRUTH)
        self.ground_truth = ground_truth
        self._raw_folder = Path(raw_folder) if raw_folder is not None else None
        self._mesh_filter = list(meshes) if meshes is not None else None
        self._pairs_arg = [tuple(p) for p in pairs] if pairs is not None else None
        self.symmetry = Path(symmetry) if symmetry is not None else None
        self.num_workers = num_workers
        self.cache_size = cache_size
        self._memory: OrderedDict[str, object] = OrderedDict()
        root = Path(root)
        raw = self._raw_folder or root / "raw"
        if not raw.is_dir():
            raise MeshFileError(f"raw folder {raw} does not exist")
        self._mesh_files = self._find_meshes(raw)
        self._pairs = self._resolve_pairs(raw)
        self._corres = raw / "corres" if (raw / "corres").is_dir() else raw
        self._file_ground_truth = self._read_ground_truth_files()
        force_reload = force_reload or self._stale(root / "processed", pre_transform)
        super().__init__(str(root), transform, pre_transform, log=log, force_reload=force_reload)
        self._pair_table = torch.load(Path(self.processed_dir) / "pairs.pt", weights_only=False)
        expected = [(p["source"], p["target"]) for p in self._pair_table]
        if expected != self._pairs:
            raise ConfigError(
                f"{self.processed_dir}/pairs.pt holds other pairs than requested; "
                "use force_reload=True or another root"
            )

    # ---- torch-geometric hooks -------------------------------------------------------
    @property
    def raw_dir(self) -> str:
        return str(self._raw_folder) if self._raw_folder is not None else super().raw_dir

    @property
    def raw_file_names(self) -> list[str]:
        return [path.name for path in self._mesh_files.values()]

    @property
    def processed_file_names(self) -> list[str]:
        return [f"mesh_{name}.pt" for name in self._mesh_files] + ["pairs.pt"]

    def download(self) -> None:
        raise MeshFileError(f"mesh files missing from {self.raw_dir}; nothing to download")

    def process(self) -> None:
        sources = {f"mesh_{name}": str(path) for name, path in self._mesh_files.items()}
        preprocess_collection(
            sources,
            self.pre_transform,
            self.processed_dir,
            num_workers=self.num_workers,
            progress=self.log,
            overwrite=self.force_reload,  # a rebuild must not resume from stale meshes
        )
        table = [self._ground_truth(s, t) for s, t in self._pairs]
        tmp = Path(self.processed_dir) / ".pairs.pt.tmp"
        torch.save(table, tmp)
        os.replace(tmp, Path(self.processed_dir) / "pairs.pt")

    def len(self) -> int:
        return len(self._pairs)

    def get(self, idx: int) -> PairData:
        entry = self._pair_table[idx]
        source = self._mesh(entry["source"])
        target = self._mesh(entry["target"])
        pair = PairData.from_meshes(
            source,
            target,
            gt_index_s=entry["gt_index_s"],
            gt_index_t=entry["gt_index_t"],
            name=f"{entry['source']}->{entry['target']}",
        )
        for key in ("sym_s", "sym_t", "gt_sym_index_t"):
            if entry.get(key) is not None:
                setattr(pair, key, entry[key])
        return pair

    # ---- helpers -----------------------------------------------------------------------
    def _find_meshes(self, raw: Path) -> dict[str, Path]:
        found = {
            p.stem: p for p in sorted(raw.iterdir()) if p.suffix.lower() in MESH_SUFFIXES
        }
        if self._mesh_filter is not None:
            missing = [m for m in self._mesh_filter if m not in found]
            if missing:
                raise MeshFileError(f"meshes {missing} not found in {raw}")
            found = {m: found[m] for m in self._mesh_filter}
        if len(found) < 1:
            raise MeshFileError(f"no mesh files ({', '.join(MESH_SUFFIXES)}) in {raw}")
        return found

    def _map_path(self, raw: Path, source: str, target: str) -> Path:
        return raw / f"{source}__{target}.map"

    def _resolve_pairs(self, raw: Path) -> list[tuple[str, str]]:
        names = list(self._mesh_files)
        if self._pairs_arg is not None:
            pairs = self._pairs_arg
        elif self.ground_truth == "map":
            pairs = []
            for path in sorted(raw.glob("*__*.map")):
                s, t = path.stem.split("__", 1)
                if s in self._mesh_files and t in self._mesh_files:
                    pairs.append((s, t))
        else:
            pairs = [(s, t) for s in names for t in names if s != t]
        for s, t in pairs:
            for name in (s, t):
                if name not in self._mesh_files:
                    raise MeshFileError(f"pair ({s}, {t}): no mesh file named {name} in {raw}")
        if not pairs:
            raise MeshFileError(f"no pairs to build from {raw} (ground_truth={self.ground_truth})")
        return [(str(s), str(t)) for s, t in pairs]

    def _read_ground_truth_files(self) -> dict:
        """Every ``.vts`` (and optional ``.sym.vts``) the pairs need, read up front (file
        indices, 0-based), so a missing or inconsistent file fails before processing."""
        if self.ground_truth != "vts":
            return {}
        files = {}
        for name in dict.fromkeys(n for pair in self._pairs for n in pair):
            path = self._corres / f"{name}.vts"
            if not path.is_file():
                raise MeshFileError(
                    f"ground truth {name}.vts not found in {self._corres} (ground_truth='vts')"
                )
            mirror = self._corres / f"{name}.sym.vts"
            files[name] = (
                read_index_file(path, base=1),
                read_index_file(mirror, base=1) if mirror.is_file() else None,
            )
        for source, target in self._pairs:
            if len(files[source][0]) != len(files[target][0]):
                raise MeshFileError(
                    f"{source}.vts has {len(files[source][0])} points, {target}.vts has "
                    f"{len(files[target][0])}: the pair has no common template"
                )
        return files

    @staticmethod
    def _stale(processed: Path, pre_transform) -> bool:
        """True when ``processed/`` was made by another pre_transform (then it is rebuilt)."""
        from torch_geometric.data.dataset import _repr

        saved = processed / "pre_transform.pt"
        if not saved.is_file():
            return False
        before = torch.load(saved, weights_only=False)
        if before == _repr(pre_transform):
            return False
        import warnings

        from unispec_torch.errors import CacheWarning

        warnings.warn(
            f"{processed} was made with pre_transform {before}, not {_repr(pre_transform)}: "
            "rebuilding it",
            CacheWarning,
            stacklevel=3,
        )
        return True

    def _vertex_map(self, name: str) -> np.ndarray:
        return self._mesh(name).vertex_map.numpy()

    def _symmetry(self, name: str, vertex_map: np.ndarray) -> torch.Tensor | None:
        path = self.symmetry or Path(self.raw_dir) / f"{name}.sym"
        if not path.is_file():
            return None
        mirror_file = read_index_file(path, base=1)
        if len(mirror_file) <= int(vertex_map.max()):
            raise MeshFileError(
                f"{path} has {len(mirror_file)} lines, mesh {name} needs {vertex_map.max() + 1}"
            )
        return torch.from_numpy(_file_to_mesh(vertex_map, mirror_file[vertex_map]))

    def _ground_truth(self, source: str, target: str) -> dict:
        vm_s, vm_t = self._vertex_map(source), self._vertex_map(target)
        raw = Path(self.raw_dir)
        if self.ground_truth == "identity":
            _, gt_s, gt_t = np.intersect1d(vm_s, vm_t, assume_unique=True, return_indices=True)
        elif self.ground_truth == "vts":
            (vts_s, _), (vts_t, mirror_t) = (
                self._file_ground_truth[source],
                self._file_ground_truth[target],
            )
            gt_s, gt_t = _file_to_mesh(vm_s, vts_s), _file_to_mesh(vm_t, vts_t)
        else:
            path = self._map_path(raw, source, target)
            mapping = read_index_file(path, base=0)
            gt_s = _file_to_mesh(vm_s, np.arange(len(mapping)))
            gt_t = _file_to_mesh(vm_t, mapping)
        keep = (gt_s >= 0) & (gt_t >= 0)
        entry = {
            "source": source,
            "target": target,
            "gt_index_s": torch.from_numpy(np.asarray(gt_s[keep], dtype=np.int64)),
            "gt_index_t": torch.from_numpy(np.asarray(gt_t[keep], dtype=np.int64)),
        }
        if self.ground_truth == "vts" and mirror_t is not None:
            # -1 where the repair dropped the mirror vertex
            entry["gt_sym_index_t"] = torch.from_numpy(_file_to_mesh(vm_t, mirror_t)[keep])
        for side, name, vm in (("s", source, vm_s), ("t", target, vm_t)):
            entry[f"sym_{side}"] = self._symmetry(name, vm)
        return entry

    def _mesh(self, name: str):
        if name in self._memory:
            self._memory.move_to_end(name)
            return self._memory[name]
        data = torch.load(Path(self.processed_dir) / f"mesh_{name}.pt", weights_only=False)
        self._memory[name] = data
        while len(self._memory) > self.cache_size:
            self._memory.popitem(last=False)
        return data

    def __repr__(self) -> str:
        return (f"{type(self).__name__}({len(self)} pairs of {len(self._mesh_files)} meshes, "
                f"ground_truth={self.ground_truth!r})")
