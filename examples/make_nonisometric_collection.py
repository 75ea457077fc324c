"""Generate the non-isometric test collection (exact ground truth) in the benchmark's layout.

    python examples/make_nonisometric_collection.py OUTPUT_DIR [--vertices 5000]
    python -m unispec_torch benchmark OUTPUT_DIR --workers 2 -o OUTPUT_DIR/results.csv

Families of pairs (see :mod:`unispec_torch.data.nonisometric`), every shape remeshed on its own:

- ``animal``: the procedural animal (resolution 3) against relatives with longer and thicker
  legs, a heavier body, or a longer neck, at two degrees, plus one same-proportions control;
- ``faust``: FAUST_r people against other FAUST_r shapes whose legs or arms were stretched or
  whose body was thickened by a smooth known map (needs ``../shared/data/faust_r``);
- ``tosca``: a TOSCA_r dog and horse against poses of their own class with longer legs or a
  heavier body (needs ``../shared/data/tosca_r``);
- ``lion_cat``: the shared lion -> cat pair with its many-to-one ground truth.

``OUTPUT_DIR/degrees.csv`` lists each pair with its family, what was changed and its measured
distortion (:func:`~unispec_torch.data.nonisometric.ground_truth_distortion`: 0 for an isometry).
"""

from __future__ import annotations

import argparse

from _threads import set_thread_variables  # noqa: E402  (before numpy)

set_thread_variables()

import csv  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from tqdm.auto import tqdm  # noqa: E402

from unispec_torch.data.nonisometric import (  # noqa: E402
    ground_truth_distortion,
    remesh_with_points,
    stretch_below,
    stretch_outward,
    thicken,
    write_template_collection,
)
from unispec_torch.mesh import TriMesh, load_mesh  # noqa: E402
from unispec_torch.mesh.synthetic import articulated_shape, random_pose, symmetry_map  # noqa: E402
from unispec_torch.metrics.ground_truth import read_index_file  # noqa: E402

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"

#: proportions of the animal's relatives at degree d (factors on PROPORTIONS)
ANIMAL_KINDS = {
    "legs": lambda d: {"leg_length": 1 + d, "leg_width": 1 + 0.5 * d},
    "heavy": lambda d: {"body_width": 1 + d, "body_height": 1 + 0.5 * d, "leg_width": 1 + d},
    "neck": lambda d: {
        "neck_length": 1 + d,
        "head_length": 1 + 0.5 * d,
        "tail_length": 1 - 0.4 * d,
    },
}
DEGREES = (0.5, 1.0)


def animal_family(num_vertices: int, points: int = 5000):
    """The animal and its relatives; template points are seeded vertices of the template."""
    resolution = 3
    mirror_all = symmetry_map(resolution=resolution)
    n = len(mirror_all)
    template = np.sort(np.random.default_rng(0).choice(n, points, replace=False))
    specs = [("animal_base", None, 0), ("animal_control", None, 1)]
    for kind, make in ANIMAL_KINDS.items():
        for d in DEGREES:
            specs.append((f"animal_{kind}{int(100 * d)}", make(d), len(specs)))
    shapes = {}
    for index, (name, proportions, pose_seed) in enumerate(tqdm(specs, desc="animal")):
        pose = random_pose(np.random.default_rng([pose_seed, 7]), amplitude=0.6)
        mesh = articulated_shape(pose, resolution=resolution, proportions=proportions, name=name)
        shapes[name] = remesh_with_points(
            mesh, template, num_vertices, seed=index, mirror=mirror_all[template]
        )
    pairs = [("animal_base", name) for name in shapes if name != "animal_base"]
    notes = {name: describe(proportions) for name, proportions, _ in specs}
    return shapes, pairs, notes


def describe(proportions) -> str:
    if not proportions:
        return "same proportions"
    return " ".join(f"{k} x{v:.2f}" for k, v in sorted(proportions.items()))


def _load_with_points(folder: Path, name: str):
    mesh = load_mesh(folder / f"{name}.off")
    points = mesh.from_input(read_index_file(folder / "corres" / f"{name}.vts", base=1))
    sym_file = folder / "corres" / f"{name}.sym.vts"
    mirror = mesh.from_input(read_index_file(sym_file, base=1)) if sym_file.exists() else None
    return mesh, points, mirror


