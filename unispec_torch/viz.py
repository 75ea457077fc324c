"""Offscreen pictures of correspondences (matplotlib Agg, imported lazily).

Both shapes are drawn in a canonical frame so that a left/right flip is visible:

- each shape is centred at its area-weighted centroid and rotated onto its principal axes
  (longest first) with signs fixed by the third moments, and with the third axis the cross
  product of the first two, so the frame is a *proper* rotation: a mirror image is never
  produced by the alignment, and a flipped limb shows as swapped colours;
- when matches are given, the target is rotated onto the source by the best rigid fit of the
  matched samples (Kabsch, determinant +1): it fixes head/tail and up/down from the bulk of
  the map but cannot undo a mirror, so flipped limbs keep mismatched colours. A globally
  mirrored map can still be mimicked by a rotation (a human seen from behind), so the title
  also reports :func:`local_orientation_agreement` (near 1 for a correct map, near 0 for a
  mirror, robust to articulation) and flags a mirrored map;
- two views: along the third principal axis and from the negative side of the second
  (slightly oblique), so the left and right limbs of an animal (seen from below) or of a
  standing human (front view) appear side by side in one of them.

Surfaces are painted back to front as flat-shaded triangles (a 2-D ``PolyCollection``, fast
and depth-correct for closed and open meshes); samples are dots, hidden when the surface
covers them (a coarse depth buffer). Colours come from the source sample positions in the
canonical frame, each axis stretched to ``[0, 1]`` and used as R, G, B.

Example:
    >>> from unispec_torch.mesh.synthetic import synthetic_pair
    >>> import numpy as np, tempfile, os
    >>> source, target = synthetic_pair(0)
    >>> samples = np.arange(0, source.num_vertices, 40)
    >>> out = os.path.join(tempfile.mkdtemp(), "pair.png")
    >>> plot_correspondence(source, target, samples, samples, out) == out
    True
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from unispec_torch._checks import check_choice
from unispec_torch.errors import ConfigError, MeshError, TensorError
from unispec_torch.mesh.curvature import vertex_normals

__all__ = [
    "canonical_frame",
    "local_orientation_agreement",
    "position_colors",
    "plot_correspondence",
    "plot_error_curves",
    "plot_texture_transfer",
]

_GREY = np.array([0.82, 0.82, 0.82])
_UNMATCHED = np.array([0.45, 0.45, 0.45])


# ----------------------------------------------------------------------------- checks
def _mesh_arrays(mesh, what: str) -> tuple[np.ndarray, np.ndarray]:
    vertices = getattr(mesh, "vertices", None)
    faces = getattr(mesh, "faces", None)
    if vertices is None or faces is None:
        raise MeshError(f"{what} must be a mesh with vertices and faces, got {type(mesh).__name__}")
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    if vertices.ndim != 2 or vertices.shape[1] != 3 or len(vertices) == 0:
        raise MeshError(f"{what} vertices must be [N, 3] with N > 0, got {vertices.shape}")
    if faces.ndim != 2 or faces.shape[1] != 3 or len(faces) == 0:
        raise MeshError(f"{what} faces must be [F, 3] with F > 0, got {faces.shape}")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise MeshError(f"{what} faces index outside its {len(vertices)} vertices")
    if not np.isfinite(vertices).all():
        raise MeshError(f"{what} has non-finite vertex coordinates")
    return vertices, faces


def _indices(values, what: str, n: int, *, allow_unmatched: bool) -> np.ndarray:
    if hasattr(values, "detach"):
        values = values.detach().cpu().numpy()
    array = np.asarray(values)
    if array.ndim != 1 or array.size == 0:
        raise TensorError(f"{what} must be a non-empty 1-D index array, got shape {array.shape}")
    if array.dtype.kind not in "iu":
        raise TensorError(f"{what} must hold integer vertex indices, got dtype {array.dtype}")
    array = array.astype(np.int64)
    low = -1 if allow_unmatched else 0
    bad = (array < low) | (array >= n)
    if bad.any():
        allowed = f"[-1, {n})" if allow_unmatched else f"[0, {n})"
        raise TensorError(f"{int(bad.sum())} entries of {what} are outside {allowed}")
    return array


def _output_path(path) -> Path:
    path = Path(path)
    if path.suffix.lower() not in (".png", ".pdf", ".svg", ".jpg", ".jpeg"):
        raise ConfigError(f"picture path must end in .png, .pdf, .svg or .jpg, got {path.name!r}")
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)  # offscreen, whatever the user's default backend
    import matplotlib.pyplot as plt

    return plt


# ----------------------------------------------------------------------------- frames
def canonical_frame(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Area-weighted principal frame: ``(centre [3], rotation [3, 3])``, rows = axes.

    ``(v - centre) @ rotation.T`` gives canonical coordinates (longest axis first).
    ``det(rotation) = +1``; the first axis points to the side with the longer tail of the
    distribution (third moment), the second away from it (an animal's legs point down), the
    third is their cross product.
    """
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    weights = np.zeros(len(vertices))
    np.add.at(weights, faces.ravel(), np.repeat(area / 3.0, 3))
    if weights.sum() <= 0:
        weights = np.ones(len(vertices))
    weights = weights / weights.sum()
    centre = weights @ vertices
    centred = vertices - centre
    cov = (centred * weights[:, None]).T @ centred
    _, vecs = np.linalg.eigh(cov)
    axes = vecs[:, ::-1].T.copy()  # rows, largest variance first
    for k, wanted in ((0, 1.0), (1, -1.0)):  # axis 2 long tail downwards: legs down
        skew = weights @ (centred @ axes[k]) ** 3
        if skew * wanted < 0:
            axes[k] = -axes[k]
    axes[2] = np.cross(axes[0], axes[1])
    return centre, axes


