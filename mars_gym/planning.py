"""Path finding: the paper's pose-list search (Algorithm A5) and an A* planner (design §8).

Both plan on G, never on the ground truth. Both return waypoints as float arrays (x, y) in the
order the robot drives them; empty arrays mean no path.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

from ._jit import njit
from .knowledge import FREE, OCCUPIED
from .raster import neighbour
from .selection import segment_clear

__all__ = ["pathfind_a5", "astar", "could_reach", "reachable_cells", "plannable_cells", "geodesic_distance",
           "passable_mask", "PathSearch"]


@njit
def _to_arrays(out_x, out_y):
    wx = np.empty(len(out_x), dtype=np.float64)
    wy = np.empty(len(out_y), dtype=np.float64)
    for i in range(len(out_x)):
        wx[i] = out_x[i]
        wy[i] = out_y[i]
    return wx, wy


@njit
def pathfind_a5(px, py, k, z, search_step, grid, d2, radius2):
    """Algorithm A5 over the pose list P[0..k].

    Candidates are the pose indices z + n s below the current index; scanned upwards from z, the
    first whose segment to the current pose is clear (no known obstacle within the robot's radius)
    is appended and becomes current. Ends at P[z], the pose that saw the target. Returns
    (wx, wy, ok); ``ok`` is False when some step finds no clear candidate (the paper's loop would
    never end there; the caller falls back to A*).
    """
    wx = np.empty(0, dtype=np.float64)
    wy = np.empty(0, dtype=np.float64)
    if z >= k:
        return wx, wy, True
    out_x = []
    out_y = []
    cur = k
    while cur > z:
        found = -1
        omega = z
        while omega < cur:
            if segment_clear(grid, d2, px[cur], py[cur], px[omega], py[omega], False, 0.0, radius2, radius2):
                found = omega
                break
            omega += search_step
        if found < 0:
            return wx, wy, False
        out_x.append(px[found])
        out_y.append(py[found])
        cur = found
    wx, wy = _to_arrays(out_x, out_y)
    return wx, wy, True


def passable_mask(grid, d2, x0, y0, radius):
    """A*'s passability rule (``_passable``) as a mask over the whole map, for distance fields:
    known free with clearance above radius + 1, or above radius within two cells of (x0, y0).
    The start cell itself is passable, as A* expands its start whatever its clearance: a robot
    that touches a wall (clearance exactly its radius) still has somewhere to go."""
    sx, sy = int(math.floor(x0)), int(math.floor(y0))
    mask = (grid == FREE) & (d2 > (radius + 1.0) ** 2)
    ys, xs = slice(max(0, sy - 2), sy + 3), slice(max(0, sx - 2), sx + 3)
    mask[ys, xs] |= (grid[ys, xs] == FREE) & (d2[ys, xs] > radius * radius)
    h, w = grid.shape
    if 0 <= sx < w and 0 <= sy < h:
        mask[sy, sx] = True
    return mask


@njit
def _passable(grid, d2, x, y, sx, sy, block_r2, start_r2):
    if grid[y, x] != FREE:
        return False
    if d2[y, x] > block_r2:
        return True
    # near the start the robot may stand closer to a wall than the planning margin
    return abs(x - sx) <= 2 and abs(y - sy) <= 2 and d2[y, x] > start_r2


@njit
def astar(grid, d2, x0, y0, tx, ty, goal_radius, block_r2, start_r2, soft_r2, soft_cost):
    """A* over known-free cells, 8-connected without corner cutting, string-pulled.

    A cell is passable when known free with squared clearance above ``block_r2`` (``start_r2``
    within two cells of the start); cells with clearance up to ``soft_r2`` cost ``1 + soft_cost``
    per step. The goal is any passable cell within ``goal_radius`` of (tx, ty): a marker borders
    unknown space, so the plan ends at the plannable cells nearest it. Returns (wx, wy, ok).
    """
    h, w = grid.shape
    sx = int(math.floor(x0))
    sy = int(math.floor(y0))
    empty = np.empty(0, dtype=np.float64)
    if sx < 0 or sy < 0 or sx >= w or sy >= h:
        return empty, empty, False
    g = np.full(h * w, np.inf, dtype=np.float32)
    parent = np.full(h * w, -1, dtype=np.int32)
    closed = np.zeros(h * w, dtype=np.bool_)
    goal_r2 = goal_radius * goal_radius
    start = sy * w + sx
    g[start] = 0.0
    heap = [(0.0, start)]
    goal = -1
    while len(heap) > 0:
        _, cur = heapq.heappop(heap)
        if closed[cur]:
            continue
        closed[cur] = True
        cx = cur % w
        cy = cur // w
        ddx = cx + 0.5 - tx
        ddy = cy + 0.5 - ty
        if ddx * ddx + ddy * ddy <= goal_r2 and (cur == start or d2[cy, cx] > block_r2):
            goal = cur
            break
        for nb in range(8):
            nx, ny, inside = neighbour(cx, cy, nb, w, h)
            if not inside:
                continue
            nxt = ny * w + nx
            if closed[nxt] or not _passable(grid, d2, nx, ny, sx, sy, block_r2, start_r2):
                continue
            if nx != cx and ny != cy:
                if not (_passable(grid, d2, nx, cy, sx, sy, block_r2, start_r2)
                        and _passable(grid, d2, cx, ny, sx, sy, block_r2, start_r2)):
                    continue
                step = 1.4142135
            else:
                step = 1.0
            if d2[ny, nx] <= soft_r2:
                step *= 1.0 + soft_cost
            ng = g[cur] + step
            if ng < g[nxt]:
                g[nxt] = ng
                parent[nxt] = cur
                hx = nx + 0.5 - tx
                hy = ny + 0.5 - ty
                hcost = math.sqrt(hx * hx + hy * hy) - goal_radius
                if hcost < 0.0:
                    hcost = 0.0
                heapq.heappush(heap, (ng + hcost, nxt))
    if goal < 0:
        return empty, empty, False
    # cells from start to goal
    n = 0
    c = goal
    while c != -1:
        n += 1
        c = parent[c]
    cells = np.empty(n, dtype=np.int64)
    c = goal
    for i in range(n - 1, -1, -1):
        cells[i] = c
        c = parent[c]
    # string pulling: keep a cell only where the straight segment from the last kept one breaks
    out_x = []
    out_y = []
    ax = x0
    ay = y0
    i = 1
    while i < n:
        j = i
        while j + 1 < n:
            bx = cells[j + 1] % w + 0.5
            by = cells[j + 1] // w + 0.5
            near = 2.0 if i == 1 else 0.0  # the start may sit closer to a wall
            if not segment_clear(grid, d2, ax, ay, bx, by, True, near, start_r2, block_r2):
                break
            j += 1
        ax = cells[j] % w + 0.5
        ay = cells[j] // w + 0.5
        out_x.append(ax)
        out_y.append(ay)
        i = j + 1
    wx, wy = _to_arrays(out_x, out_y)
    return wx, wy, True


@njit
def _open(grid, d2, x, y, r2):
    """Could the robot's centre ever be on cell (x, y)? Not a known obstacle, and no known
    obstacle nearer than its radius (unknown cells count as open: they may be free)."""
    return grid[y, x] != OCCUPIED and d2[y, x] >= r2


@njit
def could_reach(grid, d2, x0, y0, tx, ty, goal_radius, radius):
    """Is there any path, over cells that G does not rule out (``_open``: unknown ones
    included), from the robot at (x0, y0) to within ``goal_radius`` of (tx, ty)?

    The search runs from the target's side towards the robot (A*, 8-connected, no corner
    cutting): a target walled in by known obstacles is settled after its small enclosure, and
    the answer is final, since known cells never change and clearance only falls."""
    h, w = grid.shape
    r2 = radius * radius
    rx = int(math.floor(x0))
    ry = int(math.floor(y0))
    g = np.full(h * w, np.inf, dtype=np.float32)
    closed = np.zeros(h * w, dtype=np.bool_)
    heap = [(0.0, 0)]
    heap.pop()
    gr = int(math.ceil(goal_radius))
    cx0 = int(math.floor(tx))
    cy0 = int(math.floor(ty))
    for yy in range(max(0, cy0 - gr), min(h, cy0 + gr + 1)):
        for xx in range(max(0, cx0 - gr), min(w, cx0 + gr + 1)):
            ddx = xx + 0.5 - tx
            ddy = yy + 0.5 - ty
            if ddx * ddx + ddy * ddy <= goal_radius * goal_radius and _open(grid, d2, xx, yy, r2):
                c = yy * w + xx
                g[c] = 0.0
                heapq.heappush(heap, (math.hypot(xx - rx, yy - ry), c))
    while len(heap) > 0:
        _, cur = heapq.heappop(heap)
        if closed[cur]:
            continue
        closed[cur] = True
        cx = cur % w
        cy = cur // w
        if abs(cx - rx) <= 1 and abs(cy - ry) <= 1:
            return True
        for nb in range(8):
            nx, ny, inside = neighbour(cx, cy, nb, w, h)
            if not inside:
                continue
            nxt = ny * w + nx
            if closed[nxt] or not _open(grid, d2, nx, ny, r2):
                continue
            if nx != cx and ny != cy and not (_open(grid, d2, nx, cy, r2) and _open(grid, d2, cx, ny, r2)):
                continue
            ng = g[cur] + (1.4142135 if nx != cx and ny != cy else 1.0)
            if ng < g[nxt]:
                g[nxt] = ng
                heapq.heappush(heap, (ng + math.hypot(nx - rx, ny - ry), nxt))
    return False


@njit
def reachable_cells(grid, d2, x0, y0, block_r2, start_r2):
    """Cells A* could reach from (x0, y0): a flood fill with its passability rule (8-connected)."""
    h, w = grid.shape
    sx = int(math.floor(x0))
    sy = int(math.floor(y0))
    seen = np.zeros((h, w), dtype=np.bool_)
    if sx < 0 or sy < 0 or sx >= w or sy >= h:
        return seen
    stack_x = [sx]
    stack_y = [sy]
    seen[sy, sx] = True
    while len(stack_x) > 0:
        cx = stack_x.pop()
        cy = stack_y.pop()
        for nb in range(8):
            nx, ny, inside = neighbour(cx, cy, nb, w, h)
            if not inside or seen[ny, nx]:
                continue
            if _passable(grid, d2, nx, ny, sx, sy, block_r2, start_r2):
                seen[ny, nx] = True
                stack_x.append(nx)
                stack_y.append(ny)
    return seen


@njit
def plannable_cells(grid, d2, x, y, radius):
    """Where the robot can get to from (x, y), as A* plans it: known-free cells with clearance
    above radius + 1 (radius near the start), 8-connected to it. The one notion of "the robot
    can get there" (design §1): the completion check floods G with it, and the observable oracle
    the ground truth seen as a fully known G (``world.observable_mask``)."""
    return reachable_cells(grid, d2, x, y, (radius + 1.0) ** 2, radius * radius)


@njit
def geodesic_distance(passable, x0, y0, max_dist=np.inf):
    """Path distance (px) from cell (x0, y0) over ``passable`` cells, 8-connected.

    Dial's bucket queue on the 2-3 chamfer metric (orthogonal step 2, diagonal 3, halved at the
    end): linear time, within 8 % of the Euclidean length of a straight path. Cells farther than
    ``max_dist`` are not searched (the search settles cells in order of distance, so all nearer
    ones are exact). Unreached: inf.
    """
    h, w = passable.shape
    big = np.int32(2**31 - 1)
    dist = np.full(h * w, big, dtype=np.int32)
    out = np.full((h, w), np.inf)
    if x0 < 0 or y0 < 0 or x0 >= w or y0 >= h or not passable[y0, x0]:
        return out
    n_buckets = 4
    buckets = [[np.int64(0)] for _ in range(n_buckets)]
    for b in buckets:
        b.pop()
    start = y0 * w + x0
    dist[start] = 0
    buckets[0].append(start)
    settled = [np.int64(start)]
    settled.pop()
    pending = 1
    d = 0
    limit = 2.0 * max_dist
    while pending > 0 and d <= limit:
        bucket = buckets[d % n_buckets]
        while len(bucket) > 0:
            cur = bucket.pop()
            pending -= 1
            if dist[cur] != d:
                continue
            settled.append(cur)
            cx = cur % w
            cy = cur // w
            for nb in range(8):
                nx, ny, inside = neighbour(cx, cy, nb, w, h)
                if not inside or not passable[ny, nx]:
                    continue
                step = 3 if nx != cx and ny != cy else 2
                nxt = ny * w + nx
                nd = d + step
                if nd < dist[nxt]:
                    dist[nxt] = nd
                    buckets[nd % n_buckets].append(nxt)
                    pending += 1
        d += 1
    # only settled cells are exact: a cell queued beyond the limit stays unreached (inf)
    for cur in settled:
        out[cur // w, cur % w] = dist[cur] / 2.0
    return out


_UNREACHED = np.int32(2**31 - 1)


class PathSearch:
    """Path distance from the robot to points near unknown space, searched only as far as they need.

    The same distances, to the bit, as ``geodesic_distance`` over ``passable_mask`` (cut at
    ``bound``) followed by the minimum over each point's reach window (the observation's
    ``path_distance``), but the search stops once every point asked for is settled, and a later
    ask goes on from where it stopped. It searches a snapshot of G's passable cells in a window
    round the robot (of half-size the bound plus two cells: no cell farther in either axis is
    settled), so a later ask reads the G of the first, as a kept distance field did. On map3 about
    half the asks stop short of the bound; with the flat-array stacks it costs half the field's time
    (docs/ppo.md, "The path distance to each marker").
    """

    def __init__(self, grid, d2, x: float, y: float, radius: float, bound: float):
        h, w = grid.shape
        half = int(math.ceil(bound)) + 2
        self.x0, self.y0 = max(0, int(x) - half), max(0, int(y) - half)
        x1, y1 = min(w, int(x) + half + 1), min(h, int(y) + half + 1)
        self.sx, self.sy = int(x) - self.x0, int(y) - self.y0
        # passable_mask's rule, on a copy with a border of impassable cells (no edge tests in the search)
        self.passable = _passable_snapshot(grid, d2, self.x0, x1, self.y0, y1, self.sx, self.sy,
                                           (radius + 1.0) ** 2, float(radius * radius))
        self.bound = float(bound)
        self.d_max = int(math.floor(2.0 * bound))  # in half px: geodesic_distance settles d <= 2 bound
        self.dist = np.full(self.passable.size, _UNREACHED, dtype=np.int32)
        start = (self.sy + 1) * self.passable.shape[1] + self.sx + 1
        self.dist[start] = 0
        # Dial's buckets (distance % 4) as four stacks, kept between asks: a bucket takes no cell
        # while it is emptied (steps are 2 and 3) and holds a cell once at most (one distance a time)
        self.stacks = np.empty((4, self.passable.size), dtype=np.int32)
        self.stacks[0, 0] = start
        self.tops = np.array([1, 0, 0, 0], dtype=np.int64)
        self.cover = np.zeros(self.passable.size, dtype=np.int32)  # the kernel's scratch, all 0 between asks
        self.done = -1  # every cell within this many half px is settled

    def distances(self, xs: np.ndarray, ys: np.ndarray, reach: int) -> np.ndarray:
        """Path length (px) to the passable cell nearest each point within ``reach`` (Chebyshev),
        plus ``reach``; ``bound`` where none is within the bound."""
        best = np.empty(xs.shape[0], dtype=np.int64)
        self.done = _search_until(
            self.passable, self.dist, self.cover, self.stacks, self.tops, self.done, self.d_max,
            np.asarray(xs, dtype=np.float64), np.asarray(ys, dtype=np.float64), self.x0 - 1, self.y0 - 1,
            self.sx + 1, self.sy + 1, reach, best)
        return _distances_of(best, reach, self.bound)


def _passable_snapshot(grid, d2, x0, x1, y0, y1, sx, sy, block_r2, start_r2):
    """``passable_mask`` of the window [y0, y1) x [x0, x1), with a one-cell border of 0 (uint8).
    Its own copy of the rule: ``passable_mask`` itself (a float compare, temporaries, a copy into the
    border) cost about 0.1 ms more a decision on map3."""
    out = np.zeros((y1 - y0 + 2, x1 - x0 + 2), dtype=np.bool_)
    inner = out[1:-1, 1:-1]
    np.greater(d2[y0:y1, x0:x1], np.int32(math.floor(block_r2)), out=inner)  # d2 is whole: > floor(r2) is > r2
    inner &= grid[y0:y1, x0:x1] == FREE
    return _open_round_start(out, grid, d2, x0, x1, y0, y1, sx, sy, start_r2).view(np.uint8)


@njit
def _open_round_start(out, grid, d2, x0, x1, y0, y1, sx, sy, start_r2):
    """Within two cells of the start the clearance need only exceed the radius; the start itself
    is always passable (passable_mask's rule)."""
    for y in range(max(y0, y0 + sy - 2), min(y1, y0 + sy + 3)):
        for x in range(max(x0, x0 + sx - 2), min(x1, x0 + sx + 3)):
            if grid[y, x] == FREE and d2[y, x] > start_r2:
                out[y - y0 + 1, x - x0 + 1] = True
    out[sy + 1, sx + 1] = True
    return out


@njit
def _add_to_window(cover, w, h, cx, cy, reach, delta):
    """Add ``delta`` to the cells of (cx, cy)'s reach window, the border left out."""
    for yy in range(max(1, cy - reach), min(h - 1, cy + reach + 1)):
        for xx in range(max(1, cx - reach), min(w - 1, cx + reach + 1)):
            cover[yy * w + xx] += delta


@njit
def _distances_of(best, reach, bound):
    out = np.empty(best.shape[0])
    for i in range(best.shape[0]):
        half_px = np.inf if best[i] < 0 else best[i] / 2.0
        out[i] = min(bound, half_px + reach)
    return out


@njit
def _search_until(passable, dist, cover, stacks, tops, done, d_max, xs, ys, x0, y0, sx, sy, reach, best):
    """``PathSearch.distances``'s kernel: Dial's bucket queue on the 2-3 chamfer metric, as
    ``geodesic_distance`` runs it, resumed from the stacks past ``done`` and stopped after the
    bucket in which the last open point is reached. The snapshot's border is never passable, so a
    neighbour is one offset away. Fills ``best`` (half px, -1 unreached); returns the new done."""
    h, w = passable.shape
    n = xs.shape[0]
    cx = np.empty(n, dtype=np.int64)
    cy = np.empty(n, dtype=np.int64)
    open_points = 0
    for i in range(n):
        cx[i] = int(xs[i]) - x0
        cy[i] = int(ys[i]) - y0
        # the window minus the border: the cells of the map's window
        lo_y, hi_y = max(1, cy[i] - reach), min(h - 1, cy[i] + reach + 1)
        lo_x, hi_x = max(1, cx[i] - reach), min(w - 1, cx[i] + reach + 1)
        found = -1
        any_passable = False
        for yy in range(lo_y, hi_y):
            for xx in range(lo_x, hi_x):
                c = yy * w + xx
                v = dist[c]
                if v <= done and (found < 0 or v < found):
                    found = v
                any_passable |= passable[yy, xx] != 0
        best[i] = found
        if found >= 0 or done >= d_max or not any_passable:
            continue
        # its window's nearest cell is at least the straight line's chamfer length away (2 per step
        # along the longer axis, 1 more per diagonal step): beyond d_max it is never settled
        gx = max(0, abs(cx[i] - sx) - reach)
        gy = max(0, abs(cy[i] - sy) - reach)
        if 2 * max(gx, gy) + min(gx, gy) > d_max:
            continue
        _add_to_window(cover, w, h, cx[i], cy[i], reach, 1)
        best[i] = -2  # open
        open_points += 1
    flat = passable.ravel()
    if open_points > 0:
        n_buckets = 4
        queued = tops.sum()
        offsets = np.array([-1, 1, -w, w, -w - 1, -w + 1, w - 1, w + 1], dtype=np.int64)
        d = done + 1
        while queued > 0 and d <= d_max:
            b = d % n_buckets
            while tops[b] > 0:
                tops[b] -= 1
                cur = np.int64(stacks[b, tops[b]])
                queued -= 1
                if dist[cur] != d:
                    continue
                if cover[cur] > 0:
                    px = cur % w
                    py = cur // w
                    for i in range(n):
                        if best[i] == -2 and abs(px - cx[i]) <= reach and abs(py - cy[i]) <= reach:
                            best[i] = d
                            open_points -= 1
                            _add_to_window(cover, w, h, cx[i], cy[i], reach, -1)
                for nb in range(8):
                    nxt = cur + offsets[nb]
                    if flat[nxt] == 0:
                        continue
                    nd = d + (2 if nb < 4 else 3)
                    if nd < dist[nxt]:
                        dist[nxt] = nd
                        bb = nd % n_buckets
                        stacks[bb, tops[bb]] = nxt
                        tops[bb] += 1
                        queued += 1
            if open_points == 0:
                break
            d += 1
        if queued == 0 or d > d_max:
            done = d_max  # exhausted, or every cell within the bound settled
            tops[:] = 0
        else:
            done = d
    for i in range(n):
        if best[i] == -2:  # open still: out of reach; its window leaves the scratch
            best[i] = -1
            _add_to_window(cover, w, h, cx[i], cy[i], reach, -1)
    return done
