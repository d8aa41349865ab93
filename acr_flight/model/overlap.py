"""The overlap omega of eq. 11, exactly, by Green's theorem over the agents' coverage circles."""

from __future__ import annotations

import numpy as np

from acr_flight.model.geometry import agent_pairs, others_index
from acr_flight.model.params import MdpParams


def _edge_lengths(along: np.ndarray, across: np.ndarray, r: np.ndarray, at, length) -> list[np.ndarray]:
    """Lengths of the map edge {across = at, 0 <= along <= length} inside >= 1 and >= 2 circles (B,),
    for circles (M, B).

    Each circle cuts the edge in one chord [lo, hi]. Walking along the edge, the count of chords
    rises at each lo and falls at each hi, so the length covered >= k is the sum over these end
    points of ``along`` times (whether the count just before reaches k - whether the count just
    after does). Ordered by value, ties by slot, the count just after an end point is the number
    of lo minus the number of hi at or before it: one comparison of all pairs, no sort. Tied end
    points share their value, so their order among themselves does not change the sum.
    """
    m = r.shape[0]
    half = np.sqrt(np.maximum(r * r - (at - across) ** 2, 0))  # 0 where the circle does not reach the edge
    ends = np.concatenate([along - half, along + half])  # (2M, B): the lo, then the hi
    np.clip(ends, 0, length, out=ends)
    slot_bits = (2 * m - 1).bit_length()
    key = np.multiply(ends, 2 ** (30 - slot_bits) / length).astype(np.int32)  # to ~1e-7 of the edge
    key <<= slot_bits
    key |= np.arange(2 * m, dtype=np.int32)[:, None]
    upto = (key[:, None] <= key[None]).view(np.int8)  # (2M, 2M, B): end point e' at or before e
    cnt = np.int8 if m < 127 else np.int16
    after = upto[:m].sum(0, dtype=cnt)
    after -= upto[m:].sum(0, dtype=cnt)
    before = after - np.repeat(np.array([1, -1], cnt), m)[:, None]
    return [(ends * ((before >= k).view(np.int8) - (after >= k).view(np.int8))).sum(0) for k in (1, 2)]


def overlap_fraction(p: MdpParams, xy: np.ndarray, radius: np.ndarray, alive: np.ndarray) -> np.ndarray:
    """omega = 1 - area(covered by exactly one agent) / area(union), clipped to the map (eq. 11).

    Exact, by Green's theorem: the area of {covered by >= k circles} inside the
    map is the integral of x dy along its boundary, which is made of the arcs of
    circle m lying inside exactly k-1 other circles, and of the map's edges where
    the count reaches k (with the origin at the south-west corner only the east
    edge, x = w, contributes). Each circle is cut at its crossings
    with the others and with the nearer map lines, and each piece's count of other
    circles is a running sum over the sorted cuts. Arrays are laid out batch last,
    so every operation runs over B contiguous values. Worlds where no two
    live circles overlap have nothing covered twice, so omega = 0 there without
    the arcs. Returns (B,) float32; 0 where no live agent covers anything.
    """
    f = np.float32
    cx = np.ascontiguousarray(xy[..., 0].T, dtype=f)  # (M, B)
    cy = np.ascontiguousarray(xy[..., 1].T, dtype=f)
    r = np.ascontiguousarray((radius * alive).T, dtype=f)
    i, j = agent_pairs(cx.shape[0])
    gap_x, gap_y, reach = cx[i] - cx[j], cy[i] - cy[j], r[i] + r[j]
    overlaps = ((gap_x * gap_x + gap_y * gap_y < reach * reach) & (r[i] > 0) & (r[j] > 0)).any(0)
    if overlaps.all():
        return _overlap_exact(f(p.width_m), f(p.height_m), cx, cy, r)
    omega = np.zeros(cx.shape[1], f)
    rows = np.flatnonzero(overlaps)
    if rows.size:  # take, not cx[:, rows], which would come back column-major
        omega[rows] = _overlap_exact(f(p.width_m), f(p.height_m), *(v.take(rows, 1) for v in (cx, cy, r)))
    return omega