def _rigid_fit(source_points: np.ndarray, target_points: np.ndarray) -> np.ndarray:
    """Rotation ``R`` (det +1) minimising ``sum |R t_i - s_i|^2`` about the points' centroids."""
    s = source_points - source_points.mean(axis=0)
    t = target_points - target_points.mean(axis=0)
    u, _, vt = np.linalg.svd(t.T @ s)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


def local_orientation_agreement(
    mesh_s,
    mesh_t,
    source_vertices,
    target_vertices,
    *,
    neighbours: int = 6,
    min_sine: float = 0.3,
) -> float:
    """Fraction of local triples of matches whose orientation the map keeps (no ground truth).

    For every matched source point ``p_i`` and pairs of its nearest matched neighbours
    ``p_j, p_k`` (Euclidean, on the source), compare the signs of
    ``det[p_j - p_i, p_k - p_i, n_i]`` on both shapes (``n`` the outward vertex normal). Local
    triples move almost rigidly under articulation, and a mirror reverses every sign, so the
    agreement is near 1 for a correct map and near 0 for a mirrored one, whatever the poses.
    Triples whose edge lengths change by more than 2x between the shapes (wrong matches) or
    that are nearly collinear (``|sine| < min_sine``) are skipped. Needs consistent winding.

    Args:
        mesh_s, mesh_t: meshes; source_vertices, target_vertices: int ``[n]`` matched pairs.

    Returns:
        float in ``[0, 1]``; NaN when fewer than 3 pairs or no triple qualifies.
    """
    from scipy.spatial import cKDTree

    vs, fs = _mesh_arrays(mesh_s, "mesh_s")
    vt, ft = _mesh_arrays(mesh_t, "mesh_t")
    src = _indices(source_vertices, "source_vertices", len(vs), allow_unmatched=False)
    tgt = _indices(target_vertices, "target_vertices", len(vt), allow_unmatched=False)
    if len(src) != len(tgt):
        raise TensorError(f"{len(src)} source vertices but {len(tgt)} target vertices")
    if len(src) < 3:
        return float("nan")
    p, q = vs[src], vt[tgt]
    n_s, n_t = vertex_normals(vs, fs)[src], vertex_normals(vt, ft)[tgt]
    k = min(neighbours, len(src) - 1)
    _, nn = cKDTree(p).query(p, k=k + 1)
    i = np.repeat(np.arange(len(src)), k - 1)
    j = nn[:, 1:k].reshape(-1)
    m = nn[:, 2 : k + 1].reshape(-1)

    def signed_sine(x, normals):
        a, b = x[j] - x[i], x[m] - x[i]
        det = np.einsum("ij,ij->i", np.cross(a, b), normals[i])
        return det / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-300)

    s_s, s_t = signed_sine(p, n_s), signed_sine(q, n_t)
    ratio_j = np.linalg.norm(q[j] - q[i], axis=1) / np.maximum(
        np.linalg.norm(p[j] - p[i], axis=1), 1e-300
    )
    ratio_m = np.linalg.norm(q[m] - q[i], axis=1) / np.maximum(
        np.linalg.norm(p[m] - p[i], axis=1), 1e-300
    )
    good = (np.abs(s_s) > min_sine) & (np.abs(s_t) > min_sine)
    good &= (ratio_j > 0.5) & (ratio_j < 2.0) & (ratio_m > 0.5) & (ratio_m < 2.0)
    if not good.any():
        return float("nan")
    return float(np.mean(np.sign(s_s[good]) == np.sign(s_t[good])))


