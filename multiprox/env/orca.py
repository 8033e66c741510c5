"""Batched ORCA: a numba port of RVO2 (snape/RVO2, the C++ code wrapped by ``pyrvo``).

One call computes, for every (world, agent) pair, the velocity RVO2's ``doStep`` would give that
agent from the current state (all agents read the same previous state; positions are not
advanced here: the caller does ``pos += new_vel * dt``).

What is ported, function by function (names kept so the two read side by side):

* ``RVOSimulator::addObstacle``    -> :func:`prepare_obstacles` (vertex ring, direction, convexity)
* ``KdTree::buildObstacleTreeRecursive`` -> ``_build_obstacle_tree`` (including the edge SPLITS it
  performs, which add convex vertices; see docs/orca.md for why they matter)
* ``KdTree::queryObstacleTreeRecursive`` + ``Agent::insertObstacleNeighbor``
  -> ``computeObstacleNeighbors`` (same traversal order, so equal distances tie the same way)
* ``KdTree::queryAgentTreeRecursive`` + ``Agent::insertAgentNeighbor``
  -> ``computeAgentNeighbors`` (brute force over agents; the kd-tree pruning is exact, and the
  sorted insertion with a shrinking range is reproduced)
* ``Agent::computeNewVelocity``, ``linearProgram1/2/3`` -> same names.

Differences from RVO2: float64 instead of float32; a few degenerate cases where RVO2 divides by
zero (two agents at the same point with equal velocities, an agent velocity exactly on an obstacle
cut-off centre) skip that one constraint instead of producing NaN.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from numba import prange

from multiprox.jit import kernel, run, serial_and_parallel

__all__ = ["OrcaParams", "PreparedObstacles", "compute_velocities", "orca_step", "prepare_obstacles"]

RVO_EPSILON = 1e-5

# Agents per parallel chunk: each chunk allocates its scratch buffers once.
_CHUNK = 16
# Below this many (world, agent) pairs (or with one numba thread) the serial kernel runs: the work
# (~0.3-1 us per agent) is smaller than a parallel launch, and on a loaded machine a parallel
# region can stall for a scheduler time slice waiting for a descheduled worker (measured: one
# world of 16 agents, one numba thread, loaded: 185 us through the parallel kernel, 24 us serial).
_PARALLEL_MIN_AGENTS = 256


# --------------------------------------------------------------------------------------------
# Parameters and obstacles (Python side)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class OrcaParams:
    """Per-agent ORCA parameters shared by all agents (RVO2's agent defaults)."""

    neighbor_dist: float = 10.0
    max_neighbors: int = 10
    time_horizon: float = 5.0
    time_horizon_obst: float = 5.0

    def __post_init__(self) -> None:
        if isinstance(self.max_neighbors, bool) or not isinstance(self.max_neighbors, (int, np.integer)):
            raise ValueError(f"max_neighbors must be an int >= 0, got {self.max_neighbors!r}")  # noqa: TRY004
        if self.max_neighbors < 0:
            raise ValueError(f"max_neighbors must be >= 0, got {self.max_neighbors}")
        if not (np.isfinite(self.neighbor_dist) and self.neighbor_dist >= 0.0):
            raise ValueError(f"neighbor_dist must be finite and >= 0, got {self.neighbor_dist}")
        for name in ("time_horizon", "time_horizon_obst"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {v}")


@dataclass(frozen=True, eq=False)
class PreparedObstacles:
    """RVO2's obstacle vertex ring after ``processObstacles`` (kd-tree built, edges split).

    Vertex ``k`` is the start of the directed edge ``point[k] -> point[next[k]]``.
    The first ``n_input_vertices`` vertices are the input polygons' vertices in order; the rest
    are the split points the kd-tree construction inserted.
    """

    point: np.ndarray  # (V, 2) float64
    direction: np.ndarray  # (V, 2) float64, unit direction of edge k
    is_convex: np.ndarray  # (V,) bool
    next: np.ndarray  # (V,) int64
    prev: np.ndarray  # (V,) int64
    tree_obstacle: np.ndarray  # (M,) int64 vertex of each tree node
    tree_left: np.ndarray  # (M,) int64, -1 = none
    tree_right: np.ndarray  # (M,) int64, -1 = none
    tree_root: int  # -1: no obstacles
    n_input_vertices: int
    polygons: tuple

    @property
    def num_vertices(self) -> int:
        return int(self.point.shape[0])


def _det(ax, ay, bx, by):
    return ax * by - ay * bx


def _left_of(p1, p2, p3):
    # RVO2 leftOf(v1, v2, v3) = det(v1 - v3, v2 - v1)
    return _det(p1[0] - p3[0], p1[1] - p3[1], p2[0] - p1[0], p2[1] - p1[1])


def _normalize(v):
    n = float(np.sqrt(v[0] * v[0] + v[1] * v[1]))
    return [v[0] / n, v[1] / n]


def prepare_obstacles(polygons) -> PreparedObstacles:
    """Preprocess static polygon obstacles once, exactly as RVO2's ``addObstacle`` +
    ``processObstacles`` do.

    polygons: sequence of (K, 2) vertex arrays, K >= 2, in RVO2's order (counter-clockwise for a
    solid obstacle; K == 2 is a two-sided segment). RVO2's obstacle kd-tree is reproduced,
    including the edge splits it performs (they change results: docs/orca.md).
    """
    if isinstance(polygons, PreparedObstacles):
        return polygons
    if polygons is None:
        polygons = []
    if isinstance(polygons, np.ndarray) and polygons.ndim == 2:
        raise ValueError("obstacles must be a list of (K, 2) polygons, got a single 2-D array")
    polys = []
    for k, poly in enumerate(polygons):
        a = np.asarray(poly, dtype=np.float64)
        if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] < 2:
            raise ValueError(f"obstacles[{k}] must have shape (K, 2) with K >= 2, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"obstacles[{k}] contains non-finite vertices")
        edges = np.roll(a, -1, axis=0) - a
        if np.any(np.hypot(edges[:, 0], edges[:, 1]) == 0.0):
            raise ValueError(f"obstacles[{k}] has repeated consecutive vertices (zero-length edge)")
        polys.append(a.copy())

    point: list = []
    direction: list = []
    convex: list = []
    nxt: list = []
    prv: list = []
    # RVOSimulator::addObstacle
    for a in polys:
        K = a.shape[0]
        first = len(point)
        for i in range(K):
            ip = K - 1 if i == 0 else i - 1
            inx = 0 if i == K - 1 else i + 1
            point.append([float(a[i, 0]), float(a[i, 1])])
            direction.append(_normalize([a[inx, 0] - a[i, 0], a[inx, 1] - a[i, 1]]))
            if K == 2:
                convex.append(True)
            else:
                convex.append(_left_of(a[ip], a[i], a[inx]) >= 0.0)
            nxt.append(first + inx)
            prv.append(first + ip)
    n_input = len(point)

    t_obst: list = []
    t_left: list = []
    t_right: list = []
    if n_input == 0:
        root = -1
    else:
        root = _build_obstacle_tree(
            list(range(n_input)), point, direction, convex, nxt, prv, t_obst, t_left, t_right
        )

    V = len(point)
    return PreparedObstacles(
        point=np.ascontiguousarray(np.array(point, dtype=np.float64).reshape(V, 2)),
        direction=np.ascontiguousarray(np.array(direction, dtype=np.float64).reshape(V, 2)),
        is_convex=np.array(convex, dtype=np.bool_).reshape(V),
        next=np.array(nxt, dtype=np.int64).reshape(V),
        prev=np.array(prv, dtype=np.int64).reshape(V),
        tree_obstacle=np.array(t_obst, dtype=np.int64).reshape(-1),
        tree_left=np.array(t_left, dtype=np.int64).reshape(-1),
        tree_right=np.array(t_right, dtype=np.int64).reshape(-1),
        tree_root=int(root),
        n_input_vertices=n_input,
        polygons=tuple(polys),
    )


def _build_obstacle_tree(obstacles, point, direction, convex, nxt, prv, t_obst, t_left, t_right):
    """KdTree::buildObstacleTreeRecursive, mutating the vertex ring when it splits an edge."""
    if not obstacles:
        return -1
    n = len(obstacles)
    node = len(t_obst)
    t_obst.append(-1)
    t_left.append(-1)
    t_right.append(-1)

    optimal_split = 0
    min_left = n
    min_right = n
    for i in range(n):
        left_size = 0
        right_size = 0
        i1 = obstacles[i]
        i2 = nxt[i1]
        for j in range(n):
            if i == j:
                continue
            j1 = obstacles[j]
            j2 = nxt[j1]
            j1_left = _left_of(point[i1], point[i2], point[j1])
            j2_left = _left_of(point[i1], point[i2], point[j2])
            if j1_left >= -RVO_EPSILON and j2_left >= -RVO_EPSILON:
                left_size += 1
            elif j1_left <= RVO_EPSILON and j2_left <= RVO_EPSILON:
                right_size += 1
            else:
                left_size += 1
                right_size += 1
            if (max(left_size, right_size), min(left_size, right_size)) >= (
                max(min_left, min_right),
                min(min_left, min_right),
            ):
                break
        if (max(left_size, right_size), min(left_size, right_size)) < (
            max(min_left, min_right),
            min(min_left, min_right),
        ):
            min_left = left_size
            min_right = right_size
            optimal_split = i

    left_obst = []
    right_obst = []
    i = optimal_split
    i1 = obstacles[i]
    i2 = nxt[i1]
    for j in range(n):
        if i == j:
            continue
        j1 = obstacles[j]
        j2 = nxt[j1]
        j1_left = _left_of(point[i1], point[i2], point[j1])
        j2_left = _left_of(point[i1], point[i2], point[j2])
        if j1_left >= -RVO_EPSILON and j2_left >= -RVO_EPSILON:
            left_obst.append(j1)
        elif j1_left <= RVO_EPSILON and j2_left <= RVO_EPSILON:
            right_obst.append(j1)
        else:
            # Split obstacle j at the line of obstacle i.
            ex = point[i2][0] - point[i1][0]
            ey = point[i2][1] - point[i1][1]
            t = _det(ex, ey, point[j1][0] - point[i1][0], point[j1][1] - point[i1][1]) / _det(
                ex, ey, point[j1][0] - point[j2][0], point[j1][1] - point[j2][1]
            )
            split = [
                point[j1][0] + t * (point[j2][0] - point[j1][0]),
                point[j1][1] + t * (point[j2][1] - point[j1][1]),
            ]
            new = len(point)
            point.append(split)
            direction.append(list(direction[j1]))
            convex.append(True)
            nxt.append(j2)
            prv.append(j1)
            nxt[j1] = new
            prv[j2] = new
            if j1_left > 0.0:
                left_obst.append(j1)
                right_obst.append(new)
            else:
                right_obst.append(j1)
                left_obst.append(new)

    t_obst[node] = i1
    left = _build_obstacle_tree(left_obst, point, direction, convex, nxt, prv, t_obst, t_left, t_right)
    t_left[node] = left
    right = _build_obstacle_tree(right_obst, point, direction, convex, nxt, prv, t_obst, t_left, t_right)
    t_right[node] = right
    return node


_EMPTY_OBSTACLES = None


def _empty_obstacles() -> PreparedObstacles:
    global _EMPTY_OBSTACLES
    if _EMPTY_OBSTACLES is None:
        _EMPTY_OBSTACLES = prepare_obstacles([])
    return _EMPTY_OBSTACLES


# --------------------------------------------------------------------------------------------
# Kernel (numba).  Lines are rows [point.x, point.y, direction.x, direction.y].
# --------------------------------------------------------------------------------------------


@kernel(inline="always")
def _det2(ax, ay, bx, by):
    return ax * by - ay * bx


@kernel()
def linearProgram1(lines, lineNo, radius, optX, optY, directionOpt, result):
    px = lines[lineNo, 0]
    py = lines[lineNo, 1]
    dx = lines[lineNo, 2]
    dy = lines[lineNo, 3]
    dotProduct = px * dx + py * dy
    discriminant = dotProduct * dotProduct + radius * radius - (px * px + py * py)
    if discriminant < 0.0:
        # Max speed circle fully invalidates line lineNo.
        return False
    sqrtDiscriminant = np.sqrt(discriminant)
    tLeft = -dotProduct - sqrtDiscriminant
    tRight = -dotProduct + sqrtDiscriminant
    for i in range(lineNo):
        denominator = _det2(dx, dy, lines[i, 2], lines[i, 3])
        numerator = _det2(lines[i, 2], lines[i, 3], px - lines[i, 0], py - lines[i, 1])
        if abs(denominator) <= RVO_EPSILON:
            # Lines lineNo and i are (almost) parallel.
            if numerator < 0.0:
                return False
            continue
        t = numerator / denominator
        if denominator >= 0.0:
            # Line i bounds line lineNo on the right.
            tRight = min(tRight, t)
        else:
            # Line i bounds line lineNo on the left.
            tLeft = max(tLeft, t)
        if tLeft > tRight:
            return False
    if directionOpt:
        if optX * dx + optY * dy > 0.0:
            # Take right extreme.
            result[0] = px + tRight * dx
            result[1] = py + tRight * dy
        else:
            # Take left extreme.
            result[0] = px + tLeft * dx
            result[1] = py + tLeft * dy
    else:
        # Optimize closest point.
        t = dx * (optX - px) + dy * (optY - py)
        if t < tLeft:
            t = tLeft
        elif t > tRight:
            t = tRight
        result[0] = px + t * dx
        result[1] = py + t * dy
    return True


@kernel()
def linearProgram2(lines, nLines, radius, optX, optY, directionOpt, result):
    if directionOpt:
        # Optimize direction (optVelocity is a unit vector here).
        result[0] = optX * radius
        result[1] = optY * radius
    elif optX * optX + optY * optY > radius * radius:
        # Optimize closest point and outside circle.
        n = np.sqrt(optX * optX + optY * optY)
        result[0] = optX / n * radius
        result[1] = optY / n * radius
    else:
        # Optimize closest point and inside circle.
        result[0] = optX
        result[1] = optY
    for i in range(nLines):
        if _det2(lines[i, 2], lines[i, 3], lines[i, 0] - result[0], lines[i, 1] - result[1]) > 0.0:
            # Result does not satisfy constraint i. Compute new optimal result.
            tx = result[0]
            ty = result[1]
            if not linearProgram1(lines, i, radius, optX, optY, directionOpt, result):
                result[0] = tx
                result[1] = ty
                return i
    return nLines


@kernel()
def linearProgram3(lines, nLines, numObstLines, beginLine, radius, result, projLines):
    distance = 0.0
    for i in range(beginLine, nLines):
        ipx = lines[i, 0]
        ipy = lines[i, 1]
        idx = lines[i, 2]
        idy = lines[i, 3]
        if _det2(idx, idy, ipx - result[0], ipy - result[1]) > distance:
            # Result does not satisfy constraint of line i.
            for k in range(numObstLines):
                for c in range(4):
                    projLines[k, c] = lines[k, c]
            nProj = numObstLines
            for j in range(numObstLines, i):
                determinant = _det2(idx, idy, lines[j, 2], lines[j, 3])
                if abs(determinant) <= RVO_EPSILON:
                    # Line i and line j are parallel.
                    if idx * lines[j, 2] + idy * lines[j, 3] > 0.0:
                        # Same direction.
                        continue
                    # Opposite direction.
                    lpx = 0.5 * (ipx + lines[j, 0])
                    lpy = 0.5 * (ipy + lines[j, 1])
                else:
                    f = _det2(lines[j, 2], lines[j, 3], ipx - lines[j, 0], ipy - lines[j, 1]) / (determinant)
                    lpx = ipx + f * idx
                    lpy = ipy + f * idy
                ddx = lines[j, 2] - idx
                ddy = lines[j, 3] - idy
                n = np.sqrt(ddx * ddx + ddy * ddy)
                projLines[nProj, 0] = lpx
                projLines[nProj, 1] = lpy
                projLines[nProj, 2] = ddx / n
                projLines[nProj, 3] = ddy / n
                nProj += 1
            tx = result[0]
            ty = result[1]
            if linearProgram2(projLines, nProj, radius, -idy, idx, True, result) < nProj:
                # Should in principle not happen (floating point error): keep the result.
                result[0] = tx
                result[1] = ty
            distance = _det2(idx, idy, ipx - result[0], ipy - result[1])


@kernel()
def computeAgentNeighbors(b, i, pos, neighbor_mask, neighbor_dist, max_neighbors, nbDist, nbIdx):
    """KdTree::computeAgentNeighbors + Agent::insertAgentNeighbor (kd pruning is exact)."""
    if max_neighbors <= 0:
        return 0
    N = pos.shape[1]
    px = pos[b, i, 0]
    py = pos[b, i, 1]
    rangeSq = neighbor_dist * neighbor_dist
    count = 0
    for j in range(N):
        if j == i or not neighbor_mask[b, j]:
            continue
        ddx = px - pos[b, j, 0]
        ddy = py - pos[b, j, 1]
        distSq = ddx * ddx + ddy * ddy
        if distSq < rangeSq:
            if count < max_neighbors:
                count += 1
            k = count - 1
            while k != 0 and distSq < nbDist[k - 1]:
                nbDist[k] = nbDist[k - 1]
                nbIdx[k] = nbIdx[k - 1]
                k -= 1
            nbDist[k] = distSq
            nbIdx[k] = j
            if count == max_neighbors:
                rangeSq = nbDist[count - 1]
    return count


@kernel()
def insertObstacleNeighbor(px, py, o1, rangeSq, o_point, o_next, obDist, obIdx, count):
    o2 = o_next[o1]
    ax = o_point[o1, 0]
    ay = o_point[o1, 1]
    ex = o_point[o2, 0] - ax
    ey = o_point[o2, 1] - ay
    r = ((px - ax) * ex + (py - ay) * ey) / (ex * ex + ey * ey)
    if r < 0.0:
        qx = px - ax
        qy = py - ay
    elif r > 1.0:
        qx = px - o_point[o2, 0]
        qy = py - o_point[o2, 1]
    else:
        qx = px - (ax + r * ex)
        qy = py - (ay + r * ey)
    distSq = qx * qx + qy * qy
    if distSq < rangeSq:
        k = count
        count += 1
        while k != 0 and distSq < obDist[k - 1]:
            obDist[k] = obDist[k - 1]
            obIdx[k] = obIdx[k - 1]
            k -= 1
        obDist[k] = distSq
        obIdx[k] = o1
    return count


@kernel()
def computeObstacleNeighbors(
    px, py, rangeSq, o_point, o_next, t_obst, t_left, t_right, t_root, obDist, obIdx, stack
):
    """KdTree::queryObstacleTreeRecursive (same in-order traversal, explicit stack)."""
    count = 0
    if t_root == -1:
        return 0
    # stack entries: node * 2 + phase; phase 0 = enter node, 1 = after near subtree.
    top = 0
    stack[top] = t_root * 2
    top += 1
    while top > 0:
        top -= 1
        entry = stack[top]
        node = entry // 2
        phase = entry - 2 * node
        o1 = t_obst[node]
        o2 = o_next[o1]
        ex = o_point[o2, 0] - o_point[o1, 0]
        ey = o_point[o2, 1] - o_point[o1, 1]
        agentLeftOfLine = _det2(o_point[o1, 0] - px, o_point[o1, 1] - py, ex, ey)
        near = t_left[node] if agentLeftOfLine >= 0.0 else t_right[node]
        far = t_right[node] if agentLeftOfLine >= 0.0 else t_left[node]
        if phase == 0:
            stack[top] = node * 2 + 1
            top += 1
            if near >= 0:
                stack[top] = near * 2
                top += 1
        else:
            distSqLine = agentLeftOfLine * agentLeftOfLine / (ex * ex + ey * ey)
            if distSqLine < rangeSq:
                if agentLeftOfLine < 0.0:
                    # Agent on the right side of the edge: it can see it.
                    count = insertObstacleNeighbor(px, py, o1, rangeSq, o_point, o_next, obDist, obIdx, count)
                if far >= 0:
                    stack[top] = far * 2
                    top += 1
    return count


@kernel()
def computeNewVelocity(
    b,
    i,
    pos,
    vel,
    pref,
    radius,
    max_speed,
    neighbor_mask,
    neighbor_dist,
    max_neighbors,
    time_horizon,
    time_horizon_obst,
    dt,
    o_point,
    o_dir,
    o_convex,
    o_next,
    o_prev,
    t_obst,
    t_left,
    t_right,
    t_root,
    lines,
    projLines,
    nbDist,
    nbIdx,
    obDist,
    obIdx,
    stack,
    result,
):
    px = pos[b, i, 0]
    py = pos[b, i, 1]
    vx = vel[b, i, 0]
    vy = vel[b, i, 1]
    r = radius[b, i]
    maxSpeed = max_speed[b, i]

    # Agent::computeNeighbors
    rng = time_horizon_obst * maxSpeed + r
    nObst = computeObstacleNeighbors(
        px, py, rng * rng, o_point, o_next, t_obst, t_left, t_right, t_root, obDist, obIdx, stack
    )
    nNb = computeAgentNeighbors(b, i, pos, neighbor_mask, neighbor_dist, max_neighbors, nbDist, nbIdx)

    nLines = 0
    invTimeHorizonObst = 1.0 / time_horizon_obst
    radiusSq = r * r

    # Obstacle ORCA lines.
    for n in range(nObst):
        obstacle1 = obIdx[n]
        obstacle2 = o_next[obstacle1]
        rp1x = o_point[obstacle1, 0] - px
        rp1y = o_point[obstacle1, 1] - py
        rp2x = o_point[obstacle2, 0] - px
        rp2y = o_point[obstacle2, 1] - py

        # Already taken care of by previously constructed obstacle ORCA lines?
        alreadyCovered = False
        for j in range(nLines):
            d1 = (
                _det2(
                    invTimeHorizonObst * rp1x - lines[j, 0],
                    invTimeHorizonObst * rp1y - lines[j, 1],
                    lines[j, 2],
                    lines[j, 3],
                )
                - invTimeHorizonObst * r
            )
            d2 = (
                _det2(
                    invTimeHorizonObst * rp2x - lines[j, 0],
                    invTimeHorizonObst * rp2y - lines[j, 1],
                    lines[j, 2],
                    lines[j, 3],
                )
                - invTimeHorizonObst * r
            )
            if d1 >= -RVO_EPSILON and d2 >= -RVO_EPSILON:
                alreadyCovered = True
                break
        if alreadyCovered:
            continue

        # Not yet covered. Check for collisions.
        distSq1 = rp1x * rp1x + rp1y * rp1y
        distSq2 = rp2x * rp2x + rp2y * rp2y
        ovx = o_point[obstacle2, 0] - o_point[obstacle1, 0]
        ovy = o_point[obstacle2, 1] - o_point[obstacle1, 1]
        s = (-rp1x * ovx - rp1y * ovy) / (ovx * ovx + ovy * ovy)
        qx = -rp1x - s * ovx
        qy = -rp1y - s * ovy
        distSqLine = qx * qx + qy * qy

        if s < 0.0 and distSq1 <= radiusSq:
            # Collision with left vertex. Ignore if non-convex.
            if o_convex[obstacle1] and distSq1 > 0.0:
                nr = np.sqrt(distSq1)
                lines[nLines, 0] = 0.0
                lines[nLines, 1] = 0.0
                lines[nLines, 2] = -rp1y / nr
                lines[nLines, 3] = rp1x / nr
                nLines += 1
            continue

        if s > 1.0 and distSq2 <= radiusSq:
            # Collision with right vertex. Ignore if non-convex or if it will be taken care of
            # by the neighbouring obstacle.
            if (
                o_convex[obstacle2]
                and distSq2 > 0.0
                and _det2(rp2x, rp2y, o_dir[obstacle2, 0], o_dir[obstacle2, 1]) >= 0.0
            ):
                nr = np.sqrt(distSq2)
                lines[nLines, 0] = 0.0
                lines[nLines, 1] = 0.0
                lines[nLines, 2] = -rp2y / nr
                lines[nLines, 3] = rp2x / nr
                nLines += 1
            continue

        if s >= 0.0 and s <= 1.0 and distSqLine <= radiusSq:
            # Collision with obstacle segment.
            lines[nLines, 0] = 0.0
            lines[nLines, 1] = 0.0
            lines[nLines, 2] = -o_dir[obstacle1, 0]
            lines[nLines, 3] = -o_dir[obstacle1, 1]
            nLines += 1
            continue

        # No collision. Compute legs.
        if s < 0.0 and distSqLine <= radiusSq:
            # Obstacle viewed obliquely so that the left vertex defines the velocity obstacle.
            if not o_convex[obstacle1]:
                continue
            obstacle2 = obstacle1
            leg1 = np.sqrt(distSq1 - radiusSq)
            llx = (rp1x * leg1 - rp1y * r) / distSq1
            lly = (rp1x * r + rp1y * leg1) / distSq1
            rlx = (rp1x * leg1 + rp1y * r) / distSq1
            rly = (-rp1x * r + rp1y * leg1) / distSq1
        elif s > 1.0 and distSqLine <= radiusSq:
            # Obstacle viewed obliquely so that the right vertex defines the velocity obstacle.
            if not o_convex[obstacle2]:
                continue
            obstacle1 = obstacle2
            leg2 = np.sqrt(distSq2 - radiusSq)
            llx = (rp2x * leg2 - rp2y * r) / distSq2
            lly = (rp2x * r + rp2y * leg2) / distSq2
            rlx = (rp2x * leg2 + rp2y * r) / distSq2
            rly = (-rp2x * r + rp2y * leg2) / distSq2
        else:
            # Usual situation.
            if o_convex[obstacle1]:
                leg1 = np.sqrt(distSq1 - radiusSq)
                llx = (rp1x * leg1 - rp1y * r) / distSq1
                lly = (rp1x * r + rp1y * leg1) / distSq1
            else:
                # Left vertex non-convex; left leg extends cut-off line.
                llx = -o_dir[obstacle1, 0]
                lly = -o_dir[obstacle1, 1]
            if o_convex[obstacle2]:
                leg2 = np.sqrt(distSq2 - radiusSq)
                rlx = (rp2x * leg2 + rp2y * r) / distSq2
                rly = (-rp2x * r + rp2y * leg2) / distSq2
            else:
                # Right vertex non-convex; right leg extends cut-off line.
                rlx = o_dir[obstacle1, 0]
                rly = o_dir[obstacle1, 1]

        # Legs can never point into a neighbouring edge when the vertex is convex: take the
        # cut-off line of the neighbouring edge instead ("foreign" leg: no constraint if the
        # velocity projects onto it).
        leftNeighbor = o_prev[obstacle1]
        isLeftLegForeign = False
        isRightLegForeign = False
        if o_convex[obstacle1] and _det2(llx, lly, -o_dir[leftNeighbor, 0], -o_dir[leftNeighbor, 1]) >= 0.0:
            # Left leg points into obstacle.
            llx = -o_dir[leftNeighbor, 0]
            lly = -o_dir[leftNeighbor, 1]
            isLeftLegForeign = True
        if o_convex[obstacle2] and _det2(rlx, rly, o_dir[obstacle2, 0], o_dir[obstacle2, 1]) <= 0.0:
            # Right leg points into obstacle.
            rlx = o_dir[obstacle2, 0]
            rly = o_dir[obstacle2, 1]
            isRightLegForeign = True

        # Cut-off centres.
        lcx = invTimeHorizonObst * (o_point[obstacle1, 0] - px)
        lcy = invTimeHorizonObst * (o_point[obstacle1, 1] - py)
        rcx = invTimeHorizonObst * (o_point[obstacle2, 0] - px)
        rcy = invTimeHorizonObst * (o_point[obstacle2, 1] - py)
        cvx = rcx - lcx
        cvy = rcy - lcy
        same = obstacle1 == obstacle2

        # Project current velocity on velocity obstacle.
        if same:
            t = 0.5
        else:
            t = ((vx - lcx) * cvx + (vy - lcy) * cvy) / (cvx * cvx + cvy * cvy)
        tLeft = (vx - lcx) * llx + (vy - lcy) * lly
        tRight = (vx - rcx) * rlx + (vy - rcy) * rly

        if (t < 0.0 and tLeft < 0.0) or (same and tLeft < 0.0 and tRight < 0.0):
            # Project on left cut-off circle.
            wx = vx - lcx
            wy = vy - lcy
            wl = np.sqrt(wx * wx + wy * wy)
            if wl > 0.0:
                ux = wx / wl
                uy = wy / wl
                lines[nLines, 2] = uy
                lines[nLines, 3] = -ux
                lines[nLines, 0] = lcx + r * invTimeHorizonObst * ux
                lines[nLines, 1] = lcy + r * invTimeHorizonObst * uy
                nLines += 1
            continue

        if t > 1.0 and tRight < 0.0:
            # Project on right cut-off circle.
            wx = vx - rcx
            wy = vy - rcy
            wl = np.sqrt(wx * wx + wy * wy)
            if wl > 0.0:
                ux = wx / wl
                uy = wy / wl
                lines[nLines, 2] = uy
                lines[nLines, 3] = -ux
                lines[nLines, 0] = rcx + r * invTimeHorizonObst * ux
                lines[nLines, 1] = rcy + r * invTimeHorizonObst * uy
                nLines += 1
            continue

        # Project on left leg, right leg, or cut-off line, whichever is closest to velocity.
        if t < 0.0 or t > 1.0 or same:
            distSqCutoff = np.inf
        else:
            qx = vx - (lcx + t * cvx)
            qy = vy - (lcy + t * cvy)
            distSqCutoff = qx * qx + qy * qy
        if tLeft < 0.0:
            distSqLeft = np.inf
        else:
            qx = vx - (lcx + tLeft * llx)
            qy = vy - (lcy + tLeft * lly)
            distSqLeft = qx * qx + qy * qy
        if tRight < 0.0:
            distSqRight = np.inf
        else:
            qx = vx - (rcx + tRight * rlx)
            qy = vy - (rcy + tRight * rly)
            distSqRight = qx * qx + qy * qy

        if distSqCutoff <= distSqLeft and distSqCutoff <= distSqRight:
            # Project on cut-off line.
            ldx = -o_dir[obstacle1, 0]
            ldy = -o_dir[obstacle1, 1]
            lines[nLines, 2] = ldx
            lines[nLines, 3] = ldy
            lines[nLines, 0] = lcx + r * invTimeHorizonObst * (-ldy)
            lines[nLines, 1] = lcy + r * invTimeHorizonObst * ldx
            nLines += 1
            continue

        if distSqLeft <= distSqRight:
            # Project on left leg.
            if isLeftLegForeign:
                continue
            lines[nLines, 2] = llx
            lines[nLines, 3] = lly
            lines[nLines, 0] = lcx + r * invTimeHorizonObst * (-lly)
            lines[nLines, 1] = lcy + r * invTimeHorizonObst * llx
            nLines += 1
            continue

        # Project on right leg.
        if isRightLegForeign:
            continue
        ldx = -rlx
        ldy = -rly
        lines[nLines, 2] = ldx
        lines[nLines, 3] = ldy
        lines[nLines, 0] = rcx + r * invTimeHorizonObst * (-ldy)
        lines[nLines, 1] = rcy + r * invTimeHorizonObst * ldx
        nLines += 1

    numObstLines = nLines
    invTimeHorizon = 1.0 / time_horizon

    # Agent ORCA lines.
    for n in range(nNb):
        j = nbIdx[n]
        rpx = pos[b, j, 0] - px
        rpy = pos[b, j, 1] - py
        rvx = vx - vel[b, j, 0]
        rvy = vy - vel[b, j, 1]
        distSq = rpx * rpx + rpy * rpy
        combinedRadius = r + radius[b, j]
        combinedRadiusSq = combinedRadius * combinedRadius

        if distSq > combinedRadiusSq:
            # No collision. w: vector from cut-off centre to relative velocity.
            wx = rvx - invTimeHorizon * rpx
            wy = rvy - invTimeHorizon * rpy
            wLengthSq = wx * wx + wy * wy
            dotProduct = wx * rpx + wy * rpy
            if dotProduct < 0.0 and dotProduct * dotProduct > combinedRadiusSq * wLengthSq:
                # Project on cut-off circle.
                wLength = np.sqrt(wLengthSq)
                uwx = wx / wLength
                uwy = wy / wLength
                ldx = uwy
                ldy = -uwx
                f = combinedRadius * invTimeHorizon - wLength
                ux = f * uwx
                uy = f * uwy
            else:
                # Project on legs.
                leg = np.sqrt(distSq - combinedRadiusSq)
                if _det2(rpx, rpy, wx, wy) > 0.0:
                    # Left leg.
                    ldx = (rpx * leg - rpy * combinedRadius) / distSq
                    ldy = (rpx * combinedRadius + rpy * leg) / distSq
                else:
                    # Right leg.
                    ldx = -(rpx * leg + rpy * combinedRadius) / distSq
                    ldy = -(-rpx * combinedRadius + rpy * leg) / distSq
                d = rvx * ldx + rvy * ldy
                ux = d * ldx - rvx
                uy = d * ldy - rvy
        else:
            # Collision. Project on cut-off circle of time timeStep.
            invTimeStep = 1.0 / dt
            wx = rvx - invTimeStep * rpx
            wy = rvy - invTimeStep * rpy
            wLength = np.sqrt(wx * wx + wy * wy)
            if wLength == 0.0:
                # Degenerate (same point, same velocity): RVO2 would produce NaN; skip.
                continue
            uwx = wx / wLength
            uwy = wy / wLength
            ldx = uwy
            ldy = -uwx
            f = combinedRadius * invTimeStep - wLength
            ux = f * uwx
            uy = f * uwy

        lines[nLines, 0] = vx + 0.5 * ux
        lines[nLines, 1] = vy + 0.5 * uy
        lines[nLines, 2] = ldx
        lines[nLines, 3] = ldy
        nLines += 1

    lineFail = linearProgram2(lines, nLines, maxSpeed, pref[b, i, 0], pref[b, i, 1], False, result)
    if lineFail < nLines:
        linearProgram3(lines, nLines, numObstLines, lineFail, maxSpeed, result, projLines)
    return nLines


@kernel()
def _orca_chunk(
    c,
    pos,
    vel,
    pref,
    radius,
    max_speed,
    compute_mask,
    neighbor_mask,
    neighbor_dist,
    max_neighbors,
    time_horizon,
    time_horizon_obst,
    dt,
    o_point,
    o_dir,
    o_convex,
    o_next,
    o_prev,
    t_obst,
    t_left,
    t_right,
    t_root,
    out,
):
    """The agents of chunk ``c`` (``_CHUNK`` of the B x N), with scratch buffers of its own."""
    B = pos.shape[0]
    N = pos.shape[1]
    total = B * N
    V = o_point.shape[0]
    maxNb = min(max_neighbors, max(N - 1, 0))
    L = V + maxNb + 1
    lines = np.empty((L, 4))
    projLines = np.empty((L, 4))
    nbDist = np.empty(maxNb + 1)
    nbIdx = np.empty(maxNb + 1, dtype=np.int64)
    obDist = np.empty(V + 1)
    obIdx = np.empty(V + 1, dtype=np.int64)
    stack = np.empty(2 * t_obst.shape[0] + 2, dtype=np.int64)
    result = np.empty(2)
    k1 = min(total, (c + 1) * _CHUNK)
    for k in range(c * _CHUNK, k1):
        b = k // N
        i = k - b * N
        if not compute_mask[b, i]:
            out[b, i, 0] = vel[b, i, 0]
            out[b, i, 1] = vel[b, i, 1]
            continue
        computeNewVelocity(
            b,
            i,
            pos,
            vel,
            pref,
            radius,
            max_speed,
            neighbor_mask,
            neighbor_dist,
            max_neighbors,
            time_horizon,
            time_horizon_obst,
            dt,
            o_point,
            o_dir,
            o_convex,
            o_next,
            o_prev,
            t_obst,
            t_left,
            t_right,
            t_root,
            lines,
            projLines,
            nbDist,
            nbIdx,
            obDist,
            obIdx,
            stack,
            result,
        )
        out[b, i, 0] = result[0]
        out[b, i, 1] = result[1]


def _orca_kernel(
    pos,
    vel,
    pref,
    radius,
    max_speed,
    compute_mask,
    neighbor_mask,
    neighbor_dist,
    max_neighbors,
    time_horizon,
    time_horizon_obst,
    dt,
    o_point,
    o_dir,
    o_convex,
    o_next,
    o_prev,
    t_obst,
    t_left,
    t_right,
    t_root,
    out,
):
    """One ORCA step of every computed agent of B worlds into ``out``, a chunk of agents per loop
    item: compiled serial as ``_orca_kernel`` and over the numba threads, a chunk per task, as
    ``_orca_kernel_parallel`` (:func:`~multiprox.jit.serial_and_parallel`)."""
    B = pos.shape[0]
    N = pos.shape[1]
    nChunks = (B * N + _CHUNK - 1) // _CHUNK
    for c in prange(nChunks):
        _orca_chunk(
            c,
            pos,
            vel,
            pref,
            radius,
            max_speed,
            compute_mask,
            neighbor_mask,
            neighbor_dist,
            max_neighbors,
            time_horizon,
            time_horizon_obst,
            dt,
            o_point,
            o_dir,
            o_convex,
            o_next,
            o_prev,
            t_obst,
            t_left,
            t_right,
            t_root,
            out,
        )


_orca_kernel, _orca_kernel_parallel = serial_and_parallel(_orca_kernel)


# --------------------------------------------------------------------------------------------
# Public entry point
# --------------------------------------------------------------------------------------------


@kernel()
def _first_bad(pos, vel, pref, radius, max_speed):
    """0..4: index of the first array with a non-finite value (radius/max_speed: or < 0)."""
    for k, a in enumerate((pos.ravel(), vel.ravel(), pref.ravel())):
        for x in a:
            if not np.isfinite(x):
                return k
    for k, a in enumerate((radius.ravel(), max_speed.ravel())):
        for x in a:
            if not (np.isfinite(x) and x >= 0.0):
                return 3 + k
    return -1


def _as_f64(name, x, shape_desc, ndim, last=None):
    try:
        a = np.ascontiguousarray(x, dtype=np.float64)
    except (TypeError, ValueError) as e:
        raise ValueError(f"{name} must be a float array of shape {shape_desc}: {e}") from None
    if a.ndim != ndim or (last is not None and a.shape[-1] != last):
        raise ValueError(f"{name} must have shape {shape_desc}, got {a.shape}")
    return a


def _as_mask(name, m, shape):
    if m is None:
        return np.ones(shape, dtype=np.bool_)
    a = np.asarray(m)
    if a.dtype != np.bool_:
        raise ValueError(f"{name} must be a boolean array, got dtype {a.dtype}")
    if a.shape != shape:
        raise ValueError(f"{name} must have shape {shape} (B, N), got {a.shape}")
    return np.ascontiguousarray(a)


def compute_velocities(
    pos,
    vel,
    pref_vel,
    radius,
    max_speed,
    params: OrcaParams | None = None,
    dt: float = 0.25,
    obstacles=None,
    compute_mask=None,
    neighbor_mask=None,
) -> np.ndarray:
    """New ORCA velocities for B independent worlds of N agents (RVO2 ``doStep`` semantics).

    pos, vel, pref_vel: (B, N, 2); radius, max_speed: (B, N).
    obstacles: None, a list of polygons, or :func:`prepare_obstacles` output (shared by all B).
    compute_mask (B, N) bool: agents whose velocity is computed; the others get ``vel`` back.
    neighbor_mask (B, N) bool: agents visible as neighbours to the others.
    Returns float64 (B, N, 2).
    """
    if params is None:
        params = OrcaParams()
    if not isinstance(params, OrcaParams):
        raise ValueError(f"params must be an OrcaParams, got {type(params).__name__}")  # noqa: TRY004
    pos = _as_f64("pos", pos, "(B, N, 2)", 3, 2)
    B, N = pos.shape[0], pos.shape[1]
    vel = _as_f64("vel", vel, "(B, N, 2)", 3, 2)
    pref_vel = _as_f64("pref_vel", pref_vel, "(B, N, 2)", 3, 2)
    for name, a in (("vel", vel), ("pref_vel", pref_vel)):
        if a.shape != pos.shape:
            raise ValueError(f"{name} must have shape {pos.shape} like pos, got {a.shape}")
    radius = _as_f64("radius", radius, "(B, N)", 2)
    max_speed = _as_f64("max_speed", max_speed, "(B, N)", 2)
    for name, a in (("radius", radius), ("max_speed", max_speed)):
        if a.shape != (B, N):
            raise ValueError(f"{name} must have shape {(B, N)} (B, N), got {a.shape}")
    bad = run(_first_bad, pos, vel, pref_vel, radius, max_speed)
    if bad >= 0:
        name = ("pos", "vel", "pref_vel", "radius", "max_speed")[bad]
        extra = "" if bad < 3 else " or negative"
        raise ValueError(f"{name} contains non-finite{extra} values")
    try:
        dt = float(dt)
    except (TypeError, ValueError):
        raise ValueError(f"dt must be a positive float, got {dt!r}") from None
    if not (np.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be finite and > 0, got {dt}")
    cmask = _as_mask("compute_mask", compute_mask, (B, N))
    nmask = _as_mask("neighbor_mask", neighbor_mask, (B, N))
    if obstacles is None:
        obs = _empty_obstacles()
    elif isinstance(obstacles, PreparedObstacles):
        obs = obstacles
    else:
        obs = prepare_obstacles(obstacles)

    return orca_step(pos, vel, pref_vel, radius, max_speed, cmask, nmask, params, dt, obs)


def orca_step(pos, vel, pref_vel, radius, max_speed, compute_mask, neighbor_mask, params: OrcaParams,
              dt: float, obs: PreparedObstacles | None) -> np.ndarray:  # fmt: skip
    """:func:`compute_velocities` without its checks, for callers whose arrays are already float64
    (B, N, 2) / (B, N) and finite, the masks bool (B, N), ``obs`` prepared (None: no obstacles):
    the world's step."""
    if obs is None:
        obs = _empty_obstacles()
    B, N = radius.shape
    out = np.empty((B, N, 2), dtype=np.float64)
    if B * N == 0:
        return out
    args = (
        pos,
        vel,
        pref_vel,
        radius,
        max_speed,
        compute_mask,
        neighbor_mask,
        float(params.neighbor_dist),
        int(params.max_neighbors),
        float(params.time_horizon),
        float(params.time_horizon_obst),
        dt,
        obs.point,
        obs.direction,
        obs.is_convex,
        obs.next,
        obs.prev,
        obs.tree_obstacle,
        obs.tree_left,
        obs.tree_right,
        int(obs.tree_root),
        out,
    )
    if B * N < _PARALLEL_MIN_AGENTS or numba.get_num_threads() == 1:
        run(_orca_kernel, *args)
    else:
        run(_orca_kernel_parallel, *args)
    return out
