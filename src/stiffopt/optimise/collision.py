"""Collision checking with Pinocchio's GeometryModel and coal.

:class:`Obstacle` describes a fixed obstacle in the robot base frame: a box, sphere, cylinder,
plane (a half-space) or triangle mesh (loaded with trimesh, checked as a coal BVH).
:class:`CollisionChecker` puts the robot's collision geometry (``robot.collision_model``), an
optional tool cylinder and the obstacles into one ``pinocchio.GeometryModel`` and returns the
clearance (minimum signed distance over the checked pairs, m; <= 0 means contact) of joint
configurations.

Checked pairs:

* **self-collision** between robot geometries whose links are at least three joints apart along
  the chain; pairs on the same link, on adjacent links and on links two apart are excluded
  (their primitive hulls overlap at the joints by construction). With an SRDF
  (``robot.disabled_collision_pairs``) links two apart are checked too, except the pairs the SRDF
  disables, as MoveIt does; adjacent links are never checked. The tool counts as one link after
  the last link (so it is checked against links up to ``n - 2``, ``n - 1`` with an SRDF).
  Geometry fixed to the base (joint 0: the base link, a torso, a mobile base, locked arms) counts
  as position 0 and is checked against the moving links.
* **obstacles** against every moving geometry and the tool; geometries fixed to the base (joint
  0, e.g. ``iiwa_link_0``, which stands on the floor) are never checked against obstacles because
  their relative pose never changes. ``Obstacle.ignore`` lists more links (or ``"tool"``) to skip.

The tool is a body: by default (``tool_radius``, see :class:`~stiffopt.optimise.SearchOptions`)
a cylinder from the tip (flange) origin to the TCP point, minus ``tip_allowance`` at the TCP end
(the part of the drill bit that enters the workpiece); or a triangle mesh given in the tip frame
(``tool_mesh``). It is checked against obstacles and the robot's own links.

Links whose collision meshes could not be loaded (``robot.unchecked_links``) are not checked;
:attr:`CollisionChecker.unchecked_links` lists them, and ``strict=True`` refuses such a robot.

Obstacles are given in the robot's base frame; when the base link is not the description's root
(an arm on a torso), they are placed at ``robot.T_world_base @ T_base_obstacle``.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ConfigError, FileFormatError, InputError, ShapeError, UnknownNameError, suggest
from ..geometry import check_pose, frame_from_z_axis, pose
from ..meshfile import load_mesh

if TYPE_CHECKING:
    from ..robot import Robot

__all__ = ["Obstacle", "CollisionChecker"]

Array = NDArray[np.float64]
Kind = Literal["box", "sphere", "cylinder", "plane", "mesh"]


@dataclass(frozen=True)
class Obstacle:
    """A fixed obstacle in the robot base frame.

    Attributes:
        kind: ``"box"`` (``size`` = full extents x, y, z, m), ``"sphere"`` (``radius``),
            ``"cylinder"`` (``radius``, ``length`` along its z axis, centred), ``"plane"`` (the
            half-space below the plane: solid where z < 0 in the obstacle frame, i.e. below the
            plane through the pose origin with normal along pose z), ``"mesh"`` (``vertices``,
            ``faces``).
        T_base_obstacle: (4, 4) pose of the obstacle frame (centre of box/sphere/cylinder).
        name: label used in messages.
        ignore: robot link names (or ``"tool"``) not checked against this obstacle.
    """

    kind: Kind
    T_base_obstacle: Array = field(default_factory=lambda: np.eye(4))
    size: tuple[float, float, float] | None = None
    radius: float | None = None
    length: float | None = None
    vertices: Array | None = field(default=None, repr=False)
    faces: NDArray[np.int64] | None = field(default=None, repr=False)
    name: str = ""
    ignore: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        nm = self.name or self.kind
        object.__setattr__(self, "name", nm)
        object.__setattr__(self, "T_base_obstacle", check_pose(self.T_base_obstacle, f"obstacle {nm!r} pose"))
        object.__setattr__(self, "ignore", tuple(self.ignore))
        k = self.kind
        if k == "box":
            if self.size is None or len(self.size) != 3 or not all(np.isfinite(self.size)) or min(self.size) <= 0:
                raise InputError(f"obstacle {nm!r}: box size must be 3 positive extents (m), got {self.size!r}")
        elif k in ("sphere", "cylinder"):
            if self.radius is None or not np.isfinite(self.radius) or self.radius <= 0:
                raise InputError(f"obstacle {nm!r}: {k} radius must be > 0 m, got {self.radius!r}")
            if k == "cylinder" and (self.length is None or not np.isfinite(self.length) or self.length <= 0):
                raise InputError(f"obstacle {nm!r}: cylinder length must be > 0 m, got {self.length!r}")
        elif k == "mesh":
            v = np.asarray(self.vertices, dtype=float) if self.vertices is not None else np.empty((0, 3))
            f = np.asarray(self.faces, dtype=np.int64) if self.faces is not None else np.empty((0, 3), np.int64)
            if v.ndim != 2 or v.shape[1] != 3 or v.shape[0] < 3 or f.ndim != 2 or f.shape[1] != 3 or f.shape[0] < 1:
                raise InputError(f"obstacle {nm!r}: mesh needs (V, 3) vertices and (F, 3) triangle faces")
            if f.min() < 0 or f.max() >= v.shape[0]:
                raise InputError(f"obstacle {nm!r}: mesh face indices out of range")
            object.__setattr__(self, "vertices", v)
            object.__setattr__(self, "faces", f)
        elif k != "plane":
            raise InputError(f"obstacle kind {k!r} is not known; valid: box, sphere, cylinder, plane, mesh")

    # ------------------------------------------------------------------ constructors
    @classmethod
    def box(cls, size: ArrayLike, T_base_obstacle: ArrayLike | None = None, **kw) -> "Obstacle":
        """Box with full extents ``size`` (3,) m, centred at the pose."""
        return cls("box", T_base_obstacle, size=tuple(float(s) for s in np.ravel(size)), **kw)

    @classmethod
    def sphere(cls, radius: float, center: ArrayLike = (0, 0, 0), **kw) -> "Obstacle":
        return cls("sphere", pose(np.eye(3), np.asarray(center, float)), radius=float(radius), **kw)

    @classmethod
    def cylinder(cls, radius: float, length: float, T_base_obstacle: ArrayLike | None = None, **kw) -> "Obstacle":
        """Cylinder along the pose z axis, centred at the pose origin."""
        return cls("cylinder", T_base_obstacle, radius=float(radius), length=float(length), **kw)

    @classmethod
    def plane(cls, normal: ArrayLike = (0, 0, 1), point: ArrayLike = (0, 0, 0), **kw) -> "Obstacle":
        """Half-space below the plane through ``point`` with outward ``normal`` (base frame)."""
        return cls("plane", pose(frame_from_z_axis(normal), np.asarray(point, float)), **kw)

    @classmethod
    def mesh(cls, source, T_base_obstacle: ArrayLike | None = None, scale: float = 1.0, **kw) -> "Obstacle":
        """Triangle mesh from a file (STL/OBJ/PLY..., via trimesh) or a ``trimesh.Trimesh``."""
        if isinstance(source, (str, Path)):
            p = Path(source)
            m = load_mesh(p, "mesh file")
            kw.setdefault("name", p.stem)
        else:
            m = source
        if not hasattr(m, "vertices") or len(getattr(m, "faces", [])) == 0:
            raise FileFormatError(f"mesh {kw.get('name', '')!r} has no triangles")
        return cls("mesh", T_base_obstacle, vertices=np.asarray(m.vertices, float) * scale,
                   faces=np.asarray(m.faces, np.int64), **kw)

    def geometry(self):
        """The coal collision geometry (in the obstacle frame)."""
        import coal

        if self.kind == "box":
            return coal.Box(*self.size)
        if self.kind == "sphere":
            return coal.Sphere(self.radius)
        if self.kind == "cylinder":
            return coal.Cylinder(self.radius, self.length)
        if self.kind == "plane":
            return coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0)
        bvh = coal.BVHModelOBBRSS()
        bvh.beginModel(int(self.faces.shape[0]), int(self.vertices.shape[0]))
        bvh.addVertices(np.ascontiguousarray(self.vertices))
        bvh.addTriangles(np.ascontiguousarray(self.faces))
        bvh.endModel()
        return bvh


def _sphere(go, cen: list, rad: list, half: list) -> None:
    """Append the bounding sphere (centre in the geometry frame, radius m; inf: unbounded, e.g. a
    plane) of geometry object ``go`` to cen/rad, and its half-space (n . x <= d) to half."""
    if type(go.geometry).__name__ == "Halfspace":  # n . x <= d in the geometry frame
        half.append((len(cen), np.array(go.geometry.n, float), float(go.geometry.d)))
    try:
        go.geometry.computeLocalAABB()
        c, r = np.array(go.geometry.aabb_center, float), float(go.geometry.aabb_radius)
    except (AttributeError, RuntimeError):
        c, r = np.zeros(3), np.inf
    ok = np.all(np.isfinite(c)) and np.isfinite(r)
    cen.append(c if ok else np.zeros(3))
    rad.append(r if ok else np.inf)


@dataclass
class _RobotPart:
    """The robot's and the tool's part of a checker: geometry model, link names and chain
    positions per geometry, self-collision pairs, bounding spheres (see CollisionChecker)."""

    gm: object
    link_of: list
    chain_pos: list
    n_robot: int
    tool_id: int | None
    self_pairs: list
    cen: list
    rad: list
    half: list
    keep: tuple = ()  # objects its key refers to by identity (kept alive)


_PARTS: "weakref.WeakKeyDictionary" = weakref.WeakKeyDictionary()


def _robot_part(robot, self_collision, tool_radius, tip_allowance, tool_mesh, excl, srdf) -> _RobotPart:
    """The robot part of a checker, built once per robot, tool and pair settings (a study builds
    a checker per target with the same robot and tool: only its obstacles differ)."""
    key = (bool(self_collision), tool_radius, tip_allowance,
           tool_mesh if isinstance(tool_mesh, (str, Path, type(None))) else id(tool_mesh),
           frozenset(excl), srdf)
    try:
        per = _PARTS.setdefault(robot, {})
    except TypeError:  # not weak-referenceable: built every time
        per = {}
    hit = per.get(key)
    if hit is not None:
        return hit
    import pinocchio as pin

    model = robot.model
    gm = pin.GeometryModel()
    link_of: list[str] = []  # link (parent frame) name per geometry
    chain_pos: list[int] = []  # position along the chain: 0 = base, j = after joint j
    for go in robot.collision_model.geometryObjects:
        g = pin.GeometryObject(go)
        gm.addGeometryObject(g)
        link_of.append(model.frames[go.parentFrame].name if go.parentFrame < len(model.frames) else go.name)
        chain_pos.append(int(go.parentJoint))
    n_robot = len(link_of)
    tool_id = None
    fid_tip = model.getFrameId(robot.tip, pin.FrameType.BODY)
    if tool_mesh is not None:
        tm = Obstacle.mesh(tool_mesh, name="tool") if isinstance(tool_mesh, (str, Path)) else tool_mesh
        if tm.kind != "mesh":
            raise InputError(f"tool_mesh must be a mesh, got a {tm.kind}")
        fr = model.frames[fid_tip]
        M = fr.placement.homogeneous @ tm.T_base_obstacle
        g = pin.GeometryObject("tool", int(fr.parentJoint), int(fid_tip),
                               pin.SE3(M[:3, :3].copy(), M[:3, 3].copy()), tm.geometry())
        tool_id = gm.addGeometryObject(g)
        link_of.append("tool")
        chain_pos.append(int(fr.parentJoint) + 1)
    elif tool_radius is not None:
        if not np.isfinite(tool_radius) or tool_radius <= 0:
            raise InputError(f"tool_radius = {tool_radius!r} m; must be > 0")
        import coal

        p = robot.T_tip_tcp[:3, 3]
        L = float(np.linalg.norm(p)) - tip_allowance
        if L > 1e-6:
            fid = fid_tip
            fr = model.frames[fid]
            R = frame_from_z_axis(p)
            T_tip_cyl = pose(R, p / np.linalg.norm(p) * (L / 2))
            M = fr.placement.homogeneous @ T_tip_cyl
            g = pin.GeometryObject("tool", int(fr.parentJoint), int(fid),
                                   pin.SE3(M[:3, :3].copy(), M[:3, 3].copy()),
                                   coal.Cylinder(float(tool_radius), L))
            tool_id = gm.addGeometryObject(g)
            link_of.append("tool")
            chain_pos.append(int(fr.parentJoint) + 1)
    pairs = []
    n_all = len(link_of)
    apart = 2 if srdf else 3  # joints between two checked links (adjacent links: never)
    if self_collision:
        for i in range(n_all):
            for j in range(i + 1, n_all):
                if abs(chain_pos[i] - chain_pos[j]) >= apart and link_of[i] != link_of[j] \
                        and frozenset((link_of[i], link_of[j])) not in excl:
                    pairs.append((i, j))
    cen, rad, half = [], [], []
    for go in gm.geometryObjects:
        _sphere(go, cen, rad, half)
    part = _RobotPart(gm, link_of, chain_pos, n_robot, tool_id, pairs, cen, rad, half, (tool_mesh,))
    if len(per) >= 16:
        per.clear()
    per[key] = part
    return part


def _always_colliding(robot, gm, pairs, obs_ids: set, chain_pos, names, data, samples: int = 16) -> list:
    """Pairs (first-link geometry, obstacle) in contact in every one of ``samples`` configurations
    (seeded, within the joint limits; the first link moves with joint 1 only): ``[(a, b,
    largest distance found m)]``. Only pairs in contact at the first configuration are swept, so a
    checker of a clear cell pays one distance per first-link geometry and obstacle."""
    import pinocchio as pin

    cand = [k for k, (a, b) in enumerate(pairs) if b in obs_ids and a < len(chain_pos) and chain_pos[a] == 1]
    if not cand:
        return []
    lo = np.where(np.isfinite(robot.lower), robot.lower, -np.pi)
    hi = np.where(np.isfinite(robot.upper), robot.upper, np.pi)
    rng = np.random.default_rng(0)
    Q = np.vstack([(lo + hi) / 2, rng.uniform(lo, hi, (samples - 1, len(lo)))])
    gd = gm.createData()
    index = {(int(cp.first), int(cp.second)): i for i, cp in enumerate(gm.collisionPairs)}
    worst = {k: -np.inf for k in cand}
    for q in Q:
        pin.updateGeometryPlacements(robot.model, data, gm, gd, robot.q_to_pinocchio(q))
        for k in list(worst):
            d = float(pin.computeDistance(gm, gd, index[pairs[k]]).min_distance)
            if d > 0:
                del worst[k]
            else:
                worst[k] = max(worst[k], d)
        if not worst:
            return []
    return [(pairs[k][0], pairs[k][1], worst[k]) for k in worst]


class CollisionChecker:
    """Clearance of robot configurations against itself, a tool and obstacles.

    Args:
        robot: the robot (``robot.collision_model`` supplies the link geometry).
        obstacles: fixed obstacles in the base frame.
        self_collision: check link pairs at least three joints apart.
        tool_radius: radius of the tool cylinder (tip origin to TCP), m; None for no tool geometry.
        tip_allowance: length at the TCP end left out of the tool cylinder, m.
        exclude: extra ``(name_a, name_b)`` pairs of link / obstacle names (or ``"tool"``) to skip.
        tool_mesh: a tool body instead of the cylinder: an :class:`Obstacle` of kind ``"mesh"``
            (or a mesh file) whose vertices are in the tip frame, m.
        strict: refuse (``ConfigError``) a robot with links whose collision meshes are missing.
    """

    def __init__(self, robot: "Robot", obstacles=(), *, self_collision: bool = True,
                 tool_radius: float | None = None, tip_allowance: float = 0.02,
                 exclude: tuple[tuple[str, str], ...] = (), tool_mesh=None, strict: bool = False):
        import pinocchio as pin

        self.unchecked_links: tuple[str, ...] = tuple(getattr(robot, "unchecked_links", ()))
        if strict and self.unchecked_links:
            raise ConfigError(
                f"strict collision checking: {robot.name} has links without collision geometry "
                f"(meshes not found): {', '.join(self.unchecked_links)}; give the package folders "
                "(--package-dir, robot.package_dirs) or set strict_collision: false")

        self.robot = robot
        self.obstacles = tuple(obstacles)
        model = robot.model
        srdf = frozenset(getattr(robot, "disabled_collision_pairs", frozenset()))
        excl = {frozenset(p) for p in exclude} | set(srdf)
        tpl = _robot_part(robot, self_collision, tool_radius, tip_allowance, tool_mesh, excl, srdf)
        gm = tpl.gm.copy()  # the robot's and the tool's geometry, built once per robot and tool
        link_of, chain_pos = list(tpl.link_of), list(tpl.chain_pos)
        n_robot = tpl.n_robot
        self.tool_id = tpl.tool_id
        known = set(link_of)
        obs_ids = []
        for ob in self.obstacles:
            for nm in ob.ignore:
                if nm not in known:
                    raise UnknownNameError(suggest(f"link in obstacle {ob.name!r} ignore", nm, sorted(known)))
            T = np.asarray(getattr(robot, "T_world_base", np.eye(4))) @ ob.T_base_obstacle
            g = pin.GeometryObject(f"obstacle:{ob.name}", 0, 0,
                                   pin.SE3(T[:3, :3].copy(), T[:3, 3].copy()), ob.geometry())
            obs_ids.append(gm.addGeometryObject(g))
        names = link_of + [ob.name for ob in self.obstacles]
        pairs = list(tpl.self_pairs)
        n_all = len(link_of)
        for k, ob in enumerate(self.obstacles):
            oid = obs_ids[k]
            for i in range(n_all):
                if chain_pos[i] == 0 or link_of[i] in ob.ignore:
                    continue
                if frozenset((names[i], ob.name)) in excl:
                    continue
                pairs.append((i, oid))
        for a, b in pairs:
            gm.addCollisionPair(pin.CollisionPair(a, b))
        self.data = model.createData()
        # an obstacle the robot stands in (a table or floor touching the first link, e.g. the
        # shoulder capsule of Menagerie's UR10e reaching 27 mm below its base plane) would make
        # every configuration collide: such pairs are left out, as MoveIt's setup assistant
        # disables pairs "always in collision", and listed in ignored_pairs
        self.ignored_pairs = _always_colliding(robot, gm, pairs, set(obs_ids), chain_pos, names, self.data)
        if self.ignored_pairs:
            drop = {(a, b) for a, b, _ in self.ignored_pairs}
            for a, b in drop:
                gm.removeCollisionPair(pin.CollisionPair(a, b))
            pairs = [pr for pr in pairs if pr not in drop]
            self.ignored_pairs = [(names[a], names[b], d) for a, b, d in self.ignored_pairs]
        self.pairs = [(names[a], names[b]) for a, b in pairs]
        self.geom_model = gm
        self.geom_data = gm.createData()
        self._n_robot = n_robot
        self.calls = 0
        # bounding sphere (centre in the geometry frame, radius m; inf: unbounded, e.g. a plane)
        # of every geometry, for the pruned minimum in clearance()
        cen, rad, half = list(tpl.cen), list(tpl.rad), list(tpl.half)
        gos = gm.geometryObjects
        for i in range(len(tpl.cen), len(gos)):  # the obstacles (the robot's part comes with the template)
            _sphere(gos[i], cen, rad, half)
        self._sphere_c = np.array(cen).reshape(-1, 3)
        self._sphere_r = np.array(rad)
        self._pair_ids = np.array(pairs, int).reshape(-1, 2)
        self._halfspaces = half
        # pruning pays only when exact distances are costly (meshes); primitives: all pairs at once
        self._prune = any(type(go.geometry).__name__.startswith(("BVH", "Convex")) for go in gos)

    @property
    def n_pairs(self) -> int:
        return len(self.pairs)

    def distances(self, q: ArrayLike) -> Array:
        """Signed distance of every checked pair (m; < 0 penetrating) for q (n,) -> (n_pairs,)."""
        import pinocchio as pin

        q = np.asarray(q, dtype=float)
        if q.shape != (self.robot.n,):
            raise ShapeError(f"q must have shape ({self.robot.n},), got {q.shape}")
        if not self.pairs:
            return np.empty(0)
        self.calls += 1
        pin.computeDistances(self.robot.model, self.data, self.geom_model, self.geom_data,
                             self.robot.q_to_pinocchio(q))
        return np.array([r.min_distance for r in self.geom_data.distanceResults])

    def clearance(self, q: ArrayLike) -> Array:
        """Minimum signed distance over the checked pairs, m, for q (B, n) -> (B,) (inf: no pairs);
        equal to ``min(distances(q[b]))``: for meshes pruned by bounding spheres
        (:meth:`_min_distance`), for primitives the minimum that ``pinocchio.computeDistances``
        returns the index of (every pair computed, no per-pair Python loop)."""
        q = np.atleast_2d(np.asarray(q, dtype=float))
        out = np.full(q.shape[0], np.inf)
        if not self.pairs:
            return out
        for b in range(q.shape[0]):
            out[b] = self._min_distance(q[b]) if self._prune else self._min_all(q[b])
        return out

    def collides(self, q: Array, clearance: float = 0.0) -> bool:
        """``clearance(q[None])[0] < clearance`` for one configuration q (n,), from coal's collision
        test with ``clearance`` as its security margin (stops at the first pair in contact;
        several times cheaper than the distances). The two agree except within the solvers'
        tolerance (~1e-9 m) of the threshold."""
        import pinocchio as pin

        if not self.pairs:
            return False
        if self._prune:  # meshes: the pruned distance is the cheaper test
            return self._min_distance(np.asarray(q, dtype=float)) < clearance
        if getattr(self, "_margin", None) != clearance:
            for req in self.geom_data.collisionRequests:
                req.security_margin = float(clearance)
            self._margin = clearance
        self.calls += 1
        return bool(pin.computeCollisions(self.robot.model, self.data, self.geom_model, self.geom_data,
                                          self.robot.q_to_pinocchio(np.asarray(q, dtype=float)), True))

    def _min_all(self, q: Array) -> float:
        """min(distances(q)) from the index of the closest pair that computeDistances returns."""
        if q.shape != (self.robot.n,):
            raise ShapeError(f"q must have shape ({self.robot.n},), got {q.shape}")
        import pinocchio as pin

        self.calls += 1
        i = pin.computeDistances(self.robot.model, self.data, self.geom_model, self.geom_data,
                                       self.robot.q_to_pinocchio(q))
        res = self.geom_data.distanceResults
        if i >= len(res):  # no finite distance below inf (or NaN everywhere): as np.min would say
            return float(np.min([r.min_distance for r in res]))
        return float(res[i].min_distance)

    def _min_distance(self, q: Array) -> float:
        """min(distances(q)) with the pairs whose bounding spheres are farther apart than the
        smallest distance found so far skipped (their distance cannot be smaller: it is at least
        the sphere-centre distance minus both radii); pairs in the order of that bound."""
        import pinocchio as pin

        q = np.asarray(q, dtype=float)
        if q.shape != (self.robot.n,):
            raise ShapeError(f"q must have shape ({self.robot.n},), got {q.shape}")
        self.calls += 1
        gm, gd = self.geom_model, self.geom_data
        pin.updateGeometryPlacements(self.robot.model, self.data, gm, gd, self.robot.q_to_pinocchio(q))
        C = np.array([gd.oMg[i].act(self._sphere_c[i]) for i in range(len(self._sphere_r))])
        a, b = self._pair_ids[:, 0], self._pair_ids[:, 1]
        with np.errstate(invalid="ignore"):
            lb = np.linalg.norm(C[a] - C[b], axis=1) - self._sphere_r[a] - self._sphere_r[b]
        for i, nl, dl in self._halfspaces:  # a half-space: the other sphere's height above it
            M = gd.oMg[i]
            nw = M.rotation @ nl
            dw = dl + float(nw @ M.translation)
            for col, other in ((0, 1), (1, 0)):
                r = np.flatnonzero(self._pair_ids[:, col] == i)
                o = self._pair_ids[r, other]
                lb[r] = C[o] @ nw - dw - self._sphere_r[o]
        lb = np.where(np.isnan(lb), -np.inf, lb)
        best = np.inf
        for k in np.argsort(lb, kind="stable"):
            if lb[k] >= best:
                break
            best = min(best, float(pin.computeDistance(gm, gd, int(k)).min_distance))
        return best

    def closest_pair(self, q: ArrayLike) -> tuple[tuple[str, str], float]:
        """The closest checked pair and its distance (m) at q (n,)."""
        d = self.distances(q)
        if d.size == 0:
            return ("", ""), float("inf")
        i = int(np.argmin(d))
        return self.pairs[i], float(d[i])

    def in_collision(self, q: ArrayLike, clearance: float = 0.0) -> NDArray[np.bool_]:
        """True where the clearance is below ``clearance`` (m); q (B, n) -> (B,)."""
        return self.clearance(q) < clearance