def _orientation_summary(mesh_s, mesh_t, pairs_s, pairs_t) -> str:
    agreement = local_orientation_agreement(mesh_s, mesh_t, pairs_s, pairs_t)
    if not np.isfinite(agreement):
        return ""
    text = f"; local orientation kept by {agreement:.0%} of triples"
    if agreement < 0.5:
        text += " (MAP LOOKS MIRRORED)"
    return text


def _align_target(cvs, cvt, pairs_s, pairs_t, align: str) -> np.ndarray:
    """Target canonical coordinates rotated (never reflected) onto the source's."""
    if align == "pca" or len(pairs_s) < 3:
        return cvt
    rotation = _rigid_fit(cvs[pairs_s], cvt[pairs_t])
    centre_t = cvt[pairs_t].mean(axis=0)
    centre_s = cvs[pairs_s].mean(axis=0)
    return (cvt - centre_t) @ rotation.T + centre_s


def position_colors(points: np.ndarray, reference: np.ndarray | None = None) -> np.ndarray:
    """RGB float ``[n, 3]`` in ``[0, 1]``: coordinates stretched over ``reference``'s range."""
    reference = points if reference is None else reference
    lo, hi = reference.min(axis=0), reference.max(axis=0)
    span = np.where(hi - lo > 0, hi - lo, 1.0)
    # R = longest axis, G = third axis (left/right of an animal: the eye's most sensitive
    # channel makes a flip obvious), B = second axis
    return np.clip((points - lo) / span, 0.0, 1.0)[:, [0, 2, 1]]


def _view_basis(view: int) -> np.ndarray:
    """Rows: screen x, screen y, towards the viewer (in canonical coordinates)."""
    if view == 0:  # along the third axis: the plane of the two longest axes
        towards = np.array([0.0, -0.3, 1.0])
    else:  # along the second axis, from its negative side: an animal seen from below, legs
        # spread left and right (the second axis points away from the legs)
        towards = np.array([0.0, -1.0, 0.3])
    towards /= np.linalg.norm(towards)
    right = np.array([1.0, 0.0, 0.0])
    up = np.cross(towards, right)
    return np.stack([right, up, towards])