def deformed_family(folder: Path, prefix: str, plan):
    """Originals and smooth deformations of other shapes of the same collection.

    ``plan``: ``(source, target, label, deform)``; ``deform(vertices) -> vertices``.
    """
    shapes, pairs, notes = {}, [], {}
    for index, (source, target, label, deform) in enumerate(tqdm(plan, desc=prefix)):
        if f"{prefix}_{source}" not in shapes:
            shapes[f"{prefix}_{source}"] = _load_with_points(folder, source)
            notes[f"{prefix}_{source}"] = "original"
        mesh, points, mirror = _load_with_points(folder, target)
        moved = TriMesh(deform(mesh.vertices), mesh.faces, name=f"{target}-{label}")
        name = f"{prefix}_{target}_{label}"
        shapes[name] = remesh_with_points(
            moved, points, int(0.9 * mesh.num_vertices), seed=index, mirror=mirror
        )
        pairs.append((f"{prefix}_{source}", name))
        notes[name] = label
    return shapes, pairs, notes


def faust_plan():
    up, side = (0, 1, 0), (1, 0, 0)

    def centre_x(v):
        return float(np.median(v[:, 0]))

    return [
        (
            "tr_reg_000",
            "tr_reg_015",
            "legs130",
            lambda v: stretch_below(v, axis=up, level=0.45, factor=1.3, width=0.02),
        ),
        (
            "tr_reg_020",
            "tr_reg_033",
            "legs160",
            lambda v: stretch_below(v, axis=up, level=0.45, factor=1.6, width=0.02),
        ),
        (
            "tr_reg_041",
            "tr_reg_050",
            "arms130",
            lambda v: stretch_outward(
                v, axis=side, centre=centre_x(v), offset=0.12, factor=1.3, width=0.02
            ),
        ),
        (
            "tr_reg_062",
            "tr_reg_070",
            "arms160",
            lambda v: stretch_outward(
                v, axis=side, centre=centre_x(v), offset=0.12, factor=1.6, width=0.02
            ),
        ),
        (
            "tr_reg_004",
            "tr_reg_078",
            "heavy140",
            lambda v: thicken(v, axis=up, low=0.45, high=0.8, factor=1.4, width=0.03),
        ),
        (
            "tr_reg_027",
            "tr_reg_056",
            "heavy170",
            lambda v: thicken(v, axis=up, low=0.45, high=0.8, factor=1.7, width=0.03),
        ),
    ]


def tosca_plan():
    up = (0, 0, 1)
    return [
        (
            "dog0",
            "dog5",
            "legs150",
            lambda v: stretch_below(
                v, axis=up, level=0.45 * v[:, 2].max(), factor=1.5, width=0.02 * v[:, 2].max()
            ),
        ),
        (
            "horse0",
            "horse5",
            "heavy150",
            lambda v: thicken(
                v,
                axis=up,
                low=0.5 * v[:, 2].max(),
                high=0.85 * v[:, 2].max(),
                factor=1.5,
                width=0.03 * v[:, 2].max(),
            ),
        ),
    ]


def lion_cat_family():
    folder = DATA / "shrec_lion_cat"
    lion, cat = load_mesh(folder / "lion-00.off"), load_mesh(folder / "cat-00.off")
    lion_points = lion.from_input(np.arange(5000))
    cat_points = cat.from_input(read_index_file(folder / "lion2cat", base=0))
    shapes = {"lion": (lion, lion_points, None), "cat": (cat, cat_points, None)}
    return shapes, [("lion", "cat")], {"lion": "original", "cat": "SHREC lion -> cat"}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("output")
    parser.add_argument("--vertices", type=int, default=5000, help="vertices of the animals")
    args = parser.parse_args()
    families = {"animal": animal_family(args.vertices)}
    if (DATA / "faust_r").is_dir():
        families["faust"] = deformed_family(DATA / "faust_r", "faust", faust_plan())
    if (DATA / "tosca_r").is_dir():
        families["tosca"] = deformed_family(DATA / "tosca_r", "tosca", tosca_plan())
    if (DATA / "shrec_lion_cat").is_dir():
        families["lion_cat"] = lion_cat_family()
    shapes, pairs, notes = {}, [], {}
    for family_shapes, family_pairs, family_notes in families.values():
        shapes.update(family_shapes)
        pairs += family_pairs
        notes.update(family_notes)
    root = write_template_collection(args.output, shapes, pairs)
    with open(root / "degrees.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["source", "target", "family", "change", "distortion"])
        for family, (_, family_pairs, _) in families.items():
            for source, target in tqdm(family_pairs, desc="distortion"):
                (mesh_s, points_s, _), (mesh_t, points_t, _) = shapes[source], shapes[target]
                distortion = ground_truth_distortion(mesh_s, mesh_t, points_s, points_t)
                writer.writerow([source, target, family, notes[target], f"{distortion:.4f}"])
    print(f"wrote {len(shapes)} shapes and {len(pairs)} pairs to {root}")
    print((root / "degrees.csv").read_text())


if __name__ == "__main__":
    main()
