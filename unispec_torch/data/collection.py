"""``ShapeCollection``: meshes of a benchmark collection with their ground truth.

Two layouts are read through one interface:

- **template points** (FAUST_r, TOSCA_r, SCAPE_r of Ren et al. 2018)::

      root/
          tr_reg_000.off, ...          meshes (.off .obj .ply .stl)
          corres/tr_reg_000.vts        one 1-based vertex index of the mesh per line: line k of
                                       every file of a class is the same point of the body
          corres/tr_reg_000.sym.vts    the same list for the left-right mirror (optional)
          pairs.txt                    optional pair list, "source target" per line

  (the ``.vts`` files may also sit next to the meshes). The ground truth of a pair is
  ``A.vts[k] -> B.vts[k]``; a pair has one only when both files list the same number of
  points (TOSCA_r: one template per animal class).
- **identity** (TOSCA at full resolution): the meshes of a class share their vertex order,
  ``CLASS.sym`` (one 1-based mirror index per vertex) is the mirror map.

Everything is checked when the collection is opened, before any expensive work: missing
ground-truth files, lists of different lengths, indices out of range (against the mesh
file's header for OFF), a 0- or 1-based file that cannot be told apart. All indices are
indices into the *files* (the matcher maps them through the loader's ``vertex_map``).

Example:
    >>> import tempfile, trimesh
    >>> from pathlib import Path
    >>> from unispec_torch.mesh.synthetic import synthetic_pair
    >>> root = Path(tempfile.mkdtemp())
    >>> for mesh in synthetic_pair(0, resolution=0):
    ...     _ = mesh.to_trimesh().export(root / f"{mesh.name}.off")
    >>> collection = ShapeCollection(root, ground_truth="identity")
    >>> len(collection), collection[0].num_points == collection[0].gt_target.shape[0]
    (2, True)
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from unispec_torch._checks import check_choice
from unispec_torch.errors import MeshFileError
from unispec_torch.metrics.ground_truth import read_index_file

__all__ = ["ShapeCollection", "CollectionPair", "read_pair_list", "mesh_file_vertex_count"]

MESH_SUFFIXES = (".off", ".obj", ".ply", ".stl")
LAYOUTS = ("auto", "vts", "identity")


@dataclass(frozen=True)
class CollectionPair:
    """One pair of a collection with its ground truth on the common points (file indices).

    Attributes:
        source, target: mesh names (file stems); source_path, target_path: their files.
        gt_source: int64 ``[G]`` source file vertex of each ground-truth point.
        gt_target: int64 ``[G]`` target file vertex of the same point.
        sym_target: int64 ``[G]`` target file vertex of its left-right mirror, or None.
    """

    source: str
    target: str
    source_path: Path
    target_path: Path
    gt_source: np.ndarray
    gt_target: np.ndarray
    sym_target: np.ndarray | None

    @property
    def name(self) -> str:
        return f"{self.source}->{self.target}"

    @property
    def num_points(self) -> int:
        return int(len(self.gt_source))


def read_pair_list(path: str | os.PathLike) -> list[tuple[str, str]]:
    """``source target`` names per line (tabs or spaces; ``#`` comments and blanks skipped)."""
    path = Path(path)
    if not path.is_file():
        raise MeshFileError(f"pair list {path} does not exist")
    pairs = []
    for number, line in enumerate(path.read_text().splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        fields = line.replace(",", " ").split()
        if len(fields) != 2:
            raise MeshFileError(f"{path}:{number}: expected 'source target', got {line!r}")
        pairs.append((Path(fields[0]).stem, Path(fields[1]).stem))
    if not pairs:
        raise MeshFileError(f"pair list {path} lists no pairs")
    return pairs


def mesh_file_vertex_count(path: Path) -> int | None:
    """Vertex count from an OFF header without reading the mesh (None for other formats)."""
    if path.suffix.lower() != ".off":
        return None
    try:
        with open(path) as handle:
            tokens: list[str] = []
            for line in handle:
                tokens += line.split("#", 1)[0].split()
                if len(tokens) >= 2:
                    break
    except (OSError, UnicodeDecodeError):
        return None
    if tokens and tokens[0].upper().endswith("OFF"):  # OFF, COFF, NOFF, ...
        tokens = tokens[1:]
    try:
        return int(tokens[0])
    except (IndexError, ValueError):
        return None


def _shape_class(name: str) -> str:
    """``cat10 -> cat``, ``tr_reg_003 -> tr_reg_``: meshes of a class share a template."""
    return re.sub(r"\d+$", "", name)


class ShapeCollection(Sequence):
    """The pairs of a benchmark collection with their ground truth (module docstring).

    Args:
        root: the collection folder.
        pairs: a pair-list file, a list of ``(source, target)`` names, ``"all"`` (every
            ordered pair of distinct shapes that share a ground truth) or None
            (``root/pairs.txt`` if present, else ``"all"``).
        ground_truth: ``"vts"``, ``"identity"`` or ``"auto"`` (``vts`` when a ``.vts`` file
            exists for the first shape, else ``identity``).
        base: index base of the ground-truth files: 1 (the ``.vts`` / ``.sym`` convention),
            0, or None to infer it (a 0 anywhere means 0-based).
        every: keep every ``every``-th pair (a quick look at a large collection).

    Raises:
        MeshFileError: missing meshes or ground truth, unreadable or inconsistent files.
        ConfigError: bad options.
    """

    def __init__(
        self,
        root: str | os.PathLike,
        *,
        pairs: str | os.PathLike | Sequence[tuple[str, str]] | None = None,
        ground_truth: str = "auto",
        base: int | None = 1,
        every: int = 1,
    ) -> None:
        check_choice(ground_truth, "ground_truth", LAYOUTS)
        if base not in (0, 1, None):
            raise MeshFileError(f"base must be 0, 1 or None, got {base!r}")
        self.root = Path(root)
        if not self.root.is_dir():
            raise MeshFileError(f"collection folder {self.root} does not exist")
        self.meshes = {
            p.stem: p for p in sorted(self.root.iterdir()) if p.suffix.lower() in MESH_SUFFIXES
        }
        if not self.meshes:
            raise MeshFileError(f"no mesh files ({', '.join(MESH_SUFFIXES)}) in {self.root}")
        self.corres = self.root / "corres" if (self.root / "corres").is_dir() else self.root
        first = next(iter(self.meshes))
        if ground_truth == "auto":
            ground_truth = "vts" if (self.corres / f"{first}.vts").is_file() else "identity"
        self.ground_truth = ground_truth
        self._base = base
        self._cache: dict[tuple[str, bool], np.ndarray | None] = {}
        self.pairs = self._resolve_pairs(pairs)
        if not isinstance(every, int) or every < 1:
            raise MeshFileError(f"every must be a positive integer, got {every!r}")
        self.pairs = self.pairs[::every]
        for source, target in self.pairs:  # every check before any expensive work
            self._pair_points(source, target)

    # ---- Sequence -------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.pairs)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return [self[i] for i in range(*index.indices(len(self)))]
        source, target = self.pairs[index]
        gt_s, gt_t, sym_t = self._pair_points(source, target)
        return CollectionPair(
            source, target, self.meshes[source], self.meshes[target], gt_s, gt_t, sym_t
        )

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}({self.root}, {len(self)} pairs of {len(self.meshes)} "
            f"meshes, ground_truth={self.ground_truth!r})"
        )

    @property
    def shapes(self) -> list[str]:
        """Names of the shapes the pairs use, in first-use order."""
        return list(dict.fromkeys(name for pair in self.pairs for name in pair))

    # ---- ground truth ---------------------------------------------------------------
    def points(self, name: str, *, mirror: bool = False) -> np.ndarray | None:
        """0-based file vertex of every template point of one shape (``.vts``; ``mirror``:
        ``.sym.vts``), or for the identity layout every vertex (``mirror``: the ``.sym``
        map). None when a mirror file is absent."""
        key = (name, mirror)
        if key not in self._cache:
            self._cache[key] = self._read_points(name, mirror)
        return self._cache[key]

    def _read_points(self, name: str, mirror: bool) -> np.ndarray | None:
        count = mesh_file_vertex_count(self.meshes[name])
        if self.ground_truth == "identity":
            if not mirror:
                if count is None:
                    from unispec_torch.mesh import load_mesh

                    count = len(load_mesh(self.meshes[name], repair=False).vertices)
                return np.arange(count, dtype=np.int64)
            path = self.root / f"{_shape_class(name)}.sym"
            if not path.is_file():
                path = self.root / f"{name}.sym"
            if not path.is_file():
                return None
        else:
            path = self.corres / f"{name}{'.sym' if mirror else ''}.vts"
            if not path.is_file():
                if mirror:
                    return None
                raise MeshFileError(
                    f"ground truth {path} missing for mesh {name} (looked in {self.corres})"
                )
        values = read_index_file(path)
        base = self._base
        if base is None:
            base = 0 if values.min() == 0 else 1
        values = values - base
        if values.min() < 0 or (count is not None and values.max() >= count):
            hint = " (it looks 0-based: pass base=0)" if values.min() < 0 and base == 1 else ""
            raise MeshFileError(
                f"{path}: indices outside the {count or '?'} vertices of {name} after "
                f"subtracting base {base} (min {values.min()}, max {values.max()}){hint}"
            )
        return values

    def _pair_points(self, source: str, target: str):
        gt_s, gt_t = self.points(source), self.points(target)
        if len(gt_s) != len(gt_t):
            raise MeshFileError(
                f"pair {source}->{target}: {len(gt_s)} ground-truth points against "
                f"{len(gt_t)} (different templates: no ground truth for this pair)"
            )
        sym_t = self.points(target, mirror=True)
        if sym_t is not None and len(sym_t) != len(gt_t):
            raise MeshFileError(
                f"{target}: mirror list has {len(sym_t)} entries, the ground truth {len(gt_t)}"
            )
        return gt_s, gt_t, sym_t

    def _resolve_pairs(self, pairs) -> list[tuple[str, str]]:
        if pairs is None:
            listed = self.root / "pairs.txt"
            pairs = listed if listed.is_file() else "all"
        if isinstance(pairs, str) and pairs == "all":
            names = list(self.meshes)
            sizes = {}
            for name in names:
                sizes[name] = (_shape_class(name), len(self.points(name)))
            resolved = [(s, t) for s in names for t in names if s != t and sizes[s] == sizes[t]]
        elif isinstance(pairs, (str, os.PathLike)):
            resolved = read_pair_list(pairs)
        else:
            resolved = [(str(s), str(t)) for s, t in pairs]
        for source, target in resolved:
            for name in (source, target):
                if name not in self.meshes:
                    raise MeshFileError(f"pair {source}->{target}: no mesh {name} in {self.root}")
        if not resolved:
            raise MeshFileError(f"no pairs with a common ground truth in {self.root}")
        return resolved