def _draw(
    ax,
    vertices,
    faces,
    basis,
    face_colors=None,
    points=None,
    point_colors=None,
    point_markers=None,
    point_size=22.0,
):
    """Paint a mesh back to front and the visible points on top (2-D axes)."""
    from matplotlib.collections import PolyCollection

    screen = vertices @ basis.T  # x, y, depth (larger = nearer)
    tri = screen[faces]
    order = np.argsort(tri[:, :, 2].mean(axis=1))
    normals = np.cross(
        vertices[faces[:, 1]] - vertices[faces[:, 0]], vertices[faces[:, 2]] - vertices[faces[:, 0]]
    )
    lengths = np.linalg.norm(normals, axis=1)
    lengths[lengths == 0] = 1.0
    shade = 0.45 + 0.55 * np.abs(normals @ basis[2]) / lengths  # two-sided: open meshes too
    base = np.broadcast_to(_GREY, (len(faces), 3)) if face_colors is None else face_colors
    colors = np.clip(base * shade[:, None], 0.0, 1.0)
    collection = PolyCollection(
        tri[order, :, :2], facecolors=colors[order], edgecolors="none", antialiased=False
    )
    ax.add_collection(collection)
    lo, hi = screen[:, :2].min(axis=0), screen[:, :2].max(axis=0)
    pad = 0.05 * (hi - lo).max()
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.axis("off")
    if points is None or len(points) == 0:
        return
    visible = _visible(screen, faces, points @ basis.T)
    p = points @ basis.T
    for marker in np.unique(point_markers):
        sel = visible & (point_markers == marker)
        ax.scatter(
            p[sel, 0],
            p[sel, 1],
            c=point_colors[sel],
            s=point_size,
            marker=marker,
            edgecolors="black",
            linewidths=0.4,
            zorder=3,
        )


def _visible(screen: np.ndarray, faces: np.ndarray, points: np.ndarray, res: int = 160):
    """Points not hidden by the surface, from a coarse depth buffer of triangle samples."""
    lo, hi = screen[:, :2].min(axis=0), screen[:, :2].max(axis=0)
    cell = (hi - lo).max() / res
    # barycentric samples (corners, edge midpoints, centroid) stand in for raster coverage
    weights = np.array(
        [
            [1, 0, 0],
            [0, 1, 0],
            [0, 0, 1],
            [0.5, 0.5, 0],
            [0, 0.5, 0.5],
            [0.5, 0, 0.5],
            [1 / 3, 1 / 3, 1 / 3],
        ]
    )
    samples = np.einsum("kj,fjc->fkc", weights, screen[faces]).reshape(-1, 3)
    ij = np.floor((samples[:, :2] - lo) / cell).astype(np.int64).clip(0, res)
    depth = np.full((res + 1, res + 1), -np.inf)
    np.maximum.at(depth, (ij[:, 0], ij[:, 1]), samples[:, 2])
    pij = np.floor((points[:, :2] - lo) / cell).astype(np.int64).clip(0, res)
    # a point is hidden when the surface in its cell is nearer by more than two cells
    return points[:, 2] >= depth[pij[:, 0], pij[:, 1]] - 2.5 * cell


def _patch_colors(vertices, faces, centres, colors, strength: float = 0.45) -> np.ndarray:
    """Face colours float ``[F, 3]``: each vertex tinted by its nearest centre's colour."""
    from scipy.spatial import cKDTree

    _, nearest = cKDTree(centres).query(vertices)
    tint = (1.0 - strength) * _GREY + strength * colors[nearest]
    return tint[faces].mean(axis=1)


