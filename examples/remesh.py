"""Make a remeshed, vertex-shuffled target with ground truth by nearest original vertex.

    python examples/remesh.py INPUT.off OUTPUT.off [--vertices 5000] [--seed 0]

Writes ``OUTPUT.off`` and ``OUTPUT.gt`` (line ``v``: the 0-based vertex of OUTPUT that
corresponds to vertex ``v`` of INPUT), usable as
``python -m unispec_torch match SOURCE OUTPUT.off --ground-truth OUTPUT.gt`` when SOURCE
shares INPUT's vertex order (compose the maps otherwise).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import trimesh

from unispec_torch.mesh import load_mesh
from unispec_torch.pairs import remeshed_pair_target


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("input")
    parser.add_argument("output")
    parser.add_argument("--vertices", type=int, default=5000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    mesh = load_mesh(args.input)
    target, gt = remeshed_pair_target(mesh, args.vertices, seed=args.seed)
    # gt is on the loaded mesh's vertices; map it back to the input numbering
    full = np.full(mesh.report.input_vertices or mesh.num_vertices, -1, dtype=np.int64)
    full[mesh.vertex_map] = gt
    out = Path(args.output)
    trimesh.Trimesh(target.vertices, target.faces, process=False).export(out)
    np.savetxt(out.with_suffix(".gt"), full, fmt="%d")
    print(
        f"{mesh.num_vertices} -> {target.num_vertices} vertices, {target.num_faces} faces; "
        f"{target.report.summary()}; wrote {out} and {out.with_suffix('.gt')}"
    )


if __name__ == "__main__":
    main()
