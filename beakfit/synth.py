"""Synthetic lateral-view bird photos with exact ground truth (the embedded data and the test oracle).

The paper's photos are not distributable, so the workflow renders the Table 1 profiles (S1-S4) instead.

Bird frame (u, v): the beak tip is at the origin, u runs along the beak's longitudinal axis towards the
head and v is dorsal. With f the requested Gaussian sum and g(x) = (f(x) - f(0)) / (max_[0,1] f - f(0))
(so the tip closes at v = 0 and the profile peaks at 1):

- upper beak edge  v = H·g(u/L),  lower edge v = -m·H·g(u/L)  for 0 <= u <= L  (m = 1: a mirror-symmetric
  beak, so every sensible "longitudinal axis" is the u axis and the truth is unambiguous);
- head: a disc through the upper base point (L, H·g(1)), centred dorsal of the axis, so the culmen meets
  the forehead at a concave corner: the base of the upper beak;
- a neck band running off the frame, an eye with a highlight, textured feathers, a smooth multi-scale
  background, optional dark clutter blobs and a twig;
- rendered with 4x supersampled coverage, then optical blur, then sensor noise (and optional JPEG).

The truth is the 100-point curve sampled the way the pipeline samples (equal arc length along the
upper edge in pixels, eq. 1 normalisation), which is y* = g(x*), plus the fit of that curve
(``expected_fit``). g != f: removing f(0) and rescaling to max 1 moves the parameters, mostly a by
1/(f_max - f(0)); compare extracted fits with ``expected_fit``, not with Table 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from beakfit import gauss
from beakfit.formats import TABLE1

#: Beak height/length H/L of the four birds (docs/beakfit.md "Embedded data"); other curves use DEFAULT_ASPECT.
ASPECT = {"S1": 0.14, "S2": 0.28, "S3": 0.10, "S4": 0.16}
DEFAULT_ASPECT = 0.18
#: Beak length in pixels at scale 1 in a 1200x800 frame.
BASE_LENGTH_PX = 400.0
SUPERSAMPLE = 4


@dataclass
class SynthSpec:
    """Everything that defines a render; ``None`` fields are drawn from the seed."""

    params: tuple[float, ...]
    name: str = "custom"
    seed: int = 0
    width: int = 1200
    height: int = 800
    aspect: float | None = None
    scale: float | None = None
    roll_deg: float | None = None
    facing: str | None = None  # "left" (tip on the left) or "right"
    noise: float | None = None  # sensor noise s.d. [grey levels of 255]
    blur: float | None = None  # optical blur s.d. [px]
    clutter: int = 0  # number of dark background blobs
    clutter_contrast: float = 1.0  # 1: as dark as the bird; smaller is paler
    twig: bool = False
    jpeg: int | None = None
    mandible: float = 1.0  # lower/upper edge ratio m


@dataclass
class Synth:
    image: np.ndarray  # HxWx3 uint8 BGR
    truth: dict = field(default_factory=dict)


def parse_curve(text: str) -> tuple[str, tuple[float, ...]]:
    """``S1``..``S4`` or a comma list a1,b1,c1,a2,... (a multiple of 3 numbers)."""
    key = text.strip().upper()
    if key in TABLE1:
        return key, TABLE1[key]
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError as exc:
        raise ValueError(f"--curve {text!r}: expected S1..S4 or numbers a1,b1,c1,a2,b2,c2") from exc
    if len(values) == 0 or len(values) % 3:
        raise ValueError(f"--curve {text!r}: need a multiple of 3 numbers (a,b,c per term), got {len(values)}")
    if any(c <= 0 for c in values[2::3]) or any(a < 0 for a in values[0::3]):
        raise ValueError(f"--curve {text!r}: widths c must be > 0 and heights a >= 0")
    return "custom", values


def profile(params, x: np.ndarray) -> tuple[np.ndarray, float, float]:
    """g(x) on [0, 1] and the (f0, fmax) used to normalise it."""
    p = np.asarray(params, dtype=float)
    grid = np.linspace(0.0, 1.0, 4001)
    fg = gauss.model(grid, p)
    f0, fmax = float(fg[0]), float(fg.max())
    if fmax - f0 < 1e-6:
        raise ValueError("the curve does not rise from the tip (max f on [0,1] equals f(0)); not a beak profile")
    return (gauss.model(np.asarray(x, float), p) - f0) / (fmax - f0), f0, fmax


def truth_curve(params, aspect: float, n_points: int = 100) -> tuple[np.ndarray, np.ndarray]:
    """The normalised upper edge sampled as the pipeline samples it: equal arc length in (u, v) pixels."""
    u = np.linspace(0.0, 1.0, 20001)
    g, _, _ = profile(params, u)
    v = aspect * g
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(u), np.diff(v)))])
    t = np.linspace(0, s[-1], n_points)
    uu, vv = np.interp(t, s, u), np.interp(t, s, v)
    return (uu - uu.min()) / (uu.max() - uu.min()), vv / (vv.max() - vv.min())


def _smooth_noise(rng, h, w, scales=((4, 6), (16, 24), (64, 96))):
    out = np.zeros((h, w), np.float32)
    for k, (sh, sw) in enumerate(scales):
        small = rng.normal(0, 1, (sh, sw)).astype(np.float32)
        out += cv2.resize(small, (w, h), interpolation=cv2.INTER_CUBIC) / (k + 1)
    return out / 1.8


def _coverage(polys, h, w, ss=SUPERSAMPLE) -> np.ndarray:
    """Area coverage in [0, 1] of filled polygons given in 1x pixel coordinates (pixel centres at integers)."""
    shift = 4
    big = np.zeros((h * ss, w * ss), np.uint8)
    pts = [np.round(((np.asarray(p, float) * ss) + (ss - 1) / 2) * (1 << shift)).astype(np.int32) for p in polys]
    for p in pts:  # one call per polygon: a single fillPoly call would XOR overlapping polygons
        cv2.fillPoly(big, [p], 255, lineType=cv2.LINE_8, shift=shift)
    return cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32) / 255.0


def _beak_coverage(tip, e_u, e_v, L, Hh, m, xs, g, u_end, h, w, ss=SUPERSAMPLE) -> np.ndarray:
    """Exact point-sampled coverage (ss x ss samples per pixel) of the beak, tested in the bird frame.

    Rasterising the beak polygon would widen it by part of a pixel everywhere, which at a 5-10° tip
    turns into a tip several pixels too long; testing samples against v <= H·g(u/L) has no such bias.
    """
    out = np.zeros((h, w), np.float32)
    corners = np.array([[0, 0], [u_end, 0], [0, 1], [u_end, 1]], float)
    pts = tip + corners[:, :1] * e_u + (corners[:, 1:] * 2 - 1) * Hh * max(1.0, m) * e_v
    x0, y0 = np.maximum(np.floor(pts.min(0)).astype(int) - 2, 0)
    x1, y1 = np.minimum(np.ceil(pts.max(0)).astype(int) + 2, [w - 1, h - 1])
    if x1 <= x0 or y1 <= y0:
        return out
    offs = (np.arange(ss) + 0.5) / ss - 0.5
    gx = (np.arange(x0, x1 + 1)[:, None] + offs[None, :]).ravel()
    gy = (np.arange(y0, y1 + 1)[:, None] + offs[None, :]).ravel()
    px, py = np.meshgrid(gx - tip[0], gy - tip[1])
    u = px * e_u[0] + py * e_u[1]
    v = px * e_v[0] + py * e_v[1]
    top = Hh * np.interp(np.minimum(u, L) / L, xs, g)
    inside = (u >= 0) & (u <= u_end) & (v <= top) & (v >= -m * top)
    cov = inside.reshape(y1 - y0 + 1, ss, x1 - x0 + 1, ss).mean(axis=(1, 3))
    out[y0:y1 + 1, x0:x1 + 1] = cov
    return out


def _disc(cx, cy, r, n=256):
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.column_stack([cx + r * np.cos(t), cy + r * np.sin(t)])


def render(spec: SynthSpec) -> Synth:
    """Render one photo and its ground truth (deterministic in ``spec.seed``)."""
    rng = np.random.default_rng(spec.seed)
    W, H_img = spec.width, spec.height
    aspect = spec.aspect if spec.aspect is not None else ASPECT.get(spec.name, DEFAULT_ASPECT)
    scale = spec.scale if spec.scale is not None else float(rng.uniform(0.7, 1.3))
    roll = spec.roll_deg if spec.roll_deg is not None else float(rng.uniform(-30, 30))
    facing = spec.facing or ("left" if rng.random() < 0.5 else "right")
    noise = spec.noise if spec.noise is not None else float(rng.uniform(2, 8))
    blur = spec.blur if spec.blur is not None else float(rng.uniform(0.6, 1.2))
    m = float(spec.mandible)

    # beak in the bird frame, dense near the tip where the edge is a 1-2 px line
    t = np.linspace(0, 1, 600)
    xs = (1 - np.cos(np.pi * t)) / 2
    g, f0, fmax = profile(spec.params, xs)
    g1 = float(g[-1])

    def geometry(L):
        Hh = aspect * L
        hg1 = Hh * g1
        R = max(0.30 * L, 1.6 * hg1)
        cv_ = 0.25 * hg1
        cu = L + math.sqrt(max(R**2 - (hg1 - cv_) ** 2, 0.0))
        upper = np.column_stack([xs * L, Hh * g])
        lower = np.column_stack([xs * L, -m * Hh * g])
        # the beak ends a little inside the head so its colour boundary sits at the base
        u_low = cu - math.sqrt(max(R**2 - (m * hg1 + cv_) ** 2, 0.0))
        ue = max(L, u_low) + 0.15 * R
        lower = np.vstack([lower, [[ue - 0.15 * R, -m * hg1]]]) if u_low > L else lower
        beak = np.vstack([upper, [[ue, hg1], [ue, -m * hg1]], lower[::-1]])
        head = _disc(cu, cv_, R)
        return Hh, R, cu, cv_, upper, beak, head

    sgn = 1.0 if facing == "left" else -1.0
    cr, sr = math.cos(math.radians(roll)), math.sin(math.radians(roll))
    e_u = np.array([sgn * cr, -sr])  # towards the head, in image (x right, y down) coordinates
    e_v = np.array([-sgn * sr, -cr]) if facing == "left" else np.array([sr, -cr])  # dorsal, image-up at roll 0

    def to_img(p, tip):
        p = np.asarray(p, float)
        return tip + p[:, :1] * e_u + p[:, 1:2] * e_v

    margin = 40.0
    L = scale * BASE_LENGTH_PX
    for _ in range(60):  # shrink until beak and head fit inside the frame
        Hh, R, cu, cv_, upper, beak, head = geometry(L)
        pts = np.vstack([to_img(beak, np.zeros(2)), to_img(head, np.zeros(2))])
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        room = np.array([W, H_img]) - 2 * margin - (hi - lo)
        if np.all(room > 0):
            break
        L *= 0.95
    tip = margin - lo + rng.uniform(0.1, 0.9, 2) * room
    beak_i, head_i, upper_i = to_img(beak, tip), to_img(head, tip), to_img(upper, tip)
    head_c = to_img(np.array([[cu, cv_]]), tip)[0]
    neck_dir = -0.6 * e_v + 0.8 * e_u
    neck_dir /= np.linalg.norm(neck_dir)
    side = np.array([-neck_dir[1], neck_dir[0]])
    far = head_c + neck_dir * 4 * max(W, H_img)
    neck_i = np.array([head_c + side * 0.65 * R, far + side * 0.9 * R, far - side * 0.9 * R, head_c - side * 0.65 * R])

    # --- pixels
    yy, xx = np.mgrid[0:H_img, 0:W].astype(np.float32)
    bg_level = rng.uniform(165, 215)
    grad = (xx / W - 0.5) * rng.uniform(-25, 25) + (yy / H_img - 0.5) * rng.uniform(-25, 25)
    tint = rng.uniform(0.85, 1.1, 3)
    bg = bg_level + grad + 12 * _smooth_noise(rng, H_img, W)
    img = np.stack([bg * k for k in tint], axis=-1)

    feather_level = rng.uniform(45, 85)
    feather = feather_level + 10 * _smooth_noise(rng, H_img, W, ((40, 60), (200, 300))) \
        + rng.normal(0, 4, (H_img, W)).astype(np.float32)
    ftint = rng.uniform(0.8, 1.25, 3)
    beak_level = rng.uniform(25, 60)
    btint = rng.uniform(0.8, 1.2, 3)

    clutter_polys = []
    if spec.clutter:
        bird = _coverage([beak_i, head_i, neck_i], H_img, W, ss=1) > 0
        dist = cv2.distanceTransform((~bird).astype(np.uint8), cv2.DIST_L2, 5)
        for _ in range(200 * spec.clutter):
            if len(clutter_polys) >= spec.clutter:
                break
            r = rng.uniform(15, 70)
            c = rng.uniform([r, r], [W - r, H_img - r])
            if dist[int(c[1]), int(c[0])] > r + 25:  # blobs stay clear of the bird: separate objects
                ax = rng.uniform(0.5, 1.0)
                blob = _disc(0, 0, r, 96) * [1, ax]
                wobble = np.sin(rng.uniform(0, 6) + 3 * np.linspace(0, 2 * np.pi, 96, endpoint=False))
                blob *= 1 + 0.15 * wobble[:, None]
                clutter_polys.append(blob + c)
        if clutter_polys:
            a = _coverage(clutter_polys, H_img, W)[..., None]
            level = bg_level - spec.clutter_contrast * (bg_level - feather_level)
            img = img * (1 - a) + (level + 8 * _smooth_noise(rng, H_img, W))[..., None] * a
    if spec.twig:
        y0 = head_c[1] + 1.6 * R
        xs_t = np.linspace(-10, W + 10, 60)
        ys_t = y0 + 0.1 * (xs_t - head_c[0]) + 6 * np.sin(xs_t / 90)
        width = rng.uniform(4, 8)
        top = np.column_stack([xs_t, ys_t - width / 2])
        bot = np.column_stack([xs_t, ys_t + width / 2])[::-1]
        a = _coverage([np.vstack([top, bot])], H_img, W)[..., None]
        img = img * (1 - a) + (feather_level * 0.9) * a

    a_body = _coverage([head_i, neck_i], H_img, W)[..., None]
    img = img * (1 - a_body) + np.stack([feather * k for k in ftint], axis=-1) * a_body
    a_beak = _beak_coverage(tip, e_u, e_v, L, Hh, m, xs, g, beak[:, 0].max(), H_img, W)[..., None]
    beak_tex = beak_level + 3 * _smooth_noise(rng, H_img, W, ((20, 30),))
    img = img * (1 - a_beak) + np.stack([beak_tex * k for k in btint], axis=-1) * a_beak
    eye_c = to_img(np.array([[cu - 0.35 * R, cv_ + 0.25 * R]]), tip)[0]
    a_eye = _coverage([_disc(*eye_c, 0.12 * R)], H_img, W)[..., None]
    img = img * (1 - a_eye) + 12 * a_eye
    a_hl = _coverage([_disc(*(eye_c + [-0.03 * R, -0.03 * R]), 0.035 * R)], H_img, W)[..., None]
    img = img * (1 - a_hl) + 235 * a_hl

    if blur > 0:
        img = cv2.GaussianBlur(img.astype(np.float32), (0, 0), blur)
    img = img + rng.normal(0, noise, img.shape)
    img = np.clip(np.round(img), 0, 255).astype(np.uint8)
    if spec.jpeg:
        ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, int(spec.jpeg)])
        img = cv2.imdecode(buf, cv2.IMREAD_COLOR)

    n_terms = len(spec.params) // 3
    x_norm, y_norm = truth_curve(spec.params, aspect)
    expected = gauss.fit_gauss(x_norm, y_norm, n_terms)
    truth = {
        "curve": spec.name,
        "params": list(map(float, spec.params)),
        "f0": f0,
        "fmax": fmax,
        "seed": spec.seed,
        "image_size": [W, H_img],
        "aspect": aspect,
        "beak_length_px": L,
        "beak_height_px": Hh,
        "scale": L / BASE_LENGTH_PX,
        "roll_deg": roll,
        "facing": facing,
        "noise": noise,
        "blur": blur,
        "clutter": len(clutter_polys),
        "twig": bool(spec.twig),
        "jpeg": spec.jpeg,
        "mandible": m,
        "head_radius_px": R,
        "tip_px": tip.tolist(),
        "base_px": upper_i[-1].tolist(),
        "axis": e_u.tolist(),
        "dorsal": e_v.tolist(),
        "x_norm": x_norm.tolist(),
        "y_norm": y_norm.tolist(),
        "expected_fit": expected.parameters() if expected else None,
        "expected_params": expected.params.tolist() if expected else None,
    }
    return Synth(img, truth)