# ----------------------------------------------------------------------------- pictures
def plot_correspondence(
    mesh_s,
    mesh_t,
    source_samples,
    matched_target_vertices,
    path,
    *,
    title: str | None = None,
    align: str = "matches",
    point_size: float = 22.0,
    fill: bool = True,
    dpi: int = 110,
):
    """Two shapes side by side, matched samples in the same colour (colour = source position).

    Args:
        mesh_s, mesh_t: meshes with ``vertices [N, 3]`` and ``faces [F, 3]`` (``TriMesh``).
        source_samples: int ``[n]`` source vertex indices.
        matched_target_vertices: int ``[n]`` target vertex per sample, ``-1`` = unmatched
            (drawn as a dark grey cross on the source, nothing on the target).
        path: output picture (``.png``, ``.pdf``, ``.svg``, ``.jpg``); folders are created.
        title: figure title.
        align: ``"matches"`` (default: the target rotated onto the source by the best rigid
            fit of the matched samples, a rotation, never a reflection) or ``"pca"`` (each
            shape in its own principal frame).
        point_size, dpi: sample dot size and resolution.
        fill: also tint the surfaces: every vertex takes the (lightened) colour of its nearest
            matched sample, on the source, and of its nearest matched target vertex on the
            target, so a flipped limb shows as a whole patch of the wrong colour.

    Returns:
        ``path`` as given.

    Raises:
        MeshError, TensorError, ConfigError: bad meshes, indices or options.
    """
    vs, fs = _mesh_arrays(mesh_s, "mesh_s")
    vt, ft = _mesh_arrays(mesh_t, "mesh_t")
    samples = _indices(source_samples, "source_samples", len(vs), allow_unmatched=False)
    matches = _indices(
        matched_target_vertices, "matched_target_vertices", len(vt), allow_unmatched=True
    )
    if len(samples) != len(matches):
        raise TensorError(
            f"{len(samples)} source samples but {len(matches)} matched target vertices"
        )
    check_choice(align, "align", ("matches", "pca"))
    given, path = path, _output_path(path)

    cs, rs = canonical_frame(vs, fs)
    ct, rt = canonical_frame(vt, ft)
    cvs, cvt = (vs - cs) @ rs.T, (vt - ct) @ rt.T
    matched = matches >= 0
    cvt = _align_target(cvs, cvt, samples[matched], matches[matched], align)
    colors = position_colors(cvs[samples])
    colors[~matched] = _UNMATCHED
    markers = np.where(matched, "o", "X")
    face_s = face_t = None
    if fill and matched.any():
        face_s = _patch_colors(cvs, fs, cvs[samples[matched]], colors[matched])
        face_t = _patch_colors(cvt, ft, cvt[matches[matched]], colors[matched])

    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 8.5))
    names = (getattr(mesh_s, "name", None) or "source", getattr(mesh_t, "name", None) or "target")
    for row in range(2):
        basis = _view_basis(row)
        _draw(
            axes[row, 0],
            cvs,
            fs,
            basis,
            face_colors=face_s,
            points=cvs[samples],
            point_colors=colors,
            point_markers=markers,
            point_size=point_size,
        )
        _draw(
            axes[row, 1],
            cvt,
            ft,
            basis,
            face_colors=face_t,
            points=cvt[matches[matched]],
            point_colors=colors[matched],
            point_markers=np.full(matched.sum(), "o"),
            point_size=point_size,
        )
    view_names = ("view along 3rd principal axis", "view along 2nd principal axis")
    for row in range(2):
        axes[row, 0].set_title(f"{names[0]} ({view_names[row]})", fontsize=9)
        axes[row, 1].set_title(f"{names[1]} ({view_names[row]})", fontsize=9)
    summary = f"{int(matched.sum())}/{len(matches)} samples matched"
    summary += _orientation_summary(mesh_s, mesh_t, samples[matched], matches[matched])
    fig.suptitle(f"{title}\n{summary}" if title else summary, fontsize=11)
    # fixed layout (not tight_layout): panels do not move with the title's length
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.02, top=0.88, wspace=0.04, hspace=0.1)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return given


