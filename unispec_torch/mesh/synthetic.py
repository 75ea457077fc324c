"""A procedural four-legged articulated shape and near-isometric poses of it.

The shape is the embedded demo and test input of the library: one connected, closed,
manifold, outward-oriented genus-0 triangle mesh (torso, neck and head, four legs, a tail)
with an exact ground truth between poses, because every pose keeps the vertex order.

Construction (deterministic):

1. A coarse quad cage is box-modelled: a lattice box for the torso and repeated face
   extrusions for the legs (hip -> knee -> foot), the neck and head, and the tail. The cage
   is mirror-symmetric about the sagittal plane ``y = 0`` (x points forward, z up).
2. Every quad is split into four triangles around its centre (a split that commutes with the
   mirror, unlike a diagonal), then ``resolution`` Loop subdivision steps smooth it into a
   limb-like surface (``resolution=2``: 3,586 vertices, 7,168 faces).
3. A skeleton of 14 bones (two torso halves, two bones per leg, neck, head, two tail bones)
   drives linear blend skinning. A vertex's weight for bone ``b`` is
   ``exp(-((d_b - min_c d_c) / s)^2)`` normalised over bones, where ``d_b`` is the distance to
   the bone segment divided by the bone's thickness and ``s = 0.6``: smooth across joints,
   zero far from them, so bending a joint is close to an isometry (measured in the tests:
   about 1% of the diameter mean change of geodesic distances between random poses).

A pose is a dict of named joint angles in radians (:data:`POSE_LIMITS` lists the names and
the range :func:`random_pose` draws from); missing names are 0 (the rest pose).

Example:
    >>> from unispec_torch.mesh.synthetic import synthetic_pair, symmetry_map
    >>> source, target = synthetic_pair(seed=0)
    >>> source.num_vertices == target.num_vertices
    True
    >>> mirror = symmetry_map()
    >>> bool((mirror[mirror] == range(len(mirror))).all())
    True
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from unispec_torch.errors import ConfigError
from unispec_torch.mesh.io import TriMesh

__all__ = [
    "POSE_LIMITS",
    "PROPORTIONS",
    "articulated_shape",
    "random_pose",
    "synthetic_pair",
    "symmetry_map",
    "skinning_weights",
]

_LEGS = ("front_left", "front_right", "hind_left", "hind_right")

#: Named degrees of freedom of a pose and the largest angle (radians) :func:`random_pose`
#: draws for each at ``amplitude=1``. Swing/pitch rotate about the lateral (y) axis,
#: spread about the forward (x) axis, yaw/bend about the vertical (z) axis.
POSE_LIMITS: dict[str, float] = {
    "spine_bend": 0.25,
    "spine_arch": 0.15,
    **{f"{leg}_hip_swing": 0.55 for leg in _LEGS},
    **{f"{leg}_hip_spread": 0.15 for leg in _LEGS},
    **{f"{leg}_knee": 0.7 for leg in _LEGS},
    "neck_pitch": 0.45,
    "neck_yaw": 0.5,
    "head_pitch": 0.45,
    "head_yaw": 0.4,
    "tail_pitch": 0.5,
    "tail_yaw": 0.7,
    "tail_tip_pitch": 0.5,
    "tail_tip_yaw": 0.7,
}

_X, _Y, _Z = np.eye(3)


@dataclass(frozen=True)
class _Bone:
    name: str
    parent: int  # index into the bone list, -1 for the root
    start: np.ndarray  # joint position (rotation centre), float64 [3]
    end: np.ndarray  # float64 [3]
    thickness: float  # rough radius of the surface around the bone, for the weights
    dofs: tuple[tuple[str, np.ndarray], ...]  # (pose name, rotation axis), applied in order


@dataclass(frozen=True)
class _Template:
    rest_vertices: np.ndarray  # float64 [N, 3]
    faces: np.ndarray  # int64 [F, 3]
    bones: tuple[_Bone, ...]
    weights: np.ndarray  # float64 [N, num_bones], rows sum to 1


#: The body lengths of the canonical animal (scene units); ``articulated_shape(proportions=)``
#: scales them by name.
PROPORTIONS: dict[str, float] = {
    "body_length": 2.0,
    "body_width": 0.7,
    "body_height": 0.6,
    "leg_length": 1.1,
    "leg_width": 0.2,
    "neck_length": 0.75,
    "head_length": 0.55,
    "tail_length": 1.2,
}


def _proportions(seed: int, variation: float, scales: tuple = ()) -> dict[str, float]:
    """Body proportions; ``variation`` jitters each one symmetrically (same on both sides),
    ``scales`` (sorted ``(name, factor)`` pairs) multiplies them after the jitter."""
    rng = np.random.default_rng(seed)
    jitter = rng.uniform(-variation, variation, size=len(PROPORTIONS))
    factors = dict(scales)
    return {
        key: value * (1.0 + j) * factors.get(key, 1.0)
        for (key, value), j in zip(PROPORTIONS.items(), jitter)
    }


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues rotation matrix float64 [3, 3] about a unit axis."""
    axis = np.asarray(axis, dtype=np.float64)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