def _overlap_exact(w, h, cx: np.ndarray, cy: np.ndarray, r: np.ndarray) -> np.ndarray:
    """omega of ``overlap_fraction`` by Green's theorem, for circles (M, B) float32, batch last.

    Circle m's boundary is cut by the arcs where it lies inside another circle (weight 1)
    and beyond a map line (weight 4), each an angle centre +- a half-width. Every arc adds
    its weight at its start and removes it at its end, so the count of the piece just
    before a cut point is the count at angle 0 plus the weights of the cut points before
    it. Pieces with count 0 bound {covered by >= 1}, count 1 {covered by >= 2}; any piece
    beyond the map counts >= 4. Per-pair arrays are (M-1, M, B), cut points (C, M, B).
    """
    f = np.float32
    m, bsz = cx.shape
    j = m - 1
    a = j + 2  # arcs per circle: one per other circle, then the vertical and the horizontal map line
    two_pi, pi = f(2 * np.pi), f(np.pi)
    idx = others_index(m).T  # (M-1, M)
    dx, dy, ro = cx[idx] - cx, cy[idx] - cy, r[idx]  # from circle m to its j-th other circle
    d2 = dx * dx + dy * dy
    d = np.sqrt(d2)
    live = (r > 0) & (ro > 0)
    # Circles within 1 cm of touching (outside or inside) are taken to touch exactly: the
    # area this moves is negligible, and no arc comes within rounding of the whole circle,
    # where its two ends could meet and turn it into an empty arc.
    eps = f(0.01)
    crosses = live & (d > np.abs(r - ro) + eps) & (d < r + ro - eps)
    coincident = d + np.abs(r - ro) <= eps  # each inside the other: the lower index covers
    lower = (idx < np.arange(m))[..., None]
    contained = live & ~crosses & ((coincident & lower) | (~coincident & (d <= ro - r + eps)))
    centre, half = np.empty((2, a, m, bsz), f)
    # Circle m's points at phi +- gamma lie on the other circle (law of cosines). Where
    # the circles do not cross, cos gamma is made 1: the arc has no width, and where it lies
    # does not matter. (Selections here are arithmetic with the masks: np.where branches on
    # every element, and on masks this random it runs ~20x slower.)
    cos_gamma = (d2 + r * r - ro * ro) / (2 * r * d + ~crosses)
    cos_gamma *= crosses
    cos_gamma += ~crosses
    np.arccos(np.clip(cos_gamma, -1, 1, out=cos_gamma), out=half[:j])
    np.arctan2(dy, dx, out=centre[:j])
    centre[:j] += two_pi * (centre[:j] < 0)  # into [0, 2 pi) like the lines': starts in [-pi, 2 pi), ends in [0, 3 pi)
    # Beyond the nearer vertical and horizontal map lines (R < half the map, so a circle
    # meets at most one of each pair): arcs round 0 or pi, and pi/2 or 3 pi/2.
    c, size = np.stack([cx, cy]), np.array([w, h], f)[:, None, None]  # the vertical line, then the horizontal
    upper = c >= size / 2  # the east or north line is the nearer
    ratio = np.minimum(c, size - c)
    ratio /= np.maximum(r, f(1e-30))  # a dead circle (r = 0): clipped to 1 below, an arc of no width
    np.arccos(np.clip(ratio, 0, 1, out=ratio), out=half[j:])
    np.multiply(upper, np.array([0, pi / 2], f)[:, None, None], out=centre[j:])  # east 0, north pi / 2,
    centre[j:] += ~upper * np.array([pi, 3 * pi / 2], f)[:, None, None]  # else west pi, south 3 pi / 2
    weight = np.array([1] * j + [4, 4], np.int8)
    t = np.empty((2 * a, m, bsz), f)  # starts, then ends
    np.subtract(centre, half, out=t[:a])
    np.add(centre, half, out=t[a:])
    t[:a] += two_pi * (t[:a] < 0)  # into [0, 2 pi), with -0.0 made +0.0
    t[a:] -= two_pi * (t[a:] >= two_pi)
    through_0 = t[:a] > t[a:]  # the arc runs from its start over 2 pi = 0 to its end
    # A piece's count is at most M - 1 (each other circle once, by its arc or by containing it) + 8
    # (both lines). Only counts 0 and 1 are asked for, so int8's wrap-around is harmless until a
    # count can reach 256, past 248 circles.
    cnt = np.int8 if m + 7 < 256 else np.int16
    count0 = (through_0.view(np.int8) * weight[:, None, None]).sum(0, dtype=cnt)
    count0 += contained.view(np.int8).sum(0, dtype=cnt)
    # Order the cut points by angle, then slot: an int32 key of the angle quantized to
    # ~1e-7 rad (finer than float32 holds it near 2 pi) with the slot in the low bits.
    # Pieces between points of equal key have no length, so any strict order among them
    # gives the same area.
    slot_bits = (2 * a - 1).bit_length()
    key = np.multiply(t, f(2 ** (30 - slot_bits) / (2 * np.pi))).astype(np.int32)
    key <<= slot_bits
    key |= np.arange(2 * a, dtype=np.int32)[:, None, None]
    earlier = (key[:, None] < key[None]).view(np.int8)  # (C, C, M, B): cut c' comes before cut c
    before = earlier[:j].sum(0, dtype=cnt)  # count just before each cut
    before -= earlier[a : a + j].sum(0, dtype=cnt)
    lines = earlier[j:a].sum(0, dtype=cnt)
    lines -= earlier[a + j :].sum(0, dtype=cnt)
    lines *= 4  # not <<= 2: numpy shifts int8 without SIMD, ~15x slower than a multiply
    before += lines
    before += count0
    after = before + np.concatenate([weight, -weight])[:, None, None]
    # Area = integral of x dy round the boundary. On circle m, x = cx + r cos(t) and
    # dy = r cos(t) dt, so G(t) = r cx sin t + r^2 / 2 (t + sin t cos t) is its integral from 0.
    # Over the pieces in order that is the sum over cut points of G(t) times (whether the piece
    # before it counts - whether the piece after it does), plus pi r^2 = G(2 pi) if the piece
    # through angle 0 counts.
    sin_t = np.sin(t)
    g = sin_t * np.cos(t)
    g += t
    g *= 0.5 * r
    g += cx * sin_t
    g *= r
    whole = pi * r * r
    # Along the map's edges only x = w adds to the integral (dy = 0 on the top and bottom,
    # x = 0 on the left), by w times the length of it covered.
    right = _edge_lengths(cy, cx, r, w, h)
    area_ge = []
    for k in (1, 2):
        ends = (before == k - 1).view(np.int8) - (after == k - 1).view(np.int8)
        area_ge.append((g * ends).sum((0, 1)) + (whole * (count0 == k - 1)).sum(0) + w * right[k - 1])
    union, exactly_one = area_ge[0], area_ge[0] - area_ge[1]
    ok = union > 1e-6
    return (np.clip(1 - exactly_one / (union + ~ok), 0, 1) * ok).astype(f)
