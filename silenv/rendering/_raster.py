"""Compiled kernels of the ``fast`` backend: exact silhouettes of primitives and meshes, and fused counts.

Every pixel is decided by the ray through its centre, as in the ``raycast`` backend, but analytically:

- primitives (sphere, capsule, ellipsoid, cylinder, box) are tested in their own frame, where each is
  axis-aligned. A primitive entirely in front of the camera is tested against the ray's whole line
  without a square root (a convex body in front of the camera is hit by a line through the camera
  only in front of it); one reaching behind the camera gets the exact ray test with ``t >= 0``;
- meshes are rasterised triangle by triangle with edge functions in normalised image coordinates
  (``x/z, y/z``), clipped against the camera plane, with perspective-correct depth for part ids.

Image-space culling: each geom's box (MuJoCo's ``geom_aabb``) is projected to a rectangle of pixels;
with lens distortion the image is cut into tiles whose normalised-coordinate bounds are precomputed,
and only tiles overlapping the geom are visited. Pixel tests run in single precision (geometry is set up
in double precision, relative to each geom's centre).

Four modes per (pose, camera) unit: ``COUNT`` (model pixels, model-and-target pixels and a weighted sum
over model pixels, no image written), ``MASK`` (the same plus the boolean image), ``PARTS`` (the
nearest geom's part id per pixel) and ``GROUPS`` (the counts of ``COUNT`` plus the differing pixels
attributed to groups of parts, from one silhouette per group, no image written; see :func:`_group_counts`).
"""

from __future__ import annotations

import numpy as np
from numba import njit, uintp

SPHERE, CAPSULE, ELLIPSOID, CYLINDER, BOX, MESH = 0, 1, 2, 3, 4, 5
COUNT, MASK, PARTS, GROUPS = 0, 1, 2, 3
TILE = 8
_LANES = 8  # single-precision lanes of a 256-bit vector register

_FM = {"nsz", "arcp", "contract", "afn", "reassoc"}  # fast maths, keeping NaN and infinity semantics
_BIG = np.float32(3.0e38)
_TINY = np.float32(1e-20)
_Z_NEAR = 1e-7  # metres: geometry closer to the camera plane than this counts as behind it
_PIXEL_MARGIN = 1e-3  # widen culling rectangles by this much of a pixel: culling must never drop a pixel


# --- per-pixel tests, in the geom's frame ----------------------------------------------------------------
# o is the point where the pixel's ray crosses the plane parallel to the image through the geom's centre
# (so it is as small as the geom, and single precision stays exact whatever the camera distance), d the
# ray's direction (camera-frame z component 1). The ray is o + t d; the camera is at t = tmin < 0, and the
# camera depth of the point at t is t - tmin. Each test is inlined into a loop over one pixel row that
# holds no other branch, so LLVM vectorises it.
@njit(cache=True, inline="always", fastmath=_FM)
def _safe(d):
    return d if (d >= _TINY or d <= -_TINY) else _TINY


@njit(cache=True, inline="always", fastmath=_FM)
def _capsule_line(ox, oy, oz, dx, dy, dz, r2, h):
    """Whether the line through the camera along ``d`` passes within ``r`` of the axis segment ``|z| <= h``."""
    a = dx * dx + dy * dy
    dd = a + dz * dz
    b = ox * dx + oy * dy
    dzb = dz * b
    top = dzb < (oz - h) * a  # the closest point on the axis lies beyond +h: test the +h end sphere
    bottom = dzb > (oz + h) * a
    qz = oz - h if top else oz + h
    # squared distances as |q x d|^2 (Lagrange's identity), which cancels far less than |q|^2|d|^2 - (q.d)^2
    ex, ey, ez = oy * dz - qz * dy, qz * dx - ox * dz, ox * dy - oy * dx
    end_hit = ex * ex + ey * ey + ez * ez <= r2 * dd
    side_hit = ez * ez <= r2 * a
    return end_hit if (top | bottom | (a <= np.float32(1e-12) * dd)) else side_hit


@njit(cache=True, inline="always", fastmath=_FM)
def _ellipsoid_line(ox, oy, oz, dx, dy, dz):
    """Whether the line meets the unit sphere (coordinates already divided by the semi-axes)."""
    dd = dx * dx + dy * dy + dz * dz
    ex, ey, ez = oy * dz - oz * dy, oz * dx - ox * dz, ox * dy - oy * dx  # |o x d|^2 = distance^2 |d|^2
    return ex * ex + ey * ey + ez * ez <= dd


