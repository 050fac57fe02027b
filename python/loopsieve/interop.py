"""Pose graphs from and to GTSAM and Open3D. Every conversion builds its graph with
:meth:`PoseGraph.from_arrays` (ids, roles and checks as there); neither library is a dependency —
each is imported when its functions are called.

GTSAM (``pip install gtsam``)
    :func:`from_gtsam` reads a ``NonlinearFactorGraph`` of ``BetweenFactorPose2`` /
    ``BetweenFactorPose3`` and ``PriorFactorPose2/3`` (prior edges; a 3D ``GPSFactor`` is a position
    prior) and its ``Values``; :func:`to_gtsam` writes one (position priors as ``GPSFactor`` in 3D, a
    custom factor of the same error in 2D, where GTSAM has none). Vertex ids come from the keys by one
    fixed, reversible rule (:func:`key_to_id`, undone by :func:`id_to_key` and :func:`to_gtsam`): the
    engine keeps ids within ±2^53 (exact as TUM timestamps), so a plain integer key 0…2^53 is its own
    id, while a symbol key (``gtsam.symbol('x', 5)`` = ``ord('x')·2^56 + 5``, including characters ≥
    0x80, whose keys are ≥ 2^63) becomes the negative id ``−2^53 + c·2^45 + index`` — ascending in
    (character, index), so ``x4 → x5`` is odometry. Symbol indices ≥ 2^45 (e.g. ``LabeledSymbol`` keys)
    and plain keys > 2^53 are refused with a message; they need the engine to take any int64 id.

    Information: Pose2's tangent ``(x, y, θ)`` is g2o's, so 2D information is taken as is; Pose3's
    tangent is ``(ω, v)`` (rotation first) and its error the full rotation angle, g2o's
    ``(t, vec q)`` with ``vec q ≈ ω/2``, so ``Ω_gtsam = Pᵀ Ω P``, ``P = [[0, I], [½I, 0]]``
    (docs/conventions.md, "How this differs from GTSAM"). Both then minimise the same cost to third
    order in the residuals.

Open3D (``open3d.pipelines.registration.PoseGraph``)
    :func:`from_open3d` / :func:`to_open3d`. Open3D's edge from ``source_node_id`` s to
    ``target_node_id`` t holds ``transformation`` T that maps points of s into the frame of t (the
    result of ``registration_icp(source, target)``), so that ``T = pose_t⁻¹ · pose_s`` for node poses
    ``pose`` (world from node), and an information matrix on the misalignment vector
    ``(α, β, γ, a, b, c)`` — rotation first, the rotation part ≈ the angle (not half of it) — of
    ``T⁻¹ · pose_t⁻¹ · pose_s`` (Open3D, ``cpp/open3d/pipelines/registration/GlobalOptimization.cpp``:
    ``GetMisalignmentVector`` and ``GetLinearized6DVector``; the multiway-registration tutorial,
    https://www.open3d.org/docs/release/tutorial/pipelines/multiway_registration.html, adds odometry
    as ``PoseGraphEdge(i, i + 1, T_icp, info, uncertain=False)`` with node poses ``inv(odometry)``).
    loopsieve's edge is written ``s → t`` with the measurement ``Z = T⁻¹`` (the pose of t in the
    frame of s), so that Open3D's odometry ``i → i + 1`` is loopsieve's odometry chain; its
    information is Open3D's transported to that edge's error to first order (``e_open3d ≈ −M e``,
    ``M = [[0, 2Rᵀ], [Rᵀ, −2Rᵀ[t]×]]`` for ``T = (R, t)``, ``Ω = Mᵀ Ω_open3d M``). Roles: an
    ``uncertain`` edge is a loop closure; a certain one is odometry when it joins node k to node
    k + 1, else a known inlier (Gaussian and never judged, as Open3D treats certain edges).
    Open3D's ``confidence`` (its line-process output) is not read; :func:`to_open3d` leaves it at 1.
    Nodes have no ids in Open3D: node k is vertex ``ids[k]`` (ids 0…N−1 from :func:`from_open3d`).
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from . import _core
from ._poses import from_matrices, invert_rows, to_matrices
from .graph import ORIGINS, ROLES, PoseGraph

__all__ = ["from_gtsam", "from_open3d", "id_to_key", "key_to_id", "poses_from_gtsam", "to_gtsam", "to_open3d"]

# Pose3 information: our (t, vec q) from GTSAM's (ω, v): e_ours ≈ P · e_gtsam.
_P3 = np.zeros((6, 6))
_P3[0:3, 3:6] = np.eye(3)
_P3[3:6, 0:3] = 0.5 * np.eye(3)
_P3_INV = np.linalg.inv(_P3)

PRIORS = ("keep", "anchor", "refuse")
ROBUST = ("refuse", "strip")


def _gtsam():
    try:
        import gtsam
    except ImportError:
        raise ImportError("this conversion needs GTSAM: pip install gtsam") from None
    return gtsam


# ---------------------------------------------------------------------------------------------- keys
#: Bits of a symbol key's index that fit an id (the engine keeps ids within ±2^53).
SYMBOL_INDEX_BITS = 45
_SYMBOL_BASE = -(1 << 53)
_MAX_ID = 1 << 53


def key_to_id(key: int) -> int:
    """The vertex id of a GTSAM key (see the module doc): a plain key 0…2^53 is its own id; a symbol
    key (character c ≠ 0 in the top byte, index below 2^45) is ``−2^53 + c·2^45 + index``, negative
    and ascending with (c, index). Other keys are refused (the engine keeps ids within ±2^53)."""
    key = int(key)
    c, index = key >> 56, key & ((1 << 56) - 1)
    if c == 0 and key <= _MAX_ID:
        return key
    if c != 0 and index < (1 << SYMBOL_INDEX_BITS):
        return _SYMBOL_BASE + (c << SYMBOL_INDEX_BITS) + index
    raise _core.GraphError(
        f"GTSAM key {key_name(key)} ({key}) has no loopsieve id: ids are kept within ±2^53, which holds "
        f"plain keys up to 2^53 and symbol keys with an index below 2^{SYMBOL_INDEX_BITS}; renumber the keys"
    )


def id_to_key(i: int) -> int:
    """The GTSAM key of a vertex id (the inverse of :func:`key_to_id`): ids ≥ 0 are their own keys, ids
    in −2^53 + 2^45 … −1 the symbol keys; lower ids have no key and are refused."""
    i = int(i)
    if i >= 0:
        return i
    v = i - _SYMBOL_BASE
    c, index = v >> SYMBOL_INDEX_BITS, v & ((1 << SYMBOL_INDEX_BITS) - 1)
    if c == 0:
        raise _core.GraphError(
            f"vertex id {i} has no GTSAM key (negative ids from −2^53 + 2^{SYMBOL_INDEX_BITS} up map to "
            "symbol keys); renumber the vertices"
        )
    return (c << 56) | index


def key_name(key: int) -> str:
    """A GTSAM key for messages: ``x5`` for a symbol key with a letter, else the number."""
    key = int(key)
    c, index = key >> 56, key & ((1 << 56) - 1)
    if 0 <= c < 0x80 and chr(c).isalpha():
        return f"{chr(c)}{index}"
    return str(key)


# ---------------------------------------------------------------------------------------------- information
def _information(gtsam, noise, where: str, robust: str) -> np.ndarray:
    """The information matrix of a GTSAM noise model (GTSAM's tangent order)."""
    nm = gtsam.noiseModel
    if isinstance(noise, nm.Robust):
        if robust != "strip":
            raise _core.GraphError(
                f"{where} has a robust noise model (noiseModel.Robust); loopsieve's robust methods replace "
                "it (optimize(..., method=...)): pass robust='strip' to keep only its Gaussian part"
            )
        noise = noise.noise()
    if isinstance(noise, nm.Constrained):
        raise _core.GraphError(
            f"{where} has a constrained noise model (a hard constraint, zero sigma); give it finite sigmas"
        )
    if not isinstance(noise, nm.Gaussian):
        raise _core.GraphError(
            f"{where} has a {type(noise).__name__} noise model; "
            "expected Gaussian, Diagonal, Isotropic or Unit"
        )
    return np.asarray(noise.information(), dtype=np.float64)


def gtsam_information(info: np.ndarray, dim: int) -> np.ndarray:
    """Our information matrix (or (E, d, d) stack) in GTSAM's tangent order (see the module doc)."""
    return info if dim == 2 else _P3.T @ info @ _P3


def _our_information(info: np.ndarray, dim: int) -> np.ndarray:
    return info if dim == 2 else _P3_INV.T @ info @ _P3_INV


# ---------------------------------------------------------------------------------------------- gtsam poses
def _row(pose, dim: int) -> list[float]:
    if dim == 2:
        return [pose.x(), pose.y(), pose.theta()]
    q = pose.rotation().toQuaternion()
    t = pose.translation()
    return [t[0], t[1], t[2], q.x(), q.y(), q.z(), q.w()]


def _gtsam_pose(gtsam, row):
    if len(row) == 3:
        return gtsam.Pose2(float(row[0]), float(row[1]), float(row[2]))
    x, y, z, qx, qy, qz, qw = (float(v) for v in row)
    return gtsam.Pose3(gtsam.Rot3.Quaternion(qw, qx, qy, qz), gtsam.Point3(x, y, z))


def poses_from_gtsam(values, graph: PoseGraph) -> np.ndarray:
    """The poses of ``graph``'s vertices in a GTSAM ``Values`` (e.g. an optimiser's result), as pose rows
    in the order of ``graph.ids`` — for ``graph.with_poses(...)``."""
    at = values.atPose2 if graph.dim == 2 else values.atPose3
    return np.asarray([_row(at(id_to_key(i)), graph.dim) for i in graph.ids.tolist()], dtype=np.float64)


def _handle_priors(priors: str, found: list, ids: np.ndarray, poses: np.ndarray):
    """What becomes of GTSAM's prior factors; returns (poses, fixed ids).

    ``found``: (factor index, type name, id, mean row). With ``priors="keep"`` they are edges and not
    handled here. ``priors="refuse"``: an error. ``priors="anchor"``: the one prior of the graph anchors
    its vertex: the vertex starts at the prior's mean and is held there (a ``FIX``). Between factors are
    unchanged by moving every pose by one rigid motion, so GTSAM's optimum puts that vertex exactly at
    the prior's mean whatever its noise: the anchored graph has the same optimum."""
    if not found:
        return poses, None
    k, name, vid, _ = found[0]
    if priors != "anchor":
        raise _core.GraphError(
            f"factor {k} is a {name} on {key_name(id_to_key(vid))} and priors='refuse'; pass "
            "priors='keep' (prior edges) or priors='anchor' (hold that vertex at the prior's mean)"
        )
    if len(found) > 1:
        others = ", ".join(f"{j} ({key_name(id_to_key(v))})" for j, _, v, _ in found)
        raise _core.GraphError(
            f"priors='anchor' needs exactly one prior factor, the graph has {len(found)}: factors {others}; "
            "keep one (the gauge) and remove the others"
        )
    row = int(np.searchsorted(ids, vid))
    if row >= len(ids) or ids[row] != vid:
        raise _core.GraphError(f"factor {k} ({name}) is on {key_name(id_to_key(vid))}, which has no value")
    poses = poses.copy()
    poses[row] = found[0][3]
    return poses, np.array([vid], dtype=np.int64)


def from_gtsam(graph, values, *, priors: str = "keep", robust: str = "refuse", roles=None) -> PoseGraph:
    """A :class:`PoseGraph` from a GTSAM ``NonlinearFactorGraph`` and its ``Values`` (the initial guess).

    Factors: ``BetweenFactorPose2`` / ``BetweenFactorPose3`` become edges in factor order (edge k is
    the k-th between factor). ``PriorFactorPose2/3`` (and a 3D ``GPSFactor``): with ``priors="keep"``
    (default) prior edges (role ``prior``, in factor order with the others; a GPS factor a position
    prior); ``priors="anchor"`` instead anchors the vertex of the graph's only prior at the prior's
    mean (the prior itself is dropped); ``priors="refuse"`` refuses them.
    Any other factor type is refused, naming its index and type. Noise models: Gaussian, Diagonal,
    Isotropic and Unit give the information (mapped to loopsieve's tangent order, see the module doc);
    a robust model is refused unless ``robust="strip"`` (its Gaussian part is kept); a constrained one
    is refused. Every value must be a Pose2 (Pose3) and becomes a vertex whose id is
    ``key_to_id(key)`` (the key itself for plain keys up to 2^53; symbol keys as the module doc
    says). ``roles``: as :meth:`PoseGraph.from_arrays` (default: odometry between vertices
    consecutive in ascending id order, e.g. ``x4 → x5``)."""
    gtsam = _gtsam()
    if priors not in PRIORS:
        raise _core.ParameterError(f"priors={priors!r}; choose one of {', '.join(PRIORS)}")
    if robust not in ROBUST:
        raise _core.ParameterError(f"robust={robust!r}; choose one of {', '.join(ROBUST)}")
    dims = {"Pose2": 2, "Pose3": 3}
    dim: Optional[int] = None
    frm, to, z, info, found = [], [], [], [], []
    for k in range(graph.size()):
        f = graph.at(k)
        if f is None:
            continue
        name = type(f).__name__
        if name == "GPSFactor" and priors == "keep" and dim in (None, 3):
            dim = 3
            (key,) = f.keys()
            where = f"factor {k} ({name} {key_name(key)})"
            if not values.exists(key):
                raise _core.GraphError(f"{where}: {key_name(key)} has no value; insert its initial pose")
            frm.append(key_to_id(key))
            to.append(key_to_id(key))
            z.append([*np.asarray(f.measurementIn(), dtype=float).tolist(), 0.0, 0.0, 0.0, 1.0])
            w = np.zeros((6, 6))
            w[:3, :3] = _information(gtsam, f.noiseModel(), where, robust)
            info.append(gtsam_information(w, 3))  # converted back to ours with the others below
            continue
        kind, _, pose_type = name.partition("Factor")
        if kind not in ("Between", "Prior") or pose_type not in dims:
            keys = ", ".join(key_name(x) for x in f.keys())
            raise _core.GraphError(
                f"factor {k} is a {name} (keys {keys}); from_gtsam converts BetweenFactorPose2/Pose3 "
                "(and one PriorFactorPose2/Pose3 with priors='anchor'): remove it first"
            )
        if dim is None:
            dim = dims[pose_type]
        elif dims[pose_type] != dim:
            raise _core.GraphError(
                f"factor {k} is a {name} in a graph of Pose{dim} factors; a graph is 2D or 3D, not both"
            )
        if kind == "Prior" and priors != "keep":
            found.append((k, name, key_to_id(f.keys()[0]), _row(f.prior(), dim)))
            continue
        ends = list(f.keys())
        shown = " → ".join(key_name(x) for x in ends)
        where = f"factor {k} ({name} {shown})"
        for key in ends:
            if not values.exists(key):
                raise _core.GraphError(
                    f"{where}: {key_name(key)} has no value; insert its initial pose into the Values"
                )
        frm.append(key_to_id(ends[0]))
        to.append(key_to_id(ends[-1]))  # a prior's one key: an edge from the vertex to itself
        z.append(_row(f.prior() if kind == "Prior" else f.measured(), dim))
        info.append(_information(gtsam, f.noiseModel(), where, robust))
    keys = list(values.keys())
    if dim is None:
        if not keys:
            raise _core.GraphError("the GTSAM graph has no factors and no pose values: nothing to convert")
        dim = 2 if _is_pose(values, keys[0], 2) else 3
    at = values.atPose2 if dim == 2 else values.atPose3
    ids, poses = [], []
    for key in keys:
        try:
            p = at(key)
        except RuntimeError:
            raise _core.GraphError(
                f"values: {key_name(key)} is not a Pose{dim}; from_gtsam converts pose graphs only "
                "(remove other variables first)"
            ) from None
        ids.append(key_to_id(key))
        poses.append(_row(p, dim))
    ids_a = np.asarray(ids, dtype=np.int64)
    poses_a = np.asarray(poses, dtype=np.float64).reshape(-1, 3 if dim == 2 else 7)
    order = np.argsort(ids_a, kind="stable")
    ids_a, poses_a = ids_a[order], poses_a[order]
    poses_a, fixed = _handle_priors(priors, found, ids_a, poses_a)
    width, d = (3, 3) if dim == 2 else (7, 6)
    info_a = _our_information(np.asarray(info, dtype=np.float64).reshape(-1, d, d), dim)
    return PoseGraph.from_arrays(
        poses_a,
        np.asarray(frm, dtype=np.int64),
        np.asarray(to, dtype=np.int64),
        np.asarray(z, dtype=np.float64).reshape(-1, width),
        info_a,
        ids=ids_a,
        fixed=fixed,
        roles=roles,
    )


def _is_pose(values, key, dim: int) -> bool:
    try:
        (values.atPose2 if dim == 2 else values.atPose3)(key)
    except RuntimeError:
        return False
    return True


def to_gtsam(pose_graph: PoseGraph, *, anchor: bool = True, anchor_sigma: float = 1e-6):
    """``(NonlinearFactorGraph, Values)`` for a :class:`PoseGraph`, factor k for edge k: a
    ``BetweenFactorPose2/3`` per edge between two vertices, a ``PriorFactorPose2/3`` per pose prior,
    a ``GPSFactor`` per 3D position prior (a custom factor with the same error, position − measured,
    per 2D one: GTSAM has no GPS factor for Pose2), each with a Gaussian noise model of the edge's
    information in GTSAM's tangent order; the values are the poses, keyed by id (negative ids as the
    module doc says).

    ``anchor``: also add, after the edges, a ``PriorFactorPose2/3`` at the current pose of each vertex
    loopsieve holds — the graph's ``fixed`` vertices, else the lowest id unless the graph has priors
    (they fix the gauge, as in loopsieve's solver) — with isotropic sigma ``anchor_sigma``: GTSAM then
    has loopsieve's gauge and the same optimum. Edge roles are not kept (GTSAM has none)."""
    gtsam = _gtsam()
    dim = pose_graph.dim
    between = gtsam.BetweenFactorPose2 if dim == 2 else gtsam.BetweenFactorPose3
    prior = gtsam.PriorFactorPose2 if dim == 2 else gtsam.PriorFactorPose3
    fg = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    ids = pose_graph.ids
    poses = pose_graph.poses
    for i, row in zip(ids.tolist(), poses):
        values.insert(id_to_key(i), _gtsam_pose(gtsam, row))
    info = gtsam_information(pose_graph.information, dim)
    is_prior = pose_graph.is_prior
    position = pose_graph.origin_codes == ORIGINS.index("position_prior")
    ends = zip(pose_graph.edge_from.tolist(), pose_graph.edge_to.tolist())
    for k, ((f, t), z, w) in enumerate(zip(ends, pose_graph.measurements, info)):
        if is_prior[k] and position[k]:
            ours = pose_graph.information[k]
            noise = gtsam.noiseModel.Gaussian.Information(ours[:dim, :dim])
            if dim == 3:
                fg.add(gtsam.GPSFactor(id_to_key(f), gtsam.Point3(*z[:3]), noise))
            else:
                fg.add(_position_prior2(gtsam, id_to_key(f), z, noise))
        elif is_prior[k]:
            fg.add(prior(id_to_key(f), _gtsam_pose(gtsam, z), gtsam.noiseModel.Gaussian.Information(w)))
        else:
            noise = gtsam.noiseModel.Gaussian.Information(w)
            fg.add(between(id_to_key(f), id_to_key(t), _gtsam_pose(gtsam, z), noise))
    if anchor and len(ids):
        held = pose_graph.fixed if len(pose_graph.fixed) else (ids[:0] if is_prior.any() else ids[:1])
        rows = np.searchsorted(ids, held)
        sigma = gtsam.noiseModel.Isotropic.Sigma(3 if dim == 2 else 6, float(anchor_sigma))
        for i, k in zip(held.tolist(), rows.tolist()):
            fg.add(prior(id_to_key(i), _gtsam_pose(gtsam, poses[k]), sigma))
    return fg, values


def _position_prior2(gtsam, key: int, z, noise):
    """A 2D position prior as a GTSAM ``CustomFactor``: error (x − zx, y − zy) in the world frame, the
    error of loopsieve's position prior (g2o's ``EDGE_PRIOR_SE2_XY``); Jacobian ∂(x, y)/∂(δx, δy, δθ)
    of Pose2's retraction, the rotation matrix in its first two columns. GTSAM has no GPS factor for
    Pose2, and a PriorFactorPose2 would rotate the translation error by V(θ)⁻¹ of the free rotation."""
    zx, zy = float(z[0]), float(z[1])

    def error(this, v, jacobians):
        x = v.atPose2(this.keys()[0])
        if jacobians is not None:
            c, s = np.cos(x.theta()), np.sin(x.theta())
            jacobians[0] = np.array([[c, -s, 0.0], [s, c, 0.0]])
        return np.array([x.x() - zx, x.y() - zy])

    return gtsam.CustomFactor(noise, [int(key)], error)


# ---------------------------------------------------------------------------------------------- open3d
def _skew(t: np.ndarray) -> np.ndarray:
    s = np.zeros((len(t), 3, 3))
    s[:, 0, 1], s[:, 0, 2], s[:, 1, 2] = -t[:, 2], t[:, 1], -t[:, 0]
    s[:, 1, 0], s[:, 2, 0], s[:, 2, 1] = t[:, 2], -t[:, 1], t[:, 0]
    return s


def _open3d_map(t_mats: np.ndarray) -> np.ndarray:
    """Per Open3D transformation T = (R, t): M with e_open3d ≈ −M · e_ours for the edge s → t, Z = T⁻¹
    (the module doc). Derivation: our error rotation is T · E_o⁻¹ · T⁻¹ for Open3D's E_o, so
    ξ = −Ad_T ξ_o on (ρ, φ); e_ours = diag(I, ½I) ξ, e_open3d = (φ_o, ρ_o)."""
    r = t_mats[:, :3, :3]
    rt = np.swapaxes(r, 1, 2)
    m = np.zeros((len(t_mats), 6, 6))
    m[:, 0:3, 3:6] = 2.0 * rt
    m[:, 3:6, 0:3] = rt
    m[:, 3:6, 3:6] = -2.0 * rt @ _skew(t_mats[:, :3, 3])
    return m


def from_open3d(pose_graph, *, rotation_tolerance: float = 1e-6) -> PoseGraph:
    """A 3D :class:`PoseGraph` from an ``open3d.pipelines.registration.PoseGraph`` (or any object with
    ``nodes`` having a 4×4 ``pose`` and ``edges`` having ``source_node_id``, ``target_node_id``, 4×4
    ``transformation``, 6×6 ``information`` and ``uncertain``). Conventions, directions and roles: the
    module doc. Vertex k is node k (ids 0…N−1); rotations are checked as in
    :meth:`PoseGraph.from_matrices`."""
    nodes, edges = list(pose_graph.nodes), list(pose_graph.edges)
    pose_m = np.asarray([np.asarray(n.pose, dtype=np.float64) for n in nodes]).reshape(-1, 4, 4)
    src = np.asarray([e.source_node_id for e in edges], dtype=np.int64)
    dst = np.asarray([e.target_node_id for e in edges], dtype=np.int64)
    t_m = np.asarray([np.asarray(e.transformation, dtype=np.float64) for e in edges]).reshape(-1, 4, 4)
    info_o = np.asarray([np.asarray(e.information, dtype=np.float64) for e in edges]).reshape(-1, 6, 6)
    uncertain = np.asarray([bool(e.uncertain) for e in edges], dtype=bool)
    poses = from_matrices(pose_m, "nodes[].pose", rotation_tolerance)
    t_rows = from_matrices(t_m, "edges[].transformation", rotation_tolerance)
    n = len(nodes)
    bad = np.flatnonzero((src < 0) | (src >= n) | (dst < 0) | (dst >= n))
    if len(bad):
        k = int(bad[0])
        raise _core.GraphError(
            f"edges[{k}] joins nodes {int(src[k])} → {int(dst[k])}, but the graph has nodes 0…{n - 1}"
        )
    m = _open3d_map(to_matrices(t_rows))
    info = np.swapaxes(m, 1, 2) @ info_o @ m
    info = 0.5 * (info + np.swapaxes(info, 1, 2))
    roles = np.where(uncertain, 1, np.where(dst == src + 1, 0, 2)).astype(np.uint8)
    z = invert_rows(t_rows) if len(t_rows) else np.zeros((0, 7))
    return PoseGraph.from_arrays(poses, src, dst, z, info, roles=roles)


def to_open3d(pose_graph: PoseGraph, *, registration=None):
    """An ``open3d.pipelines.registration.PoseGraph`` of a 3D :class:`PoseGraph` (the inverse of
    :func:`from_open3d`): node k is vertex ``ids[k]``; edge ``i → j`` with measurement Z becomes
    ``PoseGraphEdge(i, j, Z⁻¹, Ω_open3d, uncertain=<loop closure>)``. ``registration``: the module
    providing ``PoseGraph``, ``PoseGraphNode`` and ``PoseGraphEdge`` (default
    ``open3d.pipelines.registration``)."""
    if pose_graph.dim != 3:
        raise _core.GraphError("Open3D pose graphs are 3D; this graph is 2D")
    if registration is None:
        try:
            from open3d.pipelines import registration
        except ImportError:
            raise ImportError("to_open3d needs Open3D: pip install open3d") from None
    fi, ti = pose_graph.edge_index
    z = pose_graph.measurements
    t_rows = invert_rows(z) if len(z) else z
    t_m = to_matrices(t_rows)
    m = _open3d_map(t_m)
    m_inv = np.linalg.inv(m)
    info = np.swapaxes(m_inv, 1, 2) @ pose_graph.information @ m_inv
    info = 0.5 * (info + np.swapaxes(info, 1, 2))
    uncertain = pose_graph.role_codes == ROLES.index("loop_closure")
    out = registration.PoseGraph()
    for p in pose_graph.matrices():
        out.nodes.append(registration.PoseGraphNode(p))
    for k in range(len(z)):
        out.edges.append(
            registration.PoseGraphEdge(int(fi[k]), int(ti[k]), t_m[k], info[k], uncertain=bool(uncertain[k]))
        )
    return out