def plot_error_curves(
    curves: dict,
    path,
    *,
    title: str | None = None,
    xlabel: str = "geodesic error / sqrt(area)",
    dpi: int = 110,
):
    """Cumulative error curves, one line per label, AUC in the legend.

    Args:
        curves: ``{label: (thresholds [T], fraction [T])}`` as from
            :func:`unispec_torch.metrics.error_curve` (numpy or torch).
        path: output picture.
        title, xlabel: the normaliser belongs in ``xlabel`` (never mix two in one plot).

    Returns:
        ``path``.
    """
    from unispec_torch.metrics import auc

    if not isinstance(curves, dict) or not curves:
        raise ConfigError("curves must be a non-empty dict {label: (thresholds, fraction)}")
    prepared = {}
    for label, curve in curves.items():
        try:
            thr, frac = curve
        except (TypeError, ValueError) as exc:
            raise TensorError(f"curve {label!r} must be a (thresholds, fraction) pair") from exc
        thr = np.asarray(thr.detach().cpu() if hasattr(thr, "detach") else thr, dtype=float)
        frac = np.asarray(frac.detach().cpu() if hasattr(frac, "detach") else frac, dtype=float)
        if thr.ndim != 1 or frac.shape != thr.shape or len(thr) < 2:
            raise TensorError(
                f"curve {label!r}: thresholds {thr.shape} and fraction {frac.shape} must be "
                "equal-length 1-D arrays (>= 2 points)"
            )
        if not (np.isfinite(thr).all() and np.isfinite(frac).all()):
            raise TensorError(f"curve {label!r} has non-finite values")
        prepared[label] = (thr, frac)
    given, path = path, _output_path(path)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6, 4.5))
    for label, (thr, frac) in prepared.items():
        ax.plot(thr, frac, label=f"{label} (AUC {auc(thr, frac):.3f})", linewidth=1.6)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("fraction of matches")
    ax.set_ylim(0, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return given


def plot_texture_transfer(
    mesh_s,
    mesh_t,
    dense_map,
    path,
    *,
    direction: str = "target_to_source",
    title: str | None = None,
    dpi: int = 110,
):
    """Colour every source vertex by its position and carry it to the target through a map.

    Args:
        mesh_s, mesh_t: meshes.
        dense_map: ``direction="target_to_source"`` (default, a pull-back as texture transfer
            uses): int ``[N_t]`` source vertex of every target vertex. ``"source_to_target"``:
            int ``[N_s]`` target vertex of every source vertex (a target vertex hit by several
            takes their mean colour). ``-1`` / never hit: grey.
        path: output picture.

    Returns:
        ``path``.
    """
    vs, fs = _mesh_arrays(mesh_s, "mesh_s")
    vt, ft = _mesh_arrays(mesh_t, "mesh_t")
    check_choice(direction, "direction", ("target_to_source", "source_to_target"))
    pull = direction == "target_to_source"
    length, n_values = (len(vt), len(vs)) if pull else (len(vs), len(vt))
    values = _indices(dense_map, "dense_map", n_values, allow_unmatched=True)
    if len(values) != length:
        side = "target" if pull else "source"
        raise TensorError(
            f"dense_map has {len(values)} entries but the {side} has {length} vertices "
            f"(direction={direction!r})"
        )
    given, path = path, _output_path(path)
    cs, rs = canonical_frame(vs, fs)
    ct, rt = canonical_frame(vt, ft)
    cvs, cvt = (vs - cs) @ rs.T, (vt - ct) @ rt.T
    source_colors = position_colors(cvs)
    target_colors = np.tile(_UNMATCHED, (len(vt), 1))
    if pull:
        ok = values >= 0
        target_colors[ok] = source_colors[values[ok]]
        pairs_s, pairs_t = values[ok], np.flatnonzero(ok)
    else:
        ok = values >= 0
        sums = np.zeros((len(vt), 3))
        counts = np.zeros(len(vt))
        np.add.at(sums, values[ok], source_colors[ok])
        np.add.at(counts, values[ok], 1.0)
        hit = counts > 0
        target_colors[hit] = sums[hit] / counts[hit, None]
        pairs_s, pairs_t = np.flatnonzero(ok), values[ok]
    step = max(1, len(pairs_s) // 5000)
    cvt = _align_target(cvs, cvt, pairs_s[::step], pairs_t[::step], "matches")
    face_s = source_colors[fs].mean(axis=1)
    face_t = target_colors[ft].mean(axis=1)
    plt = _pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 8.5))
    for row in range(2):
        basis = _view_basis(row)
        _draw(axes[row, 0], cvs, fs, basis, face_colors=face_s)
        _draw(axes[row, 1], cvt, ft, basis, face_colors=face_t)
    names = (getattr(mesh_s, "name", None) or "source", getattr(mesh_t, "name", None) or "target")
    axes[0, 0].set_title(f"{names[0]}: colour = position", fontsize=9)
    axes[0, 1].set_title(f"{names[1]}: colour transferred through the map", fontsize=9)
    coverage = float((target_colors != _UNMATCHED).any(axis=1).mean())
    summary = f"{coverage:.0%} of target vertices coloured"
    summary += _orientation_summary(mesh_s, mesh_t, pairs_s[::step], pairs_t[::step])
    fig.suptitle(f"{title}\n{summary}" if title else summary, fontsize=11)
    # fixed layout (not tight_layout): panels do not move with the title's length
    fig.subplots_adjust(left=0.02, right=0.98, bottom=0.02, top=0.88, wspace=0.04, hspace=0.1)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return given
