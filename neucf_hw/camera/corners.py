"""Automatic table corner finding.

1. Coarse: on a downscaled, blurred grey image, Otsu's threshold separates the table from the floor
   (the table is assumed brighter than its surroundings; ``table_brighter=False`` for the opposite);
   the largest contour's convex hull is simplified with approxPolyDP and its four longest sides are
   intersected (so a corner hidden by a ball or the arm is still recovered).
2. Fine: along each edge of that quadrilateral, 48 normal profiles are sampled at full resolution;
   the strongest intensity step in each gives a sub-pixel edge point; a line is fitted to them with
   outlier rejection (balls, shadows or the arm crossing an edge are rejected), and neighbouring
   lines are intersected. Corners are thus found to a fraction of a pixel.

Orientation rule: the table edge whose midpoint is lowest in the image is the bottom edge, and its
right-hand end (larger u) is the bottom-right corner (W origin). This holds while the table is
turned less than 45 degrees in the image; otherwise pass ``quarter_turns``: each step hands the
bottom-right label to the next corner in the order (the one found as bottom-left), and so on.
"""
from __future__ import annotations

import logging

import cv2
import numpy as np

from .errors import TableNotFoundError

log = logging.getLogger(__name__)


def _coarse_quad(gray: np.ndarray, table_brighter: bool) -> np.ndarray:
    h, w = gray.shape
    scale = max(1, int(round(w / 640)))
    small = cv2.resize(gray, (w // scale, h // scale), interpolation=cv2.INTER_AREA)
    small = cv2.GaussianBlur(small, (5, 5), 0)
    flag = cv2.THRESH_BINARY if table_brighter else cv2.THRESH_BINARY_INV
    _, mask = cv2.threshold(small, 0, 255, flag | cv2.THRESH_OTSU)
    k = np.ones((5, 5), np.uint8)
    mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, k)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    if not contours:
        raise TableNotFoundError("no table found: the thresholded image has no region")
    c = max(contours, key=cv2.contourArea)
    area = cv2.contourArea(c)
    if area < 0.02 * small.size:
        raise TableNotFoundError(f"no table found: largest bright region covers only "
                                 f"{100 * area / small.size:.1f}% of the image")
    hull = cv2.convexHull(c)
    peri = cv2.arcLength(hull, True)
    poly = cv2.approxPolyDP(hull, 0.01 * peri, True).reshape(-1, 2).astype(float)
    if len(poly) < 4:
        raise TableNotFoundError("no table found: the largest region is not a quadrilateral")
    # the four longest sides are the table edges; shorter ones cut corners hidden by a ball or arm
    sides = np.linalg.norm(np.roll(poly, -1, axis=0) - poly, axis=1)
    keep = sorted(np.argsort(sides)[-4:])
    lines = [(poly[i], (poly[(i + 1) % len(poly)] - poly[i]) / sides[i]) for i in keep]
    quad = np.array([_intersect(lines[(i - 1) % 4], lines[i]) for i in range(4)])
    q = quad * scale + (scale - 1) / 2.0
    if cv2.contourArea(q.astype(np.float32)) < 0.5 * area * scale * scale:
        raise TableNotFoundError("no table found: quadrilateral does not fit the region")
    return q


def _edge_points(gray_f: np.ndarray, p0: np.ndarray, p1: np.ndarray, half: float) -> np.ndarray:
    e = p1 - p0
    length = float(np.linalg.norm(e))
    e /= length
    n = np.array([-e[1], e[0]])
    ts = np.linspace(0.1, 0.9, 48)
    ss = np.arange(-half, half + 1e-9, 0.5)
    base = p0[None, :] + np.outer(ts * length, e)
    pts = base[:, None, :] + ss[None, :, None] * n[None, None, :]
    prof = cv2.remap(gray_f, pts[..., 0].astype(np.float32), pts[..., 1].astype(np.float32),
                     cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    g = np.abs(np.diff(prof, axis=1))
    i = np.argmax(g, axis=1)
    out = []
    for row, k in enumerate(i):
        if g[row, k] < 8.0 or k == 0 or k == g.shape[1] - 1:
            continue
        a, b, c = g[row, k - 1], g[row, k], g[row, k + 1]
        den = a - 2 * b + c
        off = 0.5 * (a - c) / den if abs(den) > 1e-9 else 0.0
        s = ss[k] + 0.25 + 0.5 * off  # diff k sits between samples k and k+1
        out.append(base[row] + s * n)
    return np.array(out).reshape(-1, 2)


def _fit_line(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Point and unit direction of a line through pts, with two rounds of outlier rejection."""
    keep = pts
    for tol in (3.0, 1.0):
        if len(keep) < 4:
            break
        vx, vy, x0, y0 = cv2.fitLine(keep.astype(np.float32), cv2.DIST_HUBER, 0, 0.01, 0.01).ravel()
        d, p = np.array([vx, vy], float), np.array([x0, y0], float)
        n = np.array([-d[1], d[0]])
        r = np.abs((pts - p) @ n)
        keep = pts[r < tol] if np.count_nonzero(r < tol) >= 4 else keep
    vx, vy, x0, y0 = cv2.fitLine(keep.astype(np.float32), cv2.DIST_L2, 0, 0.01, 0.01).ravel()
    return np.array([x0, y0], float), np.array([vx, vy], float)


def _intersect(l1: tuple[np.ndarray, np.ndarray], l2: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    (p, d), (q, e) = l1, l2
    A = np.column_stack([d, -e])
    t = np.linalg.solve(A, q - p)
    return p + t[0] * d


def order_corners(quad: np.ndarray, quarter_turns: int = 0) -> np.ndarray:
    """Order 4 corners (any cyclic order) as bottom-right, bottom-left, top-left, top-right."""
    q = np.asarray(quad, float).reshape(4, 2)
    # make the cycle clockwise in image coordinates (v down): positive shoelace sum
    area = 0.5 * np.sum(q[:, 0] * np.roll(q[:, 1], -1) - np.roll(q[:, 0], -1) * q[:, 1])
    if area < 0:
        q = q[::-1]
    mids = (q + np.roll(q, -1, axis=0)) / 2.0
    b = int(np.argmax(mids[:, 1]))  # bottom edge: q[b] -> q[b+1]
    # clockwise on screen (v down) runs right -> left along the bottom edge
    a, c = q[b], q[(b + 1) % 4]
    start = b if a[0] >= c[0] else (b + 1) % 4
    if start != b:  # degenerate: bottom edge runs left->right in a clockwise cycle; should not happen
        log.debug("unexpected corner orientation, using the right end of the bottom edge")
    idx = [(start + i) % 4 for i in range(4)]
    ordered = q[idx]
    return np.roll(ordered, -int(quarter_turns), axis=0)


def find_table_corners(image: np.ndarray, *, table_brighter: bool = True, quarter_turns: int = 0,
                       refine: bool = True) -> np.ndarray:
    """4x2 float corners (bottom-right, bottom-left, top-left, top-right) of the table."""
    if image.ndim == 3:
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    else:
        gray = image
    q = _coarse_quad(gray, table_brighter)
    if refine:
        q = refine_corners(gray, q)
    return order_corners(q, quarter_turns)


def refine_corners(image: np.ndarray, approx: np.ndarray, half: float = 12.0) -> np.ndarray:
    """Sub-pixel corners from approximate ones (4x2, in cyclic order, returned in the same order):
    each edge is searched within ``half`` pixels of the line between its approximate corners
    (TableNotFoundError when one shows too little contrast there)."""
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    gf = cv2.GaussianBlur(gray, (0, 0), 1.2).astype(np.float32)
    q = np.asarray(approx, float).reshape(4, 2)
    lines = []
    for i in range(4):
        pts = _edge_points(gf, q[i].copy(), q[(i + 1) % 4].copy(), half=half)
        if len(pts) < 8:
            raise TableNotFoundError(f"table edge {i} has too little contrast to refine")
        lines.append(_fit_line(pts))
    return np.array([_intersect(lines[(i - 1) % 4], lines[i]) for i in range(4)])