@njit(cache=True, inline="always", fastmath=_FM)
def _sphere_interval(qx, qy, qz, dx, dy, dz, r2):
    dd = dx * dx + dy * dy + dz * dz
    b = qx * dx + qy * dy + qz * dz
    ex, ey, ez = qy * dz - qz * dy, qz * dx - qx * dz, qx * dy - qy * dx
    disc = dd * r2 - (ex * ex + ey * ey + ez * ez)  # b^2 - dd (|q|^2 - r^2), without the cancellation
    sq = np.sqrt(max(disc, np.float32(0.0)))
    t0, t1 = (-b - sq) / dd, (-b + sq) / dd
    return (t0, t1) if disc >= 0 else (_BIG, -_BIG)


@njit(cache=True, inline="always", fastmath=_FM)
def _cylinder_interval(ox, oy, oz, dx, dy, dz, r2, h):
    """Ray parameters inside the finite cylinder ``x^2 + y^2 <= r^2, |z| <= h``."""
    a = dx * dx + dy * dy
    b = ox * dx + oy * dy
    c = ox * ox + oy * oy - r2
    cr = ox * dy - oy * dx
    disc = a * r2 - cr * cr  # b^2 - a c, without the cancellation
    sq = np.sqrt(max(disc, np.float32(0.0)))
    ia = np.float32(1.0) / max(a, _TINY)
    t0, t1 = (-b - sq) * ia, (-b + sq) * ia
    parallel = a <= np.float32(1e-12) * (a + dz * dz)
    inside_axis = c <= 0
    t0 = (-_BIG if inside_axis else _BIG) if parallel else (t0 if disc >= 0 else _BIG)
    t1 = (_BIG if inside_axis else -_BIG) if parallel else (t1 if disc >= 0 else -_BIG)
    sz = _safe(dz)
    za, zb = (-h - oz) / sz, (h - oz) / sz
    return max(t0, min(za, zb)), min(t1, max(za, zb))


@njit(cache=True, inline="always", fastmath=_FM)
def _first_hit(t0, t1, tmin):
    """Entry parameter of the interval ``[t0, t1]`` clipped to ``t >= tmin`` (in front of the camera), or BIG."""
    return max(t0, tmin) if (t0 <= t1) & (t1 >= tmin) else _BIG


@njit(cache=True, inline="always", fastmath=_FM)
def _ellipsoid_depth(ox, oy, oz, dx, dy, dz, tmin):
    t0, t1 = _sphere_interval(ox, oy, oz, dx, dy, dz, np.float32(1.0))
    return _first_hit(t0, t1, tmin)


@njit(cache=True, inline="always", fastmath=_FM)
def _capsule_depth(ox, oy, oz, dx, dy, dz, r2, h, tmin):
    t0, t1 = _cylinder_interval(ox, oy, oz, dx, dy, dz, r2, h)
    best = _first_hit(t0, t1, tmin)
    t0, t1 = _sphere_interval(ox, oy, oz - h, dx, dy, dz, r2)
    best = min(best, _first_hit(t0, t1, tmin))
    t0, t1 = _sphere_interval(ox, oy, oz + h, dx, dy, dz, r2)
    return min(best, _first_hit(t0, t1, tmin))


@njit(cache=True, inline="always", fastmath=_FM)
def _cylinder_depth(ox, oy, oz, dx, dy, dz, r2, h, tmin):
    t0, t1 = _cylinder_interval(ox, oy, oz, dx, dy, dz, r2, h)
    return _first_hit(t0, t1, tmin)


@njit(cache=True, inline="always", fastmath=_FM)
def _box_depth(ox, oy, oz, dx, dy, dz, sx, sy, sz, tmin):
    ix, iy, iz = np.float32(1.0) / _safe(dx), np.float32(1.0) / _safe(dy), np.float32(1.0) / _safe(dz)
    ax, bx = (-sx - ox) * ix, (sx - ox) * ix
    ay, by = (-sy - oy) * iy, (sy - oy) * iy
    az, bz = (-sz - oz) * iz, (sz - oz) * iz
    t0 = max(min(ax, bx), min(ay, by), min(az, bz))
    t1 = min(max(ax, bx), max(ay, by), max(az, bz))
    return _first_hit(t0, t1, tmin)


