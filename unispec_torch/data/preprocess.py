"""Parallel, resumable preprocessing of a collection of meshes.

Each mesh is loaded, turned into ``Data(pos, face, vertex_map)``, passed through a
(pre-)transform (e.g. ``Compose([ComputeOperators(...), HeatKernelSignature(...), ...])``)
and saved as ``<out_dir>/<key>.pt``. The file is written to a temporary name and renamed,
so an interrupted run (killed worker, Ctrl-C, power loss) never leaves a half-written
result, and a restart computes only the keys whose file is missing. The transforms'
expensive intermediate results also go through their :class:`~unispec_torch.mesh.OperatorCache`,
so even a mesh interrupted half-way reuses what was finished.

Example:
    >>> import tempfile
    >>> from unispec_torch.mesh.synthetic import articulated_shape
    >>> meshes = {"rest": articulated_shape(resolution=0)}
    >>> with tempfile.TemporaryDirectory() as out:
    ...     first = preprocess_collection(meshes, None, out, progress=False)
    ...     again = preprocess_collection(meshes, None, out, progress=False)
    >>> first.computed, again.computed, again.skipped
    (['rest'], [], ['rest'])
"""

from __future__ import annotations

import multiprocessing
import os
import re
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch_geometric.data import Data

from unispec_torch.errors import ConfigError
from unispec_torch.transforms._convert import mesh_to_data

__all__ = ["PreprocessReport", "preprocess_collection", "preprocess_one", "result_path"]

_KEY = re.compile(r"^[A-Za-z0-9._+-]+$")


@dataclass
class PreprocessReport:
    """What a :func:`preprocess_collection` call did.

    Attributes:
        computed: keys processed in this call, in completion order.
        skipped: keys whose result already existed (resumed).
        paths: result file of every key, in input order.
    """

    computed: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    paths: dict[str, Path] = field(default_factory=dict)


def result_path(out_dir: str | os.PathLike, key: str) -> Path:
    """The result file of ``key`` under ``out_dir``."""
    if not _KEY.match(key):
        raise ConfigError(f"preprocessing key {key!r} must match {_KEY.pattern} (a file name)")
    return Path(out_dir) / f"{key}.pt"


def _load(source: Any) -> Data:
    if isinstance(source, Data):
        return source.clone()
    if hasattr(source, "vertex_map"):  # already a TriMesh
        return mesh_to_data(source)
    from unispec_torch.mesh import load_mesh

    return mesh_to_data(load_mesh(source))


def preprocess_one(key: str, source: Any, transform: Callable | None, out_dir) -> Path:
    """Load one mesh, apply ``transform`` and save the ``Data`` atomically; returns the path.

    ``source``: a mesh path, a TriMesh, a ``(vertices, faces)`` tuple or a ``Data``.
    """
    path = result_path(out_dir, key)
    data = _load(source)
    data.key = key
    if transform is not None:
        data = transform(data)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    torch.save(data, tmp)
    os.replace(tmp, path)  # atomic on POSIX: a result file is complete or absent
    return path


def _worker_init(threads: int) -> None:
    torch.set_num_threads(threads)


def preprocess_collection(
    sources: Mapping[str, Any] | Iterable[tuple[str, Any]],
    transform: Callable | None,
    out_dir: str | os.PathLike,
    *,
    num_workers: int = 0,
    threads_per_worker: int = 1,
    progress: bool = True,
    overwrite: bool = False,
    on_done: Callable[[str], None] | None = None,
) -> PreprocessReport:
    """Preprocess many meshes in parallel worker processes, skipping finished ones.

    Args:
        sources: ``{key: source}`` or ``(key, source)`` pairs; ``key`` names the result file
            (letters, digits, ``._+-``), ``source`` as in :func:`preprocess_one`.
        transform: callable ``Data -> Data`` (picklable when ``num_workers > 0``) or ``None``.
        out_dir: folder of the results (created).
        num_workers: ``0`` runs in this process; ``> 0`` uses that many worker processes
            (``spawn`` context, so it is safe next to threads and OpenMP).
        threads_per_worker: ``torch.set_num_threads`` in each worker (1 avoids
            oversubscription on small machines).
        progress: show a tqdm progress bar.
        overwrite: recompute keys whose result exists.
        on_done: called with each key once its result is saved (in this process).

    Returns:
        :class:`PreprocessReport` (computed / skipped keys, paths).

    Raises:
        ConfigError: a bad key, duplicated keys or ``num_workers < 0``. Errors of a mesh or a
        transform propagate (the finished results stay on disk).
    """
    items = list(sources.items()) if isinstance(sources, Mapping) else list(sources)
    keys = [k for k, _ in items]
    if len(set(keys)) != len(keys):
        raise ConfigError(f"duplicated preprocessing keys among {len(keys)} items")
    if num_workers < 0:
        raise ConfigError(f"num_workers must be >= 0, got {num_workers}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    report = PreprocessReport(paths={k: result_path(out, k) for k in keys})
    todo = []
    for key, source in items:
        if report.paths[key].exists() and not overwrite:
            report.skipped.append(key)
        else:
            todo.append((key, source))

    bar = None
    if progress and todo:
        from tqdm.auto import tqdm

        bar = tqdm(total=len(todo), desc="preprocessing", unit="mesh")

    def finished(key: str) -> None:
        report.computed.append(key)
        if bar is not None:
            bar.update(1)
        if on_done is not None:
            on_done(key)

    try:
        if num_workers == 0:
            for key, source in todo:
                preprocess_one(key, source, transform, out)
                finished(key)
        elif todo:
            context = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(
                max_workers=num_workers,
                mp_context=context,
                initializer=_worker_init,
                initargs=(threads_per_worker,),
            ) as pool:
                pending = {
                    pool.submit(preprocess_one, key, source, transform, out): key
                    for key, source in todo
                }
                while pending:
                    done, _ = wait(pending, return_when=FIRST_COMPLETED)
                    for future in done:
                        key = pending.pop(future)
                        future.result()  # re-raise a worker's error here
                        finished(key)
    finally:
        if bar is not None:
            bar.close()
    return report
