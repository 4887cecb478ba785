"""Lateral-view bird photo -> normalised upper-beak contour (paper: "Bionic Design", eq. 1).

Pipeline (the rules of docs/beakfit.md "Contour extraction", each tested on synthetic photos):

1. **Silhouette.** Greyscale, Gaussian blur σ = 1.2 px, Otsu threshold. The foreground is the class that
   occupies less of the image border. Keep the largest connected component (holes such as the eye
   highlight are ignored because only its outer contour is used). No morphological opening: it would
   erase the 1-3 px beak tip.
2. **Edges.** Canny runs on the silhouette (its edge pixels coincide with the mask boundary; the
   fraction within 1 px of a Canny pixel is logged as ``edge_support``). The *ordered* coordinates come
   from ``findContours(RETR_EXTERNAL, CHAIN_APPROX_NONE)``: a Canny chain is open where the neck leaves
   the frame and breaks at a thin tip, so it cannot be walked from tip to base.
3. **Head centre** C: the maximum of the distance transform with the image border counted as background
   (otherwise a neck running off the frame drags C into a corner).
4. **Tip**: the contour point farthest from C among *sharp convex* points (interior angle < 105° over
   ±0.15·R_head of arc) that are not on the image border.
5. **Upper edge**: of the two branches leaving the tip, the one on the image-up side of the tip -> C line
   (so |roll| must stay below about 65°; a near-vertical beak is ambiguous and rejected).
6. **Base rule** (the end of the upper beak): walking the upper branch from 25 % of |tip - C| up to the
   crown (the point farthest dorsally from the tip -> C line), take the strongest *concave* turn: the
   turning angle between chords spanning ±4 % of |tip - C| of arc. It must exceed 12°, otherwise there
   is no base. This is the culmen/forehead junction, the "minima rule" of part segmentation; the
   hump-and-dip of S2-S4 is a much shallower turn spread over a long arc and never wins.
7. **Sub-pixel edge**: each point of the upper edge and of an equally long piece of the lower edge
   moves along its normal to where the blurred image crosses the local mid-level between beak and
   background.
8. **Axis**: principal axis (PCA) of the upper edge together with the equally long lower piece,
   oriented tip -> head, dorsal = +v. PCA of the upper edge alone tilts the frame by 8-15° and gives the
   wrong y* range (research §2.2); for a beak whose lower edge mirrors the upper this is the symmetry axis.
9. **Tip repair**: the last few per cent of a beak are a line thinner than the blur, which Otsu cuts off
   and which shifts every x*. Along the axis beyond the Otsu tip, the centreline darkness of a thin wedge
   proportional to its width, a·z + b·z² (z = s - s_tip) blurred by the optics (closed forms with Φ, φ),
   plus an offset; fitting it gives the true tip s_tip.
10. **Resampling and eq. 1**: ``n_points`` points equally spaced in arc length from tip to base, aligned so
    the tip is at the origin and the axis is horizontal, then x* = (x - x_min)/(x_max - x_min),
    y* = y/(y_max - y_min).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy import ndimage
from scipy.optimize import least_squares
from scipy.special import ndtr

from beakfit.formats import Contour
from beakplanter.errors import InputError

log = logging.getLogger(__name__)

BLUR_SIGMA = 1.2
TIP_MAX_ANGLE_DEG = 105.0
BASE_MIN_TURN_DEG = 12.0
BASE_WEAK_TURN_DEG = 25.0
BORDER_PX = 2.0
#: upper bound of the z² term of the tip model (per px). 0, a linear wedge, is the default: with the z² term
#: free the median tip error drops from 0.2-1.6 px to ±0.3 px but outliers reach 8 px (docs/beakfit.md)
TIP_MAX_CURVATURE = 0.0


@dataclass
class Extraction:
    """What :func:`extract` found; pixel coordinates are in the input image (x right, y down)."""

    contour: Contour
    tip_px: np.ndarray
    base_px: np.ndarray
    axis: np.ndarray
    dorsal: np.ndarray
    head_centre_px: np.ndarray
    head_radius_px: float
    threshold: float
    outline_px: np.ndarray
    upper_px: np.ndarray
    lower_px: np.ndarray
    warnings: list[str] = field(default_factory=list)
    diagnostics: dict = field(default_factory=dict)


def _fail(where: str, msg: str):
    raise InputError(f"{where}: {msg}")


def _arclen(p: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])


def resample(p: np.ndarray, n: int | None = None, step: float | None = None) -> np.ndarray:
    """Points equally spaced in arc length along the polyline ``p`` (n points, or spacing ``step``)."""
    s = _arclen(p)
    keep = np.concatenate([[True], np.diff(s) > 1e-12])
    p, s = p[keep], s[keep]
    if n is None:
        n = max(int(round(s[-1] / step)) + 1, 2)
    t = np.linspace(0.0, s[-1], n)
    return np.column_stack([np.interp(t, s, p[:, 0]), np.interp(t, s, p[:, 1])])


def _silhouette(gray: np.ndarray, where: str):
    blur = cv2.GaussianBlur(gray, (0, 0), BLUR_SIGMA)
    t, binary = cv2.threshold(blur, 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU)
    border = np.concatenate([binary[0], binary[-1], binary[:, 0], binary[:, -1]])
    dark_fg = np.mean(border > 0) > 0.5
    fg = (binary == 0) if dark_fg else (binary > 0)
    vals = blur.astype(np.float32)
    a, b = vals[fg], vals[~fg]
    if a.size == 0 or b.size == 0:
        _fail(where, "no object found (the image is uniform); use a photo with the bird against a plain background")
    within = math.sqrt((a.var() * a.size + b.var() * b.size) / vals.size)
    separation = abs(float(a.mean()) - float(b.mean())) / max(within, 1e-6)
    if separation < 4.0:
        _fail(where, f"no object found (foreground/background separation {separation:.1f} < 4 after Otsu); "
                     f"use a photo where the bird stands out from the background")
    n, labels, stats, _ = cv2.connectedComponentsWithStats(fg.astype(np.uint8), connectivity=8)
    if n < 2:
        _fail(where, "no object found after thresholding; check the photo")
    areas = stats[1:, cv2.CC_STAT_AREA]
    order = np.argsort(-areas)
    big = int(order[0]) + 1
    if areas[order[0]] < 0.002 * gray.size:
        _fail(where, f"no object found (largest dark region is {areas[order[0]]} px); the bird is too small")
    if len(order) > 1 and areas[order[1]] >= 0.3 * areas[order[0]]:
        _fail(where, f"more than one candidate beak (two objects of {areas[order[0]]} and {areas[order[1]]} px); "
                     f"crop the photo to one bird")
    mask = (labels == big).astype(np.uint8)
    return blur, float(t), mask, dark_fg


def _turn(p: np.ndarray, i: np.ndarray, k: int) -> np.ndarray:
    """Signed turning angle at indices ``i`` of closed polyline ``p`` between chords of ±k points."""
    n = len(p)
    a = p[(i - k) % n]
    b = p[i % n]
    c = p[(i + k) % n]
    u, v = b - a, c - b
    cross = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    dot = (u * v).sum(axis=1)
    return np.arctan2(cross, dot)


def _refine(points: np.ndarray, blur: np.ndarray, level: float, mask: np.ndarray,
            dark_fg: bool) -> tuple[np.ndarray, np.ndarray]:
    """Move each point along its outward normal to where ``blur`` crosses ``level`` (sub-pixel edge).

    Returns the moved points and the grey-level slope across the edge at each crossing (NaN where none).
    """
    if len(points) < 5:
        return points, np.full(len(points), np.nan)
    tang = np.gradient(ndimage.gaussian_filter1d(points, 2.0, axis=0, mode="nearest"), axis=0)
    tang /= np.maximum(np.linalg.norm(tang, axis=1, keepdims=True), 1e-9)
    normal = np.column_stack([tang[:, 1], -tang[:, 0]])
    probe = points + 1.5 * normal
    inside = ndimage.map_coordinates(mask.astype(np.float32), [probe[:, 1], probe[:, 0]], order=1, mode="nearest")
    normal[inside > 0.5] *= -1  # outward
    ts = np.arange(-3.0, 3.01, 0.25)
    q = points[:, None, :] + ts[None, :, None] * normal[:, None, :]
    prof = ndimage.map_coordinates(blur, [q[..., 1].ravel(), q[..., 0].ravel()], order=1, mode="nearest")
    prof = prof.reshape(len(points), len(ts)) - level
    if not dark_fg:
        prof = -prof
    # inside (t<0) is darker than the level, outside brighter: find the crossing nearest t = 0
    offs = np.full(len(points), np.nan)
    slopes = np.full(len(points), np.nan)
    sign = prof > 0
    for j in range(len(points)):
        idx = np.nonzero(sign[j, 1:] & ~sign[j, :-1])[0]
        if idx.size:
            k = idx[np.argmin(np.abs(ts[idx] + 0.125))]
            f0, f1 = prof[j, k], prof[j, k + 1]
            offs[j] = ts[k] + 0.25 * (-f0) / (f1 - f0) if f1 != f0 else ts[k]
            slopes[j] = (f1 - f0) / 0.25
    good = np.isfinite(offs)
    if good.sum() < 3:
        return points, slopes
    offs[~good] = 0.0
    w = ndimage.gaussian_filter1d(good.astype(float), 1.5, mode="nearest")
    offs = ndimage.gaussian_filter1d(offs, 1.5, mode="nearest") / np.maximum(w, 1e-6)
    offs[~good] = 0.0
    return points + offs[:, None] * normal, slopes


def _ramp(s, a, b, s_tip, sig, d0):
    """Gaussian-blurred width profile a·z + b·z² (z = s - s_tip >= 0, zero beyond the tip), plus an offset."""
    z = s - s_tip
    cdf, pdf = ndtr(z / sig), np.exp(-0.5 * (z / sig) ** 2) / math.sqrt(2 * math.pi)
    r1 = z * cdf + sig * pdf
    r2 = (z**2 + sig**2) * cdf + z * sig * pdf
    return a * r1 + b * r2 + d0


def _tip_model(blur, tip0, axis, dorsal, level_in, level_out, dark_fg, reach, sigma):
    """Fit the blurred-wedge darkness profile along the axis beyond the Otsu tip; returns (shift_px, info).

    ``reach`` (px) is how far beyond the Otsu tip the true tip may lie.
    """
    contrast = (level_out - level_in) if dark_fg else (level_in - level_out)
    s = np.arange(-reach, 25.01, 0.25)

    def line(off):
        q = tip0[None, :] + s[:, None] * axis[None, :] + off * dorsal[None, :]
        return ndimage.map_coordinates(blur, [q[:, 1], q[:, 0]], order=1, mode="nearest")

    prof = (line(-1.0) + line(0.0) + line(1.0)) / 3
    # local background beside the thin tip, so texture and gradients along the profile cancel
    bg = 0.5 * (line(-9.0) + line(9.0))
    d = (bg - prof) if dark_fg else (prof - bg)
    d = d / max(abs(contrast), 1e-6)
    inside = np.nonzero((d > 0.4) & (s > -5))[0]
    stop = inside[0] if inside.size else len(s) - 1
    sel = slice(0, max(stop, 12))
    ss, dd = s[sel], d[sel]
    if ss.size < 12:
        return 0.0, {"tip_fit": "too short"}
    # the blur comes from the beak's straight edges: left free, it trades against the tip position
    lo_sig, hi_sig = 0.8 * sigma, 1.25 * sigma
    try:
        r = least_squares(lambda p: _ramp(ss, *p) - dd, x0=[0.05, 0.0, float(ss[-1]) - 6.0, sigma, 0.0],
                          bounds=([1e-4, 0.0, -reach, lo_sig, -0.1],
                                  [2.0, TIP_MAX_CURVATURE + 1e-12, float(ss[-1]), hi_sig, 0.1]))
    except ValueError:
        return 0.0, {"tip_fit": "failed"}
    a, b, s_tip, sig, d0 = r.x
    info = {"tip_fit": "ok", "tip_slope": float(a), "tip_curvature": float(b), "tip_sigma": float(sig),
            "tip_offset": float(d0), "tip_rms": float(np.sqrt(np.mean(r.fun**2)))}
    if not r.success or s_tip <= -reach + 0.5:
        info["tip_fit"] = "no convergence"
        return 0.0, info
    return float(s_tip), info


def _thin_tip(blur, tip, axis, dorsal, level_in, level_out, dark_fg, u_max, thick=5.0):
    """Upper edge near the tip, where the beak is thinner than the blur and no edge crossing is reliable.

    Blur preserves the integral of darkness, so the beak's full width at u is the darkness integrated
    across the axis divided by the beak/background contrast, whatever the blur. The upper edge there is
    taken as half that width (the beak is assumed symmetric over this short, thin stretch). Returns (u, v)
    points up to where the width first reaches ``thick`` px, or None.
    """
    contrast = (level_out - level_in) if dark_fg else (level_in - level_out)
    if contrast <= 0 or u_max < 4:
        return None
    us = np.arange(0.0, u_max, 1.0)
    t = np.arange(-10.0, 10.01, 0.25)
    q = tip[None, None, :] + us[:, None, None] * axis + t[None, :, None] * dorsal
    prof = ndimage.map_coordinates(blur, [q[..., 1].ravel(), q[..., 0].ravel()], order=1,
                                   mode="nearest").reshape(len(us), len(t))
    bg = np.median(prof[:, np.abs(t) > 7.5], axis=1)
    d = ((bg[:, None] - prof) if dark_fg else (prof - bg[:, None])) / contrast
    width = d.sum(axis=1) * 0.25
    ok = width >= thick
    run3 = ok[:-2] & ok[1:-1] & ok[2:]
    if not run3.any():
        return None
    i = int(np.argmax(run3))
    if i < 2:
        return None
    wv = np.maximum(ndimage.gaussian_filter1d(width[: i + 1], 1.0, mode="nearest"), 0.0)
    return np.column_stack([us[: i + 1], wv / 2])


def extract(image: np.ndarray, n_points: int = 100, *, where: str = "image", downscale: float = 1.0,
            subpixel: bool = True, tip_repair: bool = True) -> Extraction:
    """Extract, align and normalise the upper-beak edge of ``image`` (BGR or greyscale uint8)."""
    if image is None or image.ndim not in (2, 3) or min(image.shape[:2]) < 16:
        _fail(where, "not a readable image of at least 16x16 pixels")
    if n_points < 8:
        raise ValueError("n_points must be >= 8")
    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    full_h, full_w = gray.shape
    if downscale > 1.0:
        gray = cv2.resize(gray, (max(int(round(full_w / downscale)), 16), max(int(round(full_h / downscale)), 16)),
                          interpolation=cv2.INTER_AREA)
    sx, sy = full_w / gray.shape[1], full_h / gray.shape[0]
    h, w = gray.shape
    _, otsu_t, mask, dark_fg = _silhouette(gray, where)
    blur = cv2.GaussianBlur(gray.astype(np.float32), (0, 0), BLUR_SIGMA)

    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    outline = max(contours, key=len)[:, 0, :].astype(float)
    n = len(outline)
    edges = cv2.Canny(mask * 255, 50, 150)
    near = cv2.dilate(edges, np.ones((3, 3), np.uint8)) > 0
    oi = outline.astype(int)
    edge_support = float(np.mean(near[oi[:, 1], oi[:, 0]]))

    inner = mask.copy()
    inner[0, :] = inner[-1, :] = inner[:, 0] = inner[:, -1] = 0
    dt = cv2.distanceTransform(inner, cv2.DIST_L2, 5)
    cy, cx = np.unravel_index(int(np.argmax(dt)), dt.shape)
    centre = np.array([cx, cy], float)
    r_head = float(dt[cy, cx])
    if r_head < 3:
        _fail(where, "no object found (the silhouette has no head-sized blob); check the photo")

    # --- tip: the farthest sharp convex point that is not on the border
    step = float(np.mean(np.hypot(*np.diff(outline, axis=0).T)))
    k_tip = max(3, int(round(0.15 * r_head / step)))
    idx = np.arange(n)
    a = outline[(idx - k_tip) % n] - outline
    b = outline[(idx + k_tip) % n] - outline
    ang = np.degrees(np.arccos(np.clip((a * b).sum(1) / np.maximum(np.linalg.norm(a, axis=1)
                                                                   * np.linalg.norm(b, axis=1), 1e-9), -1, 1)))
    mid = 0.5 * (outline[(idx - k_tip) % n] + outline[(idx + k_tip) % n])
    mi = np.clip(np.round(mid).astype(int), 0, [w - 1, h - 1])
    convex = mask[mi[:, 1], mi[:, 0]] > 0
    # a thin object leaving the frame (twig, neck) folds back along the border: sharp within k_tip of it
    bm = k_tip * step + 2
    on_border = (outline[:, 0] <= bm) | (outline[:, 1] <= bm) | (outline[:, 0] >= w - 1 - bm) \
        | (outline[:, 1] >= h - 1 - bm)
    dist_c = np.linalg.norm(outline - centre, axis=1)
    sharp = (ang < TIP_MAX_ANGLE_DEG) & convex & ~on_border & (dist_c > 1.2 * r_head)
    if not sharp.any():
        if np.any((ang < TIP_MAX_ANGLE_DEG) & convex & on_border & (dist_c > 1.2 * r_head)):
            _fail(where, "beak touches the image border (no sharp tip inside the frame); use a photo with the "
                         "whole beak inside the frame")
        _fail(where, "no beak found (no sharp convex point on the silhouette); use a lateral view with the beak "
                     "clear of the background")
    i_tip = int(np.argmax(np.where(sharp, dist_c, -1.0)))
    tip_d = dist_c[i_tip]
    # another sharp tip almost as far from the head, far from this one: two beaks (or a beak-like twig)
    rivals = sharp & (dist_c > 0.85 * tip_d) & (np.linalg.norm(outline - outline[i_tip], axis=1) > 1.5 * r_head)
    if rivals.any():
        j = int(np.argmax(np.where(rivals, dist_c, -1.0)))
        _fail(where, f"more than one candidate beak (sharp tips at ({outline[i_tip][0]:.0f}, {outline[i_tip][1]:.0f}) "
                     f"and ({outline[j][0]:.0f}, {outline[j][1]:.0f})); crop the photo to one beak")

    # --- upper branch: the one on the image-up side of the tip -> C line
    tip = outline[i_tip]
    d_tc = centre - tip
    tc_len = float(np.linalg.norm(d_tc))
    e_tc = d_tc / tc_len
    up = np.array([e_tc[1], -e_tc[0]])
    if up[1] > 0:
        up = -up
    if abs(up[1]) < 0.42:  # |roll| > ~65°: cannot tell the upper mandible from the lower
        _fail(where, "beak is nearly vertical in the photo (roll > 65°); rotate the photo so the beak is "
                     "roughly horizontal")
    # arc lengths on a lightly smoothed outline: the 8-connected chain overstates slanted lengths by up
    # to 8 %, differently for the upper and lower edges, which would bias the "equally long" lower piece
    smooth = ndimage.gaussian_filter1d(outline, 1.5, axis=0, mode="wrap")
    fwd = smooth[(i_tip + np.arange(n)) % n]
    bwd = smooth[(i_tip - np.arange(n)) % n]
    s_f, s_b = _arclen(fwd), _arclen(bwd)

    def side(branch, s):
        j = int(np.searchsorted(s, 0.3 * tc_len))
        return float((branch[min(j, len(branch) - 1)] - tip) @ up)

    if side(fwd, s_f) >= side(bwd, s_b):
        upper_all, lower_all, s_up, s_lo, turn_sign = fwd, bwd, s_f, s_b, 1.0
    else:
        upper_all, lower_all, s_up, s_lo, turn_sign = bwd, fwd, s_b, s_f, -1.0

    # --- base: the strongest concave turn between 25 % of |tip-C| and the crown
    limit = int(np.searchsorted(s_up, tc_len + 2.5 * r_head))
    seg = upper_all[:max(limit, 10)]
    dorsal_off = (seg - tip) @ up
    lateral = (seg - tip) @ e_tc
    j_crown = int(np.argmax(np.where(lateral > 0, dorsal_off, -np.inf)))
    k_base = max(2, int(round(0.04 * tc_len / step)))
    j0 = int(np.searchsorted(s_up, 0.25 * tc_len))
    if j_crown - j0 < 3:
        _fail(where, "no base found (the upper edge is too short before the crown); contour too short")
    js = np.arange(j0, j_crown)
    # orientation: the walk turns one way at the convex tip; a concave corner turns the other way
    tip_turn = _turn(np.vstack([lower_all[k_base:0:-1], upper_all[:k_base + 1]]), np.array([k_base]), k_base)[0]
    turns = _turn(upper_all, js, k_base) * -np.sign(tip_turn or turn_sign)
    jb = int(np.argmax(turns))
    base_turn = float(np.degrees(turns[jb]))
    if base_turn < BASE_MIN_TURN_DEG:
        _fail(where, f"no base found (strongest concave turn {base_turn:.0f}° < {BASE_MIN_TURN_DEG:.0f}°); "
                     f"the culmen does not meet the forehead at a corner")
    j_base = int(js[jb])
    # sub-sample the corner with a parabola through the turn peak
    frac = 0.0
    if 0 < jb < len(js) - 1:
        t0, t1, t2 = turns[jb - 1], turns[jb], turns[jb + 1]
        den = t0 - 2 * t1 + t2
        frac = float(np.clip(0.5 * (t0 - t2) / den, -0.5, 0.5)) if den < 0 else 0.0
    s_base = float(np.interp(j_base + frac, np.arange(len(s_up)), s_up))

    if s_base < 30:
        _fail(where, f"contour too short (the upper beak edge is {s_base:.0f} px long at downscale {downscale:g}, "
                     f"need >= 30 px); use a larger photo of the beak or less --downscale")
    upper = resample(np.vstack([upper_all[:j_base + 1],
                                [np.interp(s_base, s_up, upper_all[:, 0]), np.interp(s_base, s_up, upper_all[:, 1])]]),
                     step=1.0)
    j_lo = int(np.searchsorted(s_lo, s_base))
    lower = resample(lower_all[:max(j_lo + 1, 3)], step=1.0)
    for name, pts in (("upper", upper), ("lower", lower)):
        if np.any((pts[:, 0] < BORDER_PX) | (pts[:, 1] < BORDER_PX) | (pts[:, 0] > w - 1 - BORDER_PX)
                  | (pts[:, 1] > h - 1 - BORDER_PX)):
            _fail(where, f"beak touches the image border ({name} edge); use a photo with the whole beak "
                         f"inside the frame")
    if len(upper) < 10:
        _fail(where, f"contour too short ({len(upper)} px from tip to base); use a larger photo of the beak")

    # local beak and background grey levels around the beak, for the sub-pixel level and the tip model
    box = np.vstack([upper, lower])
    x0, y0 = np.maximum(np.floor(box.min(0)).astype(int) - 12, 0)
    x1, y1 = np.minimum(np.ceil(box.max(0)).astype(int) + 12, [w - 1, h - 1])
    sub_m = mask[y0:y1 + 1, x0:x1 + 1]
    sub_b = blur[y0:y1 + 1, x0:x1 + 1]
    ring = (cv2.dilate(sub_m, np.ones((13, 13), np.uint8)) > 0) & ~(cv2.dilate(sub_m, np.ones((7, 7), np.uint8)) > 0)
    core = cv2.erode(sub_m, np.ones((5, 5), np.uint8)) > 0
    level_out = float(np.median(sub_b[ring])) if ring.any() else float(otsu_t)
    level_in = float(np.median(sub_b[core])) if core.any() else float(otsu_t)
    level = 0.5 * (level_in + level_out)

    edge_sigma = 1.5
    if subpixel:
        upper, slopes = _refine(upper, blur, level, mask, dark_fg)
        # the steepest grey-level slope across a straight blurred edge is contrast / (σ·sqrt(2π))
        slopes = slopes[len(upper) // 4: 3 * len(upper) // 4]
        slopes = slopes[np.isfinite(slopes)]
        if slopes.size >= 5:
            edge_sigma = float(np.clip(abs(level_out - level_in) / (math.sqrt(2 * math.pi) * np.median(slopes)),
                                       0.8, 6.0))

    # a lower edge longer than needed; the axis loop trims it to the base's axial position
    lower_more = resample(lower_all[:max(int(np.searchsorted(s_lo, 1.3 * s_base)), 4)], step=1.0)
    if subpixel:
        lower_more = _refine(lower_more, blur, level, mask, dark_fg)[0]
    lower = lower_more[:max(len(lower), 3)]
    for _ in range(3):
        # PCA of the upper edge and the lower edge up to the base's axial position (first pass: equal arc length)
        both = np.vstack([resample(upper, step=1.0), resample(lower, step=1.0)])
        mean = both.mean(axis=0)
        evals, evecs = np.linalg.eigh(np.cov((both - mean).T))
        axis = evecs[:, int(np.argmax(evals))]
        if axis @ (centre - tip) < 0:
            axis = -axis
        u_base = (upper[-1] - upper[0]) @ axis
        u_low = (lower_more - upper[0]) @ axis
        stop = int(np.argmax(u_low >= u_base)) if np.any(u_low >= u_base) else len(lower_more) - 1
        lower = lower_more[:max(stop + 1, 3)]
    dorsal = np.array([-axis[1], axis[0]])
    if ((upper - mean) @ dorsal).mean() < ((lower - mean) @ dorsal).mean():
        dorsal = -dorsal
    # the tip on the axis line, then the blurred-wedge model beyond it
    tip0 = mean + ((upper[0] - mean) @ axis) * axis
    shift, tip_info = (0.0, {"tip_fit": "off"})
    if tip_repair:
        reach = max(30.0, 0.12 * float((upper[-1] - tip0) @ axis))
        shift, tip_info = _tip_model(blur, tip0, axis, dorsal, level_in, level_out, dark_fg, reach, edge_sigma)
    tip_new = tip0 + shift * axis
    uv = np.column_stack([(upper - tip_new) @ axis, (upper - tip_new) @ dorsal])
    u_thin = 0.0
    if tip_repair and subpixel:
        thin_uv = _thin_tip(blur, tip_new, axis, dorsal, level_in, level_out, dark_fg, 0.3 * float(uv[-1, 0]))
        if thin_uv is not None:
            u_thin = float(thin_uv[-1, 0])
            uv = np.vstack([thin_uv, uv[uv[:, 0] > u_thin + 0.5]])
    keep = uv[:, 0] > 1e-6
    uv = np.vstack([[0.0, 0.0], uv[keep]])
    # smoothing rounds the concave base corner towards the forehead, lifting the last 1-3 px; continue the
    # culmen straight over the last few px instead
    u_end = uv[-1, 0]
    near = uv[:, 0] > u_end - 4.0
    ref = (uv[:, 0] > u_end - 14.0) & ~near
    if ref.sum() >= 4 and near.any():
        coef = np.polyfit(uv[ref, 0], uv[ref, 1], 1)
        uv[near, 1] = np.polyval(coef, uv[near, 0])
    pts = resample(uv, n=n_points)
    s_px = _arclen(pts)
    u_px, v_px = pts[:, 0], pts[:, 1]
    xr = u_px.max() - u_px.min()
    yr = v_px.max() - v_px.min()
    if xr <= 0 or yr <= 0:
        _fail(where, "contour too short (the upper edge has no extent along or across the axis)")
    img_pts = tip_new + u_px[:, None] * axis + v_px[:, None] * dorsal
    scale = np.array([sx, sy])

    def full(p):  # working pixels -> input-image pixels (pixel centres at integers)
        return (np.asarray(p) + 0.5) * scale - 0.5

    img_full = full(img_pts)
    contour = Contour(s_px=s_px * sx, x_norm=(u_px - u_px.min()) / xr, y_norm=v_px / yr, u_px=u_px * sx,
                      v_px=v_px * sx, x_px=img_full[:, 0], y_px=img_full[:, 1])

    beak_len = float(u_px.max())
    warnings_: list[str] = []
    if base_turn < BASE_WEAK_TURN_DEG:
        warnings_.append(f"base corner is weak ({base_turn:.0f}°); the base may be misplaced")
    tip_loss = -shift
    if tip_info.get("tip_fit") not in ("ok", "off"):
        warnings_.append(f"tip model {tip_info['tip_fit']}; the tip may be cut off")
    elif tip_loss > 0.06 * beak_len:
        warnings_.append(f"tip was {tip_loss:.0f} px ({100 * tip_loss / beak_len:.0f} % of the beak) thinner than the "
                         f"threshold and had to be extrapolated; the tip may be cut off")
    diagnostics = {
        "otsu_threshold": otsu_t, "edge_level": level, "edge_support": edge_support, "base_turn_deg": base_turn,
        "tip_shift_px": float(tip_loss * sx),
        "edge_sigma_px": edge_sigma, "beak_length_px": beak_len * sx, "head_radius_px": r_head * sx,
        "foreground": "dark" if dark_fg else "light", "thin_tip_px": u_thin * sx, **tip_info,
    }
    log.info("contour: tip (%.1f, %.1f), base (%.1f, %.1f), base turn %.0f°, tip repair %.1f px, edge support %.2f",
             *full(tip_new), *full(img_pts[-1]), base_turn, tip_loss * sx, edge_support)
    return Extraction(contour=contour, tip_px=full(tip_new), base_px=img_full[-1], axis=axis, dorsal=dorsal,
                      head_centre_px=full(centre), head_radius_px=r_head * sx, threshold=otsu_t,
                      outline_px=full(outline), upper_px=full(upper), lower_px=full(lower), warnings=warnings_,
                      diagnostics=diagnostics)


def end_warnings(x: np.ndarray, y: np.ndarray, r2: float) -> list[str]:
    """Warn when a contour looks cut off at the tip or the base, however good R² is.

    A complete upper beak starts flat at the tip (y* ≈ 0 over the first few per cent) and ends at the
    culmen's highest point, where it levels off. A contour that starts steep or ends steep lost an end.
    """
    out = []
    order = np.argsort(x)
    x, y = np.asarray(x)[order], np.asarray(y)[order]
    first = x <= 0.05
    last = x >= 0.9
    if first.sum() >= 2 and np.ptp(y[first]) > 0.06:
        out.append(f"R² {r2:.3f} but the contour rises {np.ptp(y[first]):.2f} within 5 % of the tip: "
                   f"the tip may be cut off")
    if last.sum() >= 2:
        slope = np.polyfit(x[last], y[last], 1)[0]
        if slope > 1.0:
            out.append(f"R² {r2:.3f} but the contour still rises steeply at the base (slope {slope:.1f}): "
                       f"the base may be cut off")
    return out


def draw_overlay(image: np.ndarray, ex: Extraction, fit=None) -> np.ndarray:
    """The photo with the outline (grey), upper edge (green), tip (red), base (blue) and axis (yellow)."""
    img = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image.copy()
    sh = 4

    def P(p):
        return tuple(int(round(v * (1 << sh))) for v in p)

    cv2.polylines(img, [np.round(ex.outline_px * (1 << sh)).astype(np.int32)], True, (160, 160, 160), 1,
                  cv2.LINE_AA, sh)
    cv2.polylines(img, [np.round(ex.lower_px * (1 << sh)).astype(np.int32)], False, (200, 120, 255), 1,
                  cv2.LINE_AA, sh)
    length = float(np.linalg.norm(ex.base_px - ex.tip_px))
    cv2.line(img, P(ex.tip_px - 0.1 * length * ex.axis), P(ex.tip_px + 1.2 * length * ex.axis), (0, 220, 255), 1,
             cv2.LINE_AA, sh)
    for x, y in zip(ex.contour.x_px, ex.contour.y_px, strict=True):
        cv2.circle(img, P((x, y)), 2 << sh, (0, 200, 0), -1, cv2.LINE_AA, sh)
    cv2.circle(img, P(ex.tip_px), 6 << sh, (0, 0, 255), 2, cv2.LINE_AA, sh)
    cv2.circle(img, P(ex.base_px), 6 << sh, (255, 0, 0), 2, cv2.LINE_AA, sh)
    cv2.drawMarker(img, tuple(int(v) for v in ex.head_centre_px), (0, 128, 255), cv2.MARKER_CROSS, 14, 2)
    text = f"tip red, base blue, {ex.contour.n_points} pts"
    if fit is not None and fit:
        text += f", R2 {fit.r2:.4f}, RMSE {fit.rmse:.4f}"
    for wgt in ex.warnings:
        text += " | " + wgt[:60]
    (tw, th), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.6, 1)
    cv2.rectangle(img, (4, 4), (16 + tw, 14 + th), (255, 255, 255), -1)
    cv2.putText(img, text, (10, 9 + th), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    return img