# --- culling ----------------------------------------------------------------------------------------------
@njit(cache=True, inline="always")
def _rects(c, xmin, xmax, ymin, ymax, whole, cam_lin, tiles, height, width, rects):
    """Pixel rectangles ``(v0, v1, u0, u1)`` (inclusive) that may see the normalised box; returns how many."""
    if cam_lin[c, 4] > 0:  # pinhole without distortion: one rectangle
        if whole:
            v0, v1, u0, u1 = 0, height - 1, 0, width - 1
        else:
            fx, fy, cx, cy = cam_lin[c, 0], cam_lin[c, 1], cam_lin[c, 2], cam_lin[c, 3]
            u0 = max(0, int(np.ceil(fx * xmin + cx - _PIXEL_MARGIN)))
            u1 = min(width - 1, int(np.floor(fx * xmax + cx + _PIXEL_MARGIN)))
            # whole blocks of _LANES columns: a vector loop has no scalar remainder (tests are exact, so
            # testing a few more pixels costs little and changes nothing)
            u0 = (u0 // _LANES) * _LANES
            u1 = min(width - 1, (u1 // _LANES) * _LANES + _LANES - 1)
            v0 = max(0, int(np.ceil(fy * ymin + cy - _PIXEL_MARGIN)))
            v1 = min(height - 1, int(np.floor(fy * ymax + cy + _PIXEL_MARGIN)))
            if u0 > u1 or v0 > v1:
                return 0
        rects[0, 0], rects[0, 1], rects[0, 2], rects[0, 3] = v0, v1, u0, u1
        return 1
    n = 0
    for ty in range(tiles.shape[1]):
        for tx in range(tiles.shape[2]):
            t = tiles[c, ty, tx]
            if whole or (t[0] <= xmax and t[1] >= xmin and t[2] <= ymax and t[3] >= ymin):
                rects[n, 0], rects[n, 1] = ty * TILE, min(height, ty * TILE + TILE) - 1
                rects[n, 2], rects[n, 3] = tx * TILE, min(width, tx * TILE + TILE) - 1
                n += 1
    return n


# --- rasterising one geom ---------------------------------------------------------------------------------
@njit(cache=True, inline="always", fastmath=_FM)
def _ray(m, xc, yc, tc, ob, x, y):
    """Origin and direction, in the geom frame, of the ray through normalised coordinates (x, y).

    The origin is ``tc * (d - d(xc, yc)) + ob``: for a geom in front of the camera (``ob = 0``) the point
    at the geom centre's depth ``tc``, computed from offsets to the centre's projection ``(xc, yc)``; for
    one reaching behind the camera (``tc = xc = yc = 0``) the camera centre ``ob``.
    """
    ex, ey = x - xc, y - yc
    wx, wy, wz = m[0, 0] * ex + m[0, 1] * ey, m[1, 0] * ex + m[1, 1] * ey, m[2, 0] * ex + m[2, 1] * ey
    dcx = m[0, 0] * xc + m[0, 1] * yc + m[0, 2]
    dcy = m[1, 0] * xc + m[1, 1] * yc + m[1, 2]
    dcz = m[2, 0] * xc + m[2, 1] * yc + m[2, 2]
    return tc * wx + ob[0], tc * wy + ob[1], tc * wz + ob[2], dcx + wx, dcy + wy, dcz + wz


@njit(cache=True, inline="always", fastmath=_FM)
def _primitive(typ, s0, s1, s2, m, xc, yc, tc, ob, front, mode, part, rects, n_rects, c, xn, yn, mask, depth,
               parts):
    """Test every pixel of the rectangles against one primitive, in camera ``c``'s normalised grids.

    ``m`` ``(3, 3)`` maps camera-frame directions ``(x/z, y/z, 1)`` to the geom's frame (for spheres and
    ellipsoids also divided by the semi-axes); ``xc, yc, tc, ob`` place the rays' origins (see :func:`_ray`).
    Pixel loops index with unsigned integers (no negative-index checks, no array views), so they vectorise.
    The loops are written out once per primitive type and mode on purpose: a type switch inside a pixel
    loop stops LLVM vectorising it, and one shared loop with a switch made even the other loops of this
    function 1.5-2x slower (measured).
    """
    r2 = s0 * s0
    tmin = -tc
    ellipsoid = typ == SPHERE or typ == ELLIPSOID
    cc = uintp(c)
    for k in range(n_rects):
        u0, u1 = uintp(rects[k, 2]), uintp(rects[k, 3] + 1)
        for vs in range(rects[k, 0], rects[k, 1] + 1):
            v = uintp(vs)
            if mode == PARTS:
                if ellipsoid:
                    for u in range(u0, u1):
                        ox, oy, oz, dx, dy, dz = _ray(m, xc, yc, tc, ob, xn[cc, v, u], yn[cc, v, u])
                        t = tc + _ellipsoid_depth(ox, oy, oz, dx, dy, dz, tmin)
                        closer = t < depth[v, u]
                        depth[v, u] = t if closer else depth[v, u]
                        parts[v, u] = part if closer else parts[v, u]
                elif typ == CAPSULE:
                    for u in range(u0, u1):
                        ox, oy, oz, dx, dy, dz = _ray(m, xc, yc, tc, ob, xn[cc, v, u], yn[cc, v, u])
                        t = tc + _capsule_depth(ox, oy, oz, dx, dy, dz, r2, s1, tmin)
                        closer = t < depth[v, u]
                        depth[v, u] = t if closer else depth[v, u]
                        parts[v, u] = part if closer else parts[v, u]
                elif typ == CYLINDER:
                    for u in range(u0, u1):
                        ox, oy, oz, dx, dy, dz = _ray(m, xc, yc, tc, ob, xn[cc, v, u], yn[cc, v, u])
                        t = tc + _cylinder_depth(ox, oy, oz, dx, dy, dz, r2, s1, tmin)
                        closer = t < depth[v, u]
                        depth[v, u] = t if closer else depth[v, u]
                        parts[v, u] = part if closer else parts[v, u]
                else:
                    for u in range(u0, u1):
                        ox, oy, oz, dx, dy, dz = _ray(m, xc, yc, tc, ob, xn[cc, v, u], yn[cc, v, u])
                        t = tc + _box_depth(ox, oy, oz, dx, dy, dz, s0, s1, s2, tmin)
                        closer = t < depth[v, u]
                        depth[v, u] = t if closer else depth[v, u]
                        parts[v, u] = part if closer else parts[v, u]
            elif front and ellipsoid:
                for u in range(u0, u1):
                    ox, oy, oz, dx, dy, dz = _ray(m, xc, yc, tc, ob, xn[cc, v, u], yn[cc, v, u])
                    mask[v, u] |= _ellipsoid_line(ox, oy, oz, dx, dy, dz)
            elif front and typ == CAPSULE:
                for u in range(u0, u1):
                    ox, oy, oz, dx, dy, dz = _ray(m, xc, yc, tc, ob, xn[cc, v, u], yn[cc, v, u])
                    mask[v, u] |= _capsule_line(ox, oy, oz, dx, dy, dz, r2, s1)
            elif ellipsoid:
                for u in range(u0, u1):
                    ox, oy, oz, dx, dy, dz = _ray(m, xc, yc, tc, ob, xn[cc, v, u], yn[cc, v, u])
                    mask[v, u] |= _ellipsoid_depth(ox, oy, oz, dx, dy, dz, tmin) < _BIG
            elif typ == CAPSULE:
                for u in range(u0, u1):
                    ox, oy, oz, dx, dy, dz = _ray(m, xc, yc, tc, ob, xn[cc, v, u], yn[cc, v, u])
                    mask[v, u] |= _capsule_depth(ox, oy, oz, dx, dy, dz, r2, s1, tmin) < _BIG
            elif typ == CYLINDER:
                for u in range(u0, u1):
                    ox, oy, oz, dx, dy, dz = _ray(m, xc, yc, tc, ob, xn[cc, v, u], yn[cc, v, u])
                    mask[v, u] |= _cylinder_depth(ox, oy, oz, dx, dy, dz, r2, s1, tmin) < _BIG
            else:
                for u in range(u0, u1):
                    ox, oy, oz, dx, dy, dz = _ray(m, xc, yc, tc, ob, xn[cc, v, u], yn[cc, v, u])
                    mask[v, u] |= _box_depth(ox, oy, oz, dx, dy, dz, s0, s1, s2, tmin) < _BIG


@njit(cache=True, fastmath=_FM)
def _triangle(p, mode, part, c, cam_lin, tiles, height, width, rects, xn, yn, mask, depth, parts):
    """Rasterise one triangle ``p`` ``(3, 3)`` (normalised x, y and depth z per vertex, all z > 0)."""
    x0, y0, z0 = p[0, 0], p[0, 1], p[0, 2]
    x1, y1, z1 = p[1, 0], p[1, 1], p[1, 2]
    x2, y2, z2 = p[2, 0], p[2, 1], p[2, 2]
    area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
    if area == 0.0:
        return
    if area < 0:  # orient counter-clockwise so that inside means all edge functions >= 0
        x1, y1, z1, x2, y2, z2 = x2, y2, z2, x1, y1, z1
        area = -area
    n_rects = _rects(c, min(x0, x1, x2), max(x0, x1, x2), min(y0, y1, y2), max(y0, y1, y2), False, cam_lin,
                     tiles, height, width, rects)
    # edge function of the edge opposite vertex k: e_k(x, y) = a_k x + b_k y + c_k (barycentric * area)
    a0, b0, c0 = np.float32(y1 - y2), np.float32(x2 - x1), np.float32(x1 * y2 - x2 * y1)
    a1, b1, c1 = np.float32(y2 - y0), np.float32(x0 - x2), np.float32(x2 * y0 - x0 * y2)
    a2, b2, c2 = np.float32(y0 - y1), np.float32(x1 - x0), np.float32(x0 * y1 - x1 * y0)
    iz0, iz1, iz2 = np.float32(1.0 / (z0 * area)), np.float32(1.0 / (z1 * area)), np.float32(1.0 / (z2 * area))
    zero = np.float32(0.0)
    cc = uintp(c)
    for k in range(n_rects):
        u0, u1 = uintp(rects[k, 2]), uintp(rects[k, 3] + 1)
        for vs in range(rects[k, 0], rects[k, 1] + 1):
            v = uintp(vs)
            if mode == PARTS:
                for u in range(u0, u1):
                    x, y = xn[cc, v, u], yn[cc, v, u]
                    e0, e1, e2 = a0 * x + b0 * y + c0, a1 * x + b1 * y + c1, a2 * x + b2 * y + c2
                    t = np.float32(1.0) / (e0 * iz0 + e1 * iz1 + e2 * iz2)
                    closer = (e0 >= zero) & (e1 >= zero) & (e2 >= zero) & (t < depth[v, u])
                    depth[v, u] = t if closer else depth[v, u]
                    parts[v, u] = part if closer else parts[v, u]
            else:
                for u in range(u0, u1):
                    x, y = xn[cc, v, u], yn[cc, v, u]
                    e0, e1, e2 = a0 * x + b0 * y + c0, a1 * x + b1 * y + c1, a2 * x + b2 * y + c2
                    mask[v, u] |= (e0 >= zero) & (e1 >= zero) & (e2 >= zero)


@njit(cache=True)
def _clip_and_raster(pc, mode, part, c, cam_lin, tiles, height, width, rects, xn, yn, mask, depth, parts, tri):
    """Clip a camera-space triangle ``pc`` ``(3, 3)`` against the camera plane, project and rasterise it."""
    inside = 0
    for k in range(3):
        inside += pc[k, 2] > _Z_NEAR
    if inside == 0:
        return
    if inside == 3:
        for k in range(3):
            tri[0, k, 0], tri[0, k, 1], tri[0, k, 2] = pc[k, 0] / pc[k, 2], pc[k, 1] / pc[k, 2], pc[k, 2]
        _triangle(tri[0], mode, part, c, cam_lin, tiles, height, width, rects, xn, yn, mask, depth, parts)
        return
    poly = np.empty((4, 3))
    n = 0
    for k in range(3):  # Sutherland-Hodgman against z = _Z_NEAR
        a, b = pc[k], pc[(k + 1) % 3]
        a_in, b_in = a[2] > _Z_NEAR, b[2] > _Z_NEAR
        if a_in:
            poly[n] = a
            n += 1
        if a_in != b_in:
            s = (_Z_NEAR - a[2]) / (b[2] - a[2])
            poly[n] = a + s * (b - a)
            poly[n, 2] = _Z_NEAR
            n += 1
    for f in range(n - 2):  # fan
        for j, k in enumerate((0, f + 1, f + 2)):
            tri[0, j, 0], tri[0, j, 1], tri[0, j, 2] = poly[k, 0] / poly[k, 2], poly[k, 1] / poly[k, 2], poly[k, 2]
        _triangle(tri[0], mode, part, c, cam_lin, tiles, height, width, rects, xn, yn, mask, depth, parts)


# --- differing pixels by group of parts -------------------------------------------------------------------
_FAR = 1 << 30


@njit(cache=True)
def _group_counts(b, c, planes, box, target, target_box, weights, target_area, counts, weighted, groups):
    """One unit's counts (as ``COUNT`` writes them) and its differing pixels by group into ``groups[b * C + c]``
    ``(G + 1,)``, from ``planes (G + 1, H, W)``: each group's own silhouette (the last plane: parts of no group).

    A model pixel outside the target counts for the lowest-numbered group that covers it (groups are numbered
    root first, so a limb in front of the trunk leaves the trunk's pixels to the trunk: moving the limb would
    not change them). A target pixel that no part covers counts for the group of the nearest model pixel by the
    3-4 chamfer distance (within 8% of the Euclidean one; ties to the pixel met first in the raster passes),
    and every target pixel of a camera that sees no part counts in the last entry. The entries sum to the
    unit's XOR count exactly. Only the box around the model's and the target's pixels is visited: the nearest
    model pixel of a target pixel, and a shortest chamfer path to it, lie inside it."""
    last = planes.shape[0] - 1
    row = b * counts.shape[1] + c
    for g in range(last + 1):
        groups[row, g] = 0
    v0, v1 = min(box[0], target_box[c, 0]), max(box[1], target_box[c, 1])
    u0, u1 = min(box[2], target_box[c, 2]), max(box[3], target_box[c, 3])
    if v1 < v0 or u1 < u0:  # neither model nor target pixels
        counts[b, c, 0], counts[b, c, 1], weighted[b, c] = 0, 0, 0.0
        return
    rows, cols = v1 - v0 + 1, u1 - u0 + 1
    # each group's pixels outside the target that no lower-numbered group covers (branch-free loops)
    covered = np.zeros((rows, cols), dtype=np.uint8)
    for g in range(last + 1):
        outside = 0
        for v in range(rows):
            vv = uintp(v0 + v)
            for u in range(cols):
                uu = uintp(u0 + u)
                mine = planes[g, vv, uu] & (covered[v, u] ^ 1)
                outside += mine & (target[c, vv, uu] ^ 1)
                covered[v, u] |= planes[g, vv, uu]
        groups[row, g] = outside
    area, inter = 0, 0
    wsum = 0.0
    use_w = weights.shape[0] > 0
    for v in range(rows):
        vv = uintp(v0 + v)
        for u in range(cols):
            area += covered[v, u]
            inter += covered[v, u] & target[c, vv, uintp(u0 + u)]
        if use_w:
            for u in range(cols):
                wsum += covered[v, u] * weights[c, vv, uintp(u0 + u)]
    counts[b, c, 0], counts[b, c, 1], weighted[b, c] = area, inter, wsum
    missed = target_area[c] - inter  # target pixels no part covers
    if missed == 0:
        return
    if area == 0:
        groups[row, last] += missed
        return
    label = np.empty((rows, cols), dtype=np.int32)
    dist = np.empty((rows, cols), dtype=np.int32)
    for v in range(rows):
        for u in range(cols):
            dist[v, u] = 0 if covered[v, u] else _FAR
            label[v, u] = last
    for g in range(last - 1, -1, -1):  # the lowest-numbered covering group
        for v in range(rows):
            vv = uintp(v0 + v)
            for u in range(cols):
                label[v, u] = g if planes[g, vv, uintp(u0 + u)] else label[v, u]
    for v in range(rows):  # forward pass: from above and the left
        for u in range(cols):
            d = dist[v, u]
            if d == 0:
                continue
            if v > 0:
                if u > 0 and dist[v - 1, u - 1] + 4 < d:
                    d, label[v, u] = dist[v - 1, u - 1] + 4, label[v - 1, u - 1]
                if dist[v - 1, u] + 3 < d:
                    d, label[v, u] = dist[v - 1, u] + 3, label[v - 1, u]
                if u + 1 < cols and dist[v - 1, u + 1] + 4 < d:
                    d, label[v, u] = dist[v - 1, u + 1] + 4, label[v - 1, u + 1]
            if u > 0 and dist[v, u - 1] + 3 < d:
                d, label[v, u] = dist[v, u - 1] + 3, label[v, u - 1]
            dist[v, u] = d
    for v in range(rows - 1, -1, -1):  # backward pass: from below and the right
        for u in range(cols - 1, -1, -1):
            d = dist[v, u]
            if d == 0:
                continue
            if v + 1 < rows:
                if u + 1 < cols and dist[v + 1, u + 1] + 4 < d:
                    d, label[v, u] = dist[v + 1, u + 1] + 4, label[v + 1, u + 1]
                if dist[v + 1, u] + 3 < d:
                    d, label[v, u] = dist[v + 1, u] + 3, label[v + 1, u]
                if u > 0 and dist[v + 1, u - 1] + 4 < d:
                    d, label[v, u] = dist[v + 1, u - 1] + 4, label[v + 1, u - 1]
            if u + 1 < cols and dist[v, u + 1] + 3 < d:
                d, label[v, u] = dist[v, u + 1] + 3, label[v, u + 1]
            dist[v, u] = d
            if target[c, v0 + v, u0 + u]:
                groups[row, label[v, u]] += 1


# --- one (pose, camera) unit ------------------------------------------------------------------------------
@njit(cache=True)
def _unit(b, c, gpos, gmat, gtype, gpar, gpart, gmesh, mesh_vert, mesh_face, cam_r, cam_t, cam_lin, xn, yn, tiles,
          mode, target, weights, counts, weighted, images, out_parts, geom_group, target_box, target_area, groups):
    """Rasterise every geom of pose ``b`` into camera ``c`` and write that unit's outputs (no array views in
    the loops: numba's atomic reference counts on views cost more than the pixel tests)."""
    height, width = xn.shape[1], xn.shape[2]
    mask = np.zeros((height, width), dtype=np.uint8)
    grouped = mode == GROUPS
    if grouped:  # one silhouette per group, drawn as masks are
        planes = np.zeros((groups.shape[1], height, width), dtype=np.uint8)
        mode = COUNT
    else:
        planes = np.zeros((1, 1, 1), dtype=np.uint8)
    if mode == PARTS:
        depth = np.full((height, width), _BIG, dtype=np.float32)
        parts = np.full((height, width), -1, dtype=np.int16)
    else:
        depth = np.empty((1, 1), dtype=np.float32)
        parts = np.empty((1, 1), dtype=np.int16)
    rects = np.empty((tiles.shape[1] * tiles.shape[2] + 1, 4), dtype=np.int64)
    tri = np.empty((1, 3, 3))
    q = np.empty((3, 3))  # geom frame -> camera frame
    pc = np.empty(3)  # geom centre in the camera frame
    mloc = np.empty((3, 3), dtype=np.float32)
    ob = np.empty(3, dtype=np.float32)
    lo_v, hi_v, lo_u, hi_u = height, -1, width, -1
    for g in range(gtype.shape[0]):
        for i in range(3):
            pc[i] = (cam_t[c, i] + cam_r[c, i, 0] * gpos[b, g, 0] + cam_r[c, i, 1] * gpos[b, g, 1]
                     + cam_r[c, i, 2] * gpos[b, g, 2])
            for j in range(3):
                q[i, j] = (cam_r[c, i, 0] * gmat[b, g, 0, j] + cam_r[c, i, 1] * gmat[b, g, 1, j]
                           + cam_r[c, i, 2] * gmat[b, g, 2, j])
        s0, s1, s2 = gpar[g, 0], gpar[g, 1], gpar[g, 2]
        ac0, ac1, ac2, ah0, ah1, ah2 = gpar[g, 3], gpar[g, 4], gpar[g, 5], gpar[g, 6], gpar[g, 7], gpar[g, 8]
        # the geom's box in the camera frame: its depth range and its normalised-coordinate bounds
        zmin, zmax = np.inf, -np.inf
        xmin, xmax, ymin, ymax = np.inf, -np.inf, np.inf, -np.inf
        for corner in range(8):
            lx = ac0 + (ah0 if corner & 1 else -ah0)
            ly = ac1 + (ah1 if corner & 2 else -ah1)
            lz = ac2 + (ah2 if corner & 4 else -ah2)
            x = pc[0] + q[0, 0] * lx + q[0, 1] * ly + q[0, 2] * lz
            y = pc[1] + q[1, 0] * lx + q[1, 1] * ly + q[1, 2] * lz
            z = pc[2] + q[2, 0] * lx + q[2, 1] * ly + q[2, 2] * lz
            zmin, zmax = min(zmin, z), max(zmax, z)
            if z > _Z_NEAR:
                xmin, xmax = min(xmin, x / z), max(xmax, x / z)
                ymin, ymax = min(ymin, y / z), max(ymax, y / z)
        if zmax <= _Z_NEAR:
            continue  # wholly behind the camera
        front = zmin > _Z_NEAR
        n_rects = _rects(c, xmin, xmax, ymin, ymax, not front, cam_lin, tiles, height, width, rects)
        if n_rects == 0:
            continue
        for k in range(n_rects):
            lo_v, hi_v = min(lo_v, rects[k, 0]), max(hi_v, rects[k, 1])
            lo_u, hi_u = min(lo_u, rects[k, 2]), max(hi_u, rects[k, 3])
        typ = gtype[g]
        dest = planes[geom_group[g]] if grouped else mask
        if typ == MESH:
            vadr, nv, fadr, nf = gmesh[g, 0], gmesh[g, 1], gmesh[g, 2], gmesh[g, 3]
            vc = np.empty((nv, 3))
            for i in range(nv):
                for r in range(3):
                    vc[i, r] = (pc[r] + q[r, 0] * mesh_vert[vadr + i, 0] + q[r, 1] * mesh_vert[vadr + i, 1]
                                + q[r, 2] * mesh_vert[vadr + i, 2])
            pcs = np.empty((3, 3))
            for f in range(fadr, fadr + nf):
                for k in range(3):
                    for r in range(3):
                        pcs[k, r] = vc[mesh_face[f, k], r]
                _clip_and_raster(pcs, mode, gpart[g], c, cam_lin, tiles, height, width, rects, xn, yn, dest, depth,
                                 parts, tri)
            continue
        # directions q^T (x, y, 1) in the geom frame; spheres and ellipsoids are tested in coordinates
        # divided by their semi-axes, where they are the unit sphere
        if typ == SPHERE:
            inv = (1.0 / s0, 1.0 / s0, 1.0 / s0)
        elif typ == ELLIPSOID:
            inv = (1.0 / s0, 1.0 / s1, 1.0 / s2)
        else:
            inv = (1.0, 1.0, 1.0)
        for i in range(3):
            for j in range(3):
                mloc[i, j] = q[j, i] * inv[i]
        if front:  # rays start on the plane through the geom's centre, parallel to the image
            tc, xc, yc = pc[2], pc[0] / pc[2], pc[1] / pc[2]
            ob[:] = 0.0
        else:  # the geom reaches behind the camera, so it has no projected centre: rays start at the camera
            tc, xc, yc = 0.0, 0.0, 0.0
            for i in range(3):
                ob[i] = -(q[0, i] * pc[0] + q[1, i] * pc[1] + q[2, i] * pc[2]) * inv[i]
        _primitive(typ, np.float32(s0), np.float32(s1), np.float32(s2), mloc, np.float32(xc), np.float32(yc),
                   np.float32(tc), ob, front, mode, gpart[g], rects, n_rects, c, xn, yn, dest, depth, parts)
    if grouped:
        _group_counts(b, c, planes, (lo_v, hi_v, lo_u, hi_u), target, target_box, weights, target_area, counts,
                      weighted, groups)
        return
    if mode == PARTS:
        out_parts[b, c] = parts
        return
    area, inter = 0, 0
    wsum = 0.0
    # no target (plain silhouettes) or no weights: those arrays are placeholders and must not be read
    use_t = target.shape[1] == height and target.shape[2] == width
    use_w = use_t and weights.shape[0] > 0
    cc = uintp(c)
    for vs in range(lo_v, hi_v + 1):
        v = uintp(vs)
        for u in range(uintp(lo_u), uintp(hi_u + 1)):
            area += mask[v, u]
        if use_t:
            for u in range(uintp(lo_u), uintp(hi_u + 1)):
                inter += mask[v, u] & target[cc, v, u]
        if use_w:
            for u in range(uintp(lo_u), uintp(hi_u + 1)):
                wsum += mask[v, u] * weights[cc, v, u]
    counts[b, c, 0] = area
    counts[b, c, 1] = inter
    weighted[b, c] = wsum
    if mode == MASK:
        images[b, c] = mask


@njit(cache=True, nogil=True)
def render_units(first, last, gpos, gmat, gtype, gpar, gpart, gmesh, mesh_vert, mesh_face, cam_r, cam_t, cam_lin, xn,
                 yn, tiles, mode, target, weights, counts, weighted, images, parts, geom_group, target_box, target_area,
                 groups):
    """The (pose, camera) units ``first`` to ``last - 1`` of a batch (unit ``k`` is pose ``k // C``, camera
    ``k % C``), without the GIL, so that several Python threads can each draw a share of one batch.

    Geoms: ``gpos (B, G, 3)``, ``gmat (B, G, 3, 3)`` world frames, ``gtype (G,)``, ``gpar (G, 9)`` (size,
    box centre, box half-size in the geom frame), ``gpart (G,)``, ``gmesh (G, 4)`` (vertex address and
    count, face address and count) into ``mesh_vert`` and ``mesh_face``. Cameras: ``cam_r (C, 3, 3)``,
    ``cam_t (C, 3)`` world -> camera, ``cam_lin (C, 5)`` (fx, fy, cx, cy, 1 if pinhole without
    distortion), per-pixel normalised coordinates ``xn``, ``yn`` ``(C, H, W)`` and tile bounds ``tiles``.
    Outputs by ``mode``, each unit writing only its own entries: ``counts (B, C, 2)`` (model pixels,
    model-and-target pixels) and ``weighted (B, C)`` (sum of ``weights`` over model pixels; ``weights``
    may be empty), ``images (B, C, H, W)`` for MASK, ``parts (B, C, H, W)`` for PARTS, and for GROUPS
    the counts plus ``groups (B * C, G + 1)`` (see :func:`_group_counts`) from ``geom_group (G_geoms,)`` (each
    geom's group, ``G`` for none), the target's pixel box ``target_box (C, 4)`` (first and last row, first and
    last column; empty when first > last) and its pixels per camera ``target_area (C,)``.
    """
    n_cam = cam_r.shape[0]
    for k in range(first, last):
        _unit(k // n_cam, k % n_cam, gpos, gmat, gtype, gpar, gpart, gmesh, mesh_vert, mesh_face, cam_r, cam_t,
              cam_lin, xn, yn, tiles, mode, target, weights, counts, weighted, images, parts, geom_group, target_box,
              target_area, groups)