def _align(n0: np.ndarray, n1: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit vector ``n0`` to unit vector ``n1``."""
    n1 = n1 / np.linalg.norm(n1)
    axis = np.cross(n0, n1)
    s = np.linalg.norm(axis)
    if s < 1e-12:
        return np.eye(3)
    return _rotation(axis / s, np.arctan2(s, float(n0 @ n1)))


class _Cage:
    """A growing closed quad mesh with outward (counter-clockwise) quads."""

    def __init__(self) -> None:
        self.vertices: list[np.ndarray] = []
        self.quads: list[tuple[int, int, int, int]] = []

    def add_vertex(self, p) -> int:
        self.vertices.append(np.asarray(p, dtype=np.float64))
        return len(self.vertices) - 1

    def box(self, lo, hi, divisions) -> dict[tuple[int, int, int], int]:
        """Surface lattice of an axis-aligned box; returns the quads' lattice keys -> face id."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        div = np.asarray(divisions)
        index: dict[tuple[int, int, int], int] = {}

        def vertex(key):
            if key not in index:
                index[key] = self.add_vertex(lo + (hi - lo) * np.asarray(key) / div)
            return index[key]

        self.box_faces: dict[tuple[int, int, int, int], int] = {}
        # (normal axis, tangent u, tangent v) with e_u x e_v = e_normal
        for axis, u, v in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
            for side in (0, int(div[axis])):
                for a in range(div[u]):
                    for b in range(div[v]):
                        corners = []
                        for du, dv in ((0, 0), (1, 0), (1, 1), (0, 1)):
                            key = [0, 0, 0]
                            key[axis], key[u], key[v] = side, a + du, b + dv
                            corners.append(vertex(tuple(key)))
                        if side == 0:  # outward normal is -axis: reverse the winding
                            corners = corners[::-1]
                        sign = 1 if side else -1
                        self.box_faces[(axis, sign, a, b)] = len(self.quads)
                        self.quads.append(tuple(corners))
        return index

    def extrude(self, face: int, steps) -> int:
        """Extrude a quad through ``steps`` of (centre, normal, scale); returns the cap's id.

        Each step places a copy of the face's corners, scaled per world axis (``scale`` float
        [3], applied to the corners' offsets from the face centre), rotated so the face normal
        becomes the given direction, and joins it to the previous ring with four quads.
        """
        ring = list(self.quads[face])
        corners = np.array([self.vertices[i] for i in ring])
        centre = corners.mean(axis=0)
        normal = np.cross(corners[1] - corners[0], corners[2] - corners[1])
        normal /= np.linalg.norm(normal)
        offsets = corners - centre
        for new_centre, new_normal, scale in steps:
            rotation = _align(normal, np.asarray(new_normal, float))
            placed = (offsets * np.asarray(scale, float)) @ rotation.T + np.asarray(new_centre)
            new_ring = [self.add_vertex(p) for p in placed]
            self.quads[face] = tuple(new_ring)  # the old face becomes the new cap
            for k in range(4):
                p, q = ring[k], ring[(k + 1) % 4]
                self.quads.append((p, q, new_ring[(k + 1) % 4], new_ring[k]))
            ring = new_ring
        return face


def _build_cage(prop: dict[str, float]) -> tuple[np.ndarray, np.ndarray, tuple[_Bone, ...]]:
    half_l, half_w, height = prop["body_length"] / 2, prop["body_width"] / 2, prop["body_height"]
    cage = _Cage()
    nx, ny, nz = 4, 3, 2  # three lateral divisions: the middle column straddles y = 0
    cage.box((-half_l, -half_w, 0.0), (half_l, half_w, height), (nx, ny, nz))
    faces = cage.box_faces
    bones: list[_Bone] = []

    def add_bone(name, parent, start, end, thickness, dofs):
        bones.append(
            _Bone(
                name,
                parent,
                np.asarray(start, float),
                np.asarray(end, float),
                thickness,
                tuple(dofs),
            )
        )
        return len(bones) - 1

    mid_z = height / 2
    back = add_bone(
        "torso_back", -1, (0.0, 0.0, mid_z), (-0.9 * half_l, 0.0, mid_z), 0.5 * height, ()
    )
    front = add_bone(
        "torso_front",
        back,
        (0.0, 0.0, mid_z),
        (0.9 * half_l, 0.0, mid_z),
        0.5 * height,
        (("spine_bend", _Z), ("spine_arch", -_Y)),
    )

    leg_len, leg_w = prop["leg_length"], prop["leg_width"]
    cell_x, cell_y = 2 * half_l / nx, 2 * half_w / ny
    for leg in _LEGS:
        i = nx - 1 if leg.startswith("front") else 0
        j = ny - 1 if leg.endswith("left") else 0
        face = faces[(2, -1, i, j)]  # bottom face
        corners = np.array([cage.vertices[v] for v in cage.quads[face]])
        c = corners.mean(axis=0)
        square = np.array([leg_w / cell_x, leg_w / cell_y, 1.0])  # square legs whatever the cell
        knee = c + (0, 0, -0.5 * leg_len)
        foot = c + (0, 0, -leg_len)
        cage.extrude(face, [(knee, -_Z, 0.8 * square), (foot, -_Z, 0.65 * square)])
        hip = c + (0, 0, 0.25 * height)
        parent = front if leg.startswith("front") else back
        upper = add_bone(
            f"{leg}_upper",
            parent,
            hip,
            knee,
            0.5 * leg_w,
            ((f"{leg}_hip_swing", -_Y), (f"{leg}_hip_spread", _X)),
        )
        add_bone(f"{leg}_lower", upper, knee, foot, 0.4 * leg_w, ((f"{leg}_knee", -_Y),))

    # neck and head from the upper middle quad of the front face, tail from the back one
    neck_face = faces[(0, 1, 1, 1)]
    c = np.array([cage.vertices[v] for v in cage.quads[neck_face]]).mean(axis=0)
    neck_len, head_len = prop["neck_length"], prop["head_length"]
    neck_dir = np.array([0.6, 0.0, 0.8])
    neck_mid = c + 0.5 * neck_len * neck_dir
    head_base = c + neck_len * neck_dir
    head_mid = head_base + (0.45 * head_len, 0.0, 0.05)
    snout = head_base + (head_len, 0.0, -0.1 * head_len)
    cage.extrude(
        neck_face,
        [
            (neck_mid, neck_dir, (1.0, 0.75, 0.75)),
            (head_base, _X + 0.5 * _Z, (1.0, 0.8, 0.8)),
            (head_mid, _X, (1.0, 1.2, 1.1)),
            (snout, _X, (1.0, 0.55, 0.55)),
        ],
    )
    neck = add_bone(
        "neck",
        front,
        c - (0.15 * half_l, 0, 0),
        head_base,
        0.5 * cell_y,
        (("neck_pitch", -_Y), ("neck_yaw", _Z)),
    )
    add_bone("head", neck, head_base, snout, 0.6 * cell_y, (("head_pitch", -_Y), ("head_yaw", _Z)))

    tail_face = faces[(0, -1, 1, 1)]
    c = np.array([cage.vertices[v] for v in cage.quads[tail_face]]).mean(axis=0)
    tail_len = prop["tail_length"]
    tail_dir = np.array([-0.9, 0.0, 0.35])
    tail_dir /= np.linalg.norm(tail_dir)
    t1, t2, t3 = (c + f * tail_len * tail_dir for f in (0.33, 0.66, 1.0))
    cage.extrude(
        tail_face, [(t1, -_X, (1, 0.5, 0.5)), (t2, -_X, (1, 0.4, 0.4)), (t3, -_X, (1, 0.3, 0.3))]
    )
    tail = add_bone("tail", back, c, t2, 0.25 * cell_y, (("tail_pitch", _Y), ("tail_yaw", _Z)))
    add_bone("tail_tip", tail, t2, t3, 0.2 * cell_y, (("tail_tip_pitch", _Y), ("tail_tip_yaw", _Z)))

    return np.array(cage.vertices), np.array(cage.quads, dtype=np.int64), tuple(bones)


def _triangulate_quads(vertices: np.ndarray, quads: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split each quad into four triangles around its centroid (mirror-symmetric split)."""
    centres = vertices[quads].mean(axis=1)
    centre_ids = len(vertices) + np.arange(len(quads))
    tris = [np.stack([quads[:, k], quads[:, (k + 1) % 4], centre_ids], axis=1) for k in range(4)]
    faces = np.stack(tris, axis=1).reshape(-1, 3)
    return np.vstack([vertices, centres]), faces


def _segment_distance(points: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    d = end - start
    t = np.clip((points - start) @ d / (d @ d), 0.0, 1.0)
    return np.linalg.norm(points - (start + t[:, None] * d), axis=1)


def skinning_weights(vertices: np.ndarray, bones, sharpness: float = 0.6) -> np.ndarray:
    """Smooth bone weights float64 ``[N, B]`` (rows sum to 1) from thickness-scaled distances."""
    dist = np.stack([_segment_distance(vertices, b.start, b.end) / b.thickness for b in bones], 1)
    excess = dist - dist.min(axis=1, keepdims=True)
    weights = np.exp(-((excess / sharpness) ** 2))
    weights[weights < 1e-6] = 0.0  # far bones exactly zero: no leakage across the body
    return weights / weights.sum(axis=1, keepdims=True)


@functools.lru_cache(maxsize=16)
def _template(seed: int, resolution: int, variation: float, scales: tuple = ()) -> _Template:
    import trimesh.remesh

    cage_vertices, quads, bones = _build_cage(_proportions(seed, variation, scales))
    vertices, faces = _triangulate_quads(cage_vertices, quads)
    if resolution > 0:
        vertices, faces = trimesh.remesh.subdivide_loop(vertices, faces, iterations=resolution)
    vertices = np.ascontiguousarray(vertices, dtype=np.float64)
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    weights = skinning_weights(vertices, bones)
    for array in (vertices, faces, weights):
        array.flags.writeable = False  # cached: callers get copies
    return _Template(vertices, faces, bones, weights)


def _validate_pose(pose) -> dict[str, float]:
    if pose is None:
        return {}
    if not isinstance(pose, dict):
        raise ConfigError(f"pose must be a dict of joint angles or None, got {type(pose).__name__}")
    unknown = sorted(set(pose) - set(POSE_LIMITS))
    if unknown:
        raise ConfigError(f"unknown pose joint(s) {unknown}; known: {sorted(POSE_LIMITS)}")
    angles = {k: float(v) for k, v in pose.items()}
    bad = [k for k, v in angles.items() if not np.isfinite(v)]
    if bad:
        raise ConfigError(f"pose angles must be finite, got non-finite values for {bad}")
    return angles


def _validate_proportions(proportions) -> tuple:
    if proportions is None:
        return ()
    if not isinstance(proportions, dict):
        raise ConfigError(
            f"proportions must be a dict of factors or None, got {type(proportions).__name__}"
        )
    unknown = sorted(set(proportions) - set(PROPORTIONS))
    if unknown:
        raise ConfigError(f"unknown proportion(s) {unknown}; known: {sorted(PROPORTIONS)}")
    factors = {k: float(v) for k, v in proportions.items()}
    bad = sorted(k for k, v in factors.items() if not (np.isfinite(v) and 0.25 <= v <= 4.0))
    if bad:
        raise ConfigError(f"proportion factors must be in [0.25, 4], got {bad}")
    return tuple(sorted(factors.items()))


def _bone_transforms(bones, angles: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """Global rigid transforms ``x -> R x + t`` per bone: rotations [B,3,3], translations [B,3]."""
    rotations = np.zeros((len(bones), 3, 3))
    translations = np.zeros((len(bones), 3))
    for b, bone in enumerate(bones):  # parents come before children
        local = np.eye(3)
        for name, axis in bone.dofs:
            local = local @ _rotation(axis, angles.get(name, 0.0))
        local_t = bone.start - local @ bone.start  # rotate about the joint
        if bone.parent < 0:
            rotations[b], translations[b] = local, local_t
        else:
            pr, pt = rotations[bone.parent], translations[bone.parent]
            rotations[b], translations[b] = pr @ local, pr @ local_t + pt
    return rotations, translations


def _asymmetry_bump(vertices: np.ndarray, amount: float) -> np.ndarray:
    """Outward bulge on the left flank (y > 0) of the torso, ``amount`` x the torso half-width."""
    flank = vertices[np.abs(vertices[:, 0]) < 0.3]
    half_width = float(flank[:, 1].max())
    centre = np.array([-0.2, half_width, float(np.median(flank[:, 2]))])
    radius = 0.8 * half_width
    falloff = np.exp(-np.sum((vertices - centre) ** 2, axis=1) / (2 * radius**2))
    left = np.clip(vertices[:, 1] / half_width, 0.0, 1.0) ** 2  # 0 on the midline: smooth
    moved = vertices.copy()
    moved[:, 1] += amount * half_width * falloff * left
    return moved


def articulated_shape(
    pose: dict[str, float] | None = None,
    *,
    seed: int = 0,
    resolution: int = 2,
    variation: float = 0.1,
    asymmetry: float = 0.0,
    proportions: dict[str, float] | None = None,
    name: str | None = None,
) -> TriMesh:
    """The procedural four-legged shape in a pose, as a :class:`~unispec_torch.mesh.io.TriMesh`.

    Args:
        pose: joint angles in radians by name (see :data:`POSE_LIMITS`), ``None`` = rest pose.
            Linear blend skinning: ``v' = sum_b w_b(v) (R_b v + t_b)`` with the bones' forward
            kinematics.
        seed: chooses the body proportions (each of 8 lengths jittered by up to
            ``±variation``, identically on both sides). Vertex order does not depend on it.
        resolution: Loop subdivision steps of the 528-triangle cage; vertices are
            ``226, 898, 3,586`` for ``0, 1, 2`` (3 gives 14,338).
        variation: relative jitter of the proportions (``0`` = canonical animal).
        asymmetry: ``0`` keeps the shape exactly mirror-symmetric about ``y = 0`` (the
            realistic hard case for intrinsic matching); ``> 0`` adds a bulge on the left flank
            of that height relative to the torso half-width (e.g. ``0.3``), a mild intrinsic
            asymmetry.
        proportions: factors on the body lengths of :data:`PROPORTIONS` by name (e.g.
            ``{"leg_length": 1.8, "leg_width": 1.5}``: a non-isometric relative of the
            canonical animal). The cage's topology does not depend on them, so vertex ``i``
            is the same point of the body for any proportions: the ground truth stays the
            identity.
        name: the mesh name (default ``"synthetic-<seed>"``).

    Returns:
        TriMesh with float64 ``[N, 3]`` vertices and int64 ``[F, 3]`` faces; ``N`` and the
        vertex order are the same for every pose, so the ground truth between two poses is the
        identity.

    Example:
        >>> mesh = articulated_shape({"front_left_knee": 0.5})
        >>> mesh.num_vertices
        3586
    """
    if not isinstance(resolution, (int, np.integer)) or not 0 <= resolution <= 4:
        raise ConfigError(f"resolution must be an int in [0, 4], got {resolution!r}")
    if not np.isfinite(variation) or not 0.0 <= variation < 0.5:
        raise ConfigError(f"variation must be in [0, 0.5), got {variation!r}")
    if not np.isfinite(asymmetry) or not 0.0 <= asymmetry <= 1.0:
        raise ConfigError(f"asymmetry must be in [0, 1], got {asymmetry!r}")
    angles = _validate_pose(pose)
    scales = _validate_proportions(proportions)
    template = _template(int(seed), int(resolution), float(variation), scales)
    rest = template.rest_vertices
    if asymmetry > 0:
        rest = _asymmetry_bump(rest, asymmetry)
    rotations, translations = _bone_transforms(template.bones, angles)
    # per bone transformed positions [B, N, 3], blended by the weights
    moved = np.einsum("bij,nj->bni", rotations, rest) + translations[:, None, :]
    vertices = np.einsum("nb,bni->ni", template.weights, moved)
    return _make_mesh(vertices, template.faces.copy(), name or f"synthetic-{seed}")


def _make_mesh(vertices: np.ndarray, faces: np.ndarray, name: str) -> TriMesh:
    # The template is clean by construction (closed, manifold, outward; see the tests), so the
    # constructor is enough: load_mesh's validation would only cost time per pose.
    return TriMesh(vertices, faces, name=name)


def random_pose(rng=None, amplitude: float = 1.0) -> dict[str, float]:
    """A random pose: every joint of :data:`POSE_LIMITS` uniform in ``±amplitude * limit``.

    Args:
        rng: ``numpy.random.Generator`` or an int seed (``None`` = seed 0, deterministic).
        amplitude: scale of the limits; ``1`` bends joints up to 0.15-0.7 rad.

    Returns:
        dict name -> angle (float, radians) with every key of :data:`POSE_LIMITS`.
    """
    if not np.isfinite(amplitude) or amplitude < 0:
        raise ConfigError(f"amplitude must be finite and >= 0, got {amplitude!r}")
    if not isinstance(rng, np.random.Generator):
        rng = np.random.default_rng(0 if rng is None else rng)
    return {k: float(rng.uniform(-1.0, 1.0) * amplitude * lim) for k, lim in POSE_LIMITS.items()}


def synthetic_pair(seed: int = 0, *, resolution: int = 2, asymmetry: float = 0.0):
    """Two poses of one procedural animal: a nearly rest pose and a strongly bent one.

    The ground truth is the identity (vertex ``i`` of the source is vertex ``i`` of the target).

    Returns:
        (source, target) TriMesh pair, deterministic for a ``seed``.

    Example:
        >>> source, target = synthetic_pair(0)
        >>> bool((source.vertices != target.vertices).any())
        True
    """
    rng = np.random.default_rng([seed, 1])
    rest_pose = random_pose(rng, amplitude=0.15)
    bent_pose = random_pose(rng, amplitude=1.0)
    kwargs = {"seed": seed, "resolution": resolution, "asymmetry": asymmetry}
    return (
        articulated_shape(rest_pose, name=f"synthetic-{seed}-rest", **kwargs),
        articulated_shape(bent_pose, name=f"synthetic-{seed}-bent", **kwargs),
    )


@functools.lru_cache(maxsize=8)
def _symmetry_map(resolution: int) -> np.ndarray:
    from scipy.spatial import cKDTree

    rest = _template(0, resolution, 0.0).rest_vertices
    mirrored = rest * np.array([1.0, -1.0, 1.0])
    dist, index = cKDTree(rest).query(mirrored)
    scale = float(np.ptp(rest, axis=0).max())
    if dist.max() > 1e-9 * scale:  # the cage is symmetric by construction: this is a bug
        raise AssertionError(f"template is not mirror-symmetric (max gap {dist.max():.3g})")
    index = index.astype(np.int64)
    index.flags.writeable = False
    return index


def symmetry_map(*, resolution: int = 2) -> np.ndarray:
    """Left/right mirror vertex of every vertex: int64 ``[N]``, an involution (0-based).

    Exact for ``asymmetry=0`` (the template is mirror-symmetric about ``y = 0`` for every seed
    and pose vertex order); with ``asymmetry > 0`` it is the map of the symmetric template.
    """
    if not isinstance(resolution, (int, np.integer)) or not 0 <= resolution <= 4:
        raise ConfigError(f"resolution must be an int in [0, 4], got {resolution!r}")
    return _symmetry_map(int(resolution)).copy()
