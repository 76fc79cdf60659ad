"""Crack and spall detection in inspection photos, located in 3D.

Per photo (:func:`detect`):

1. decode to grey (Pillow; large JPEGs are decoded at 1/2, 1/4... scale in
   the DCT, so 12 MP costs little more than the demo resolution);
2. cast rays on a coarse pixel grid through the camera pose onto the site
   (skynet.site) to know which pixels see a structure, how far it is and
   how many metres a pixel covers there; pixels near a structure's outline
   are ignored (its edge against the sky is not a defect);
3. background normalisation: contrast ``r = I / B - 1`` with B a
   normalised-convolution blur of the structure pixels (dark outliers
   replaced in a second pass, so a spall does not pull its own background
   down);
4. hysteresis threshold on r in units of the robust noise (MAD), closing,
   hole filling, connected components;
5. classification by moments: cracks are long and thin (fill = area /
   length^2 small), spalls compact and at least a few centimetres across;
   sizes in metres through the pixel footprint, so thresholds hold at any
   resolution and standoff;
6. each defect's representative pixel is cast onto the site: its ENU
   position; a crack's length is the distance between its two extreme
   points cast in 3D.

The results are :class:`rcu.findings.Found`; :func:`rcu.findings.merge`
joins detections across overlapping photos and rcu.scoring matches them
against the ground truth (both re-exported here). Pure numpy/scipy apart
from the JPEG decode.
"""

from __future__ import annotations

import dataclasses
import io
import math
from typing import Any

import numpy as np
from PIL import Image
from scipy import ndimage

from skynet.messages import Defect
from skynet.site import Polygon, Site
from skynet.pinhole import pixel_rays

from .camera_pose import CameraPose
from .findings import Found, MergedDefect, merge
from .scoring import DefectLike, Score, TruthDefect, load_truth, score, visible

__all__ = ["CameraPose", "DefectLike", "DetectError", "DetectParams", "Found", "MergedDefect", "Score",
           "TruthDefect", "decode_gray", "detect", "detect_photo", "load_truth", "merge", "score", "visible"]

#: the largest JPEG DCT downscale (1/8) the decoder is asked for
MAX_DCT_SCALE = 8
#: the most pixels (width x height, from the header, before decoding) a photo may claim. Our
#: cameras are 12 MP at most; 50 MP leaves room for a bigger sensor while bounding a decode
#: (at 1/8 DCT scale, the least the decoder can do, 50 MP is under 1 MP: a few MB of grey)
#: against a tiny file that claims a huge image (a decompression bomb).
MAX_PHOTO_PIXELS = 50_000_000
#: every JPEG starts with SOI and a marker
JPEG_MAGIC = b"\xff\xd8\xff"

# Pillow's own guard, in this process: it warns above this and refuses twice this in Image.open
Image.MAX_IMAGE_PIXELS = MAX_PHOTO_PIXELS
#: a photo with fewer structure pixels than this has nothing to inspect
MIN_STRUCTURE_PX = 100
#: a pixel's footprint is divided by the incidence cosine, floored here (grazing views)
MIN_FOOTPRINT_COS = 0.25
#: the background blur's sigma is clipped to this range (work px)
BG_SIGMA_MIN_PX, BG_SIGMA_MAX_PX = 4.0, 80.0
#: the background is blurred at 1/this scale (it is smooth), in images at least BG_MIN_SIDE_PX a side
BG_DOWNSCALE = 4
BG_MIN_SIDE_PX = 64
#: MAD -> standard deviation of a normal distribution
MAD_TO_SIGMA = 1.4826
#: pixels darker than this many noise units are outliers left out of the background's second pass
BG_OUTLIER_K = 2.0
#: a defect's score is 1 - exp(-mean darkness / this), darkness in noise units
SCORE_CONTRAST_SCALE = 6.0
#: ITU-R BT.601 luma weights of R, G, B
LUMA_RGB = (0.299, 0.587, 0.114)


class DetectError(ValueError):
    """A photo that cannot be analysed (undecodable JPEG, bad pose)."""


@dataclasses.dataclass(frozen=True, slots=True)
class DetectParams:
    """Detector settings. Sizes in metres on the surface, contrasts in units
    of the image's robust noise."""

    max_work_width_px: int = 2048     # decode larger images at a reduced scale
    grid_px: int = 4                  # ray-cast every n-th work pixel for the structure mask
    edge_margin_px: int = 3           # ignore this close to a structure's outline
    min_view_cos: float = 0.4         # ignore surfaces seen more obliquely than ~66 deg
    bg_scale_m: float = 0.35          # background blur (Gaussian sigma) on the surface
    k_high: float = 5.0               # a component needs a pixel this dark ...
    k_low: float = 3.0                # ... and grows over pixels this dark
    min_mean_k: float = 4.0           # ... and is this dark on average (texture blobs are not)
    min_crack_length_m: float = 0.06
    max_crack_fill: float = 0.22      # area / length^2 below this: a crack
    min_spall_diameter_m: float = 0.05
    min_spall_fill: float = 0.3
    inspected_only: bool = True       # where the mission names inspection surfaces, look only there


def decode_gray(jpeg: bytes, max_width_px: int = 2048) -> np.ndarray:
    """JPEG bytes -> grey float32 image in [0, 1], decoded at 1/2^k scale
    (JPEG DCT scaling) while wider than ``max_width_px``. Only a JPEG is
    decoded (magic bytes and Pillow's format), and only once its header
    claims at most MAX_PHOTO_PIXELS: DetectError otherwise, before any pixel
    is decoded (Image.open reads the header only)."""
    if not bytes(jpeg[:len(JPEG_MAGIC)]) == JPEG_MAGIC:
        raise DetectError(f"not a JPEG: starts with {bytes(jpeg[:8]).hex()} (a JPEG starts with ffd8ff)")
    try:
        try:
            im = Image.open(io.BytesIO(jpeg), formats=("JPEG",))
        except Image.DecompressionBombError as exc:   # Pillow's guard: over twice MAX_IMAGE_PIXELS
            raise DetectError(f"JPEG claims more than the {MAX_PHOTO_PIXELS} pixels allowed: not decoded "
                              f"({exc})") from None
        if im.format != "JPEG":
            raise DetectError(f"not a JPEG: Pillow reads it as {im.format}")
        if im.width * im.height > MAX_PHOTO_PIXELS:
            raise DetectError(f"JPEG claims {im.width}x{im.height} = {im.width * im.height} pixels, "
                              f"more than the {MAX_PHOTO_PIXELS} allowed: not decoded")
        if im.width > max_width_px:
            scale = 1
            while im.width / (scale * 2) >= max_width_px * 0.9 and scale < MAX_DCT_SCALE:
                scale *= 2
            if scale > 1:
                im.draft("L", (im.width // scale, im.height // scale))
        g = np.asarray(im.convert("L"), dtype=np.float32)
    except DetectError:
        raise
    except (OSError, ValueError, Image.DecompressionBombError) as exc:
        raise DetectError(f"cannot decode JPEG: {exc}") from exc
    return g * (1.0 / 255.0)


def _structure(site: Site, pose: CameraPose, shape: tuple[int, int], scale: float,
               grid: int, edge_px: int, min_cos: float,
               inspected_only: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Mask of work pixels that see a structure (away from outlines) and the
    surface footprint of a work pixel there (m, nan elsewhere), from rays on
    a coarse grid."""
    h, w = shape
    gh, gw = -(-h // grid), -(-w // grid)
    rows, cols = np.mgrid[0:gh, 0:gw]
    # centre of each grid cell, in full-resolution pixel units
    cpx = ((cols.ravel() * grid + 0.5 * grid) * scale)
    rpx = ((rows.ravel() * grid + 0.5 * grid) * scale)
    dirs = pixel_rays(pose.rotation, pose.intrinsics, cpx, rpx)
    hits = site.raycast(np.asarray(pose.cam_pos_enu_m), dirs)
    surf = hits.surface.reshape(gh, gw)
    nd = np.linalg.norm(dirs, axis=1)
    cos_i = np.abs(np.sum(hits.normal * dirs, axis=1)) / nd
    fp = np.where(hits.hit, hits.t * nd * scale / pose.intrinsics[0] / np.maximum(cos_i, MIN_FOOTPRINT_COS), np.nan)
    fp = fp.reshape(gh, gw)
    e = max(1, int(math.ceil(edge_px / grid))) * 2 + 1
    same = (ndimage.minimum_filter(surf, e, mode="nearest") == ndimage.maximum_filter(surf, e, mode="nearest"))
    inner = same & (surf >= 0) & (cos_i.reshape(gh, gw) >= min_cos)
    polys = np.array([isinstance(x, Polygon) for x in site.surfaces] + [False])
    if inspected_only and polys.any():
        # the mission's [[inspection.surface]] polygons: a dark blob on the bare
        # cylinder around them is not on a surface anybody asked us to inspect
        inner &= polys[np.where(surf >= 0, surf, -1)]
    up = lambda a: np.repeat(np.repeat(a, grid, 0), grid, 1)[:h, :w]  # noqa: E731
    return up(inner), up(fp)


def _blur_masked(img: np.ndarray, mask: np.ndarray, sigma_px: float) -> np.ndarray:
    """Normalised convolution G(img*m)/G(m) computed at 1/4 scale (the
    background is smooth), back to full size by bilinear zoom."""
    h, w = img.shape
    f = BG_DOWNSCALE if min(h, w) >= BG_MIN_SIDE_PX else 1
    hh, ww = h // f * f, w // f * f
    def down(a: np.ndarray) -> np.ndarray:
        a = a[:hh, :ww]
        return a.reshape(hh // f, f, ww // f, f).mean(axis=(1, 3))
    m = mask.astype(np.float32)
    num = ndimage.gaussian_filter(down(img * m), sigma_px / f, mode="nearest")
    den = ndimage.gaussian_filter(down(m), sigma_px / f, mode="nearest")
    b = num / np.maximum(den, 1e-3)
    b = ndimage.zoom(b, (h / b.shape[0], w / b.shape[1]), order=1, mode="nearest", grid_mode=True)
    return np.maximum(b[:h, :w], 1e-3)


def detect(jpeg_or_gray: bytes | np.ndarray, pose: CameraPose, site: Site,
           params: DetectParams = DetectParams(), photo_id: str = "") -> list[Found]:
    """Cracks and spalls in one photo, located on the site's surfaces."""
    if isinstance(jpeg_or_gray, (bytes, bytearray, memoryview)):
        g = decode_gray(bytes(jpeg_or_gray), params.max_work_width_px)
    else:
        g = np.asarray(jpeg_or_gray, np.float32)
        if g.ndim == 3:
            g = g @ np.array(LUMA_RGB, np.float32)
        if g.max() > 1.5:                     # 0..255, not 0..1
            g = g / 255.0
    h, w = g.shape
    scale = pose.width / w                    # full-resolution pixels per work pixel
    if not (0.99 * pose.height / h <= scale <= 1.01 * pose.height / h):
        raise DetectError(f"image {w}x{h} does not match the pose's {pose.width}x{pose.height}")
    mask, fp = _structure(site, pose, (h, w), scale, params.grid_px, params.edge_margin_px,
                          params.min_view_cos, params.inspected_only)
    if mask.sum() < MIN_STRUCTURE_PX:
        return []
    fp_med = float(np.nanmedian(fp[mask]))
    sigma_px = float(np.clip(params.bg_scale_m / fp_med, BG_SIGMA_MIN_PX, BG_SIGMA_MAX_PX))
    b = _blur_masked(g, mask, sigma_px)
    r = g / b - 1.0
    noise = MAD_TO_SIGMA * float(np.median(np.abs(r[mask] - np.median(r[mask])))) + 1e-4
    dark = mask & (r < -BG_OUTLIER_K * noise)
    if dark.any():                            # second pass: outliers do not darken the background
        g2 = np.where(dark, b, g)
        b = _blur_masked(g2, mask, sigma_px)
        r = g / b - 1.0
        noise = MAD_TO_SIGMA * float(np.median(np.abs(r[mask] - np.median(r[mask])))) + 1e-4
    z = -r / noise                             # darkness in noise units
    weak = mask & (z > params.k_low)
    weak = ndimage.binary_closing(weak, structure=np.ones((3, 3), bool)) & mask
    weak = ndimage.binary_fill_holes(weak)
    lab, n = ndimage.label(weak, structure=np.ones((3, 3), bool))
    if n == 0:
        return []
    idx = np.arange(1, n + 1)
    peak = ndimage.maximum(z, lab, idx)
    area = ndimage.sum(np.ones_like(g), lab, idx)
    fp_obj = ndimage.mean(np.nan_to_num(fp, nan=fp_med), lab, idx)
    min_px = min(params.min_crack_length_m, params.min_spall_diameter_m) / np.maximum(fp_obj, 1e-6)
    keep = np.flatnonzero((peak > params.k_high) & (area >= np.maximum(4, 0.5 * min_px)))
    if keep.size == 0:
        return []
    objs = ndimage.find_objects(lab)
    out: list[Found] = []
    reps: list[tuple[float, float]] = []
    ends: list[tuple[tuple[float, float], tuple[float, float]]] = []
    cands: list[dict[str, Any]] = []
    for k in keep:
        sl = objs[k]
        ys, xs = np.nonzero(lab[sl] == k + 1)
        ys = ys + sl[0].start + 0.5
        xs = xs + sl[1].start + 0.5
        fpk = float(fp_obj[k])
        cx, cy = xs.mean(), ys.mean()
        cov = np.cov(np.stack([xs, ys])) if len(xs) > 1 else np.eye(2) * 0.1
        evals, evecs = np.linalg.eigh(cov)
        major = evecs[:, 1]
        proj = (xs - cx) * major[0] + (ys - cy) * major[1]
        length_px = float(proj.max() - proj.min() + 1.0)
        fill = float(area[k]) / length_px ** 2
        length_m = length_px * fpk
        diam_m = 2.0 * math.sqrt(area[k] / math.pi) * fpk
        if fill <= params.max_crack_fill and length_m >= params.min_crack_length_m:
            kind = "crack"
        elif fill >= params.min_spall_fill and diam_m >= params.min_spall_diameter_m:
            kind = "spall"
        else:
            continue
        j = int(np.argmin((xs - cx) ** 2 + (ys - cy) ** 2))     # a pixel of the defect near its centre
        contrast = float(np.mean(z[sl][lab[sl] == k + 1]))
        if contrast < params.min_mean_k:
            continue
        reps.append((xs[j], ys[j]))
        ends.append(((xs[np.argmin(proj)], ys[np.argmin(proj)]), (xs[np.argmax(proj)], ys[np.argmax(proj)])))
        partial = bool(sl[0].start <= 1 or sl[1].start <= 1 or sl[0].stop >= h - 1 or sl[1].stop >= w - 1)
        cands.append({"kind": kind, "bbox": (sl[1].start * scale, sl[0].start * scale,
                                             sl[1].stop * scale, sl[0].stop * scale),
                      "diam_m": diam_m, "score": float(1.0 - math.exp(-contrast / SCORE_CONTRAST_SCALE)),
                      "partial": partial})
    if not cands:
        return []
    pts = np.array(reps + [p for e in ends for p in e]) * scale
    dirs = pixel_rays(pose.rotation, pose.intrinsics, pts[:, 0], pts[:, 1])
    hits = site.raycast(np.asarray(pose.cam_pos_enu_m), dirs)
    m = len(cands)
    for i, c in enumerate(cands):
        if not hits.hit[i]:
            continue
        pos = hits.point_enu_m[i]
        if c["kind"] == "crack":
            a, bb = m + 2 * i, m + 2 * i + 1
            size = float(np.linalg.norm(hits.point_enu_m[a] - hits.point_enu_m[bb])) if (
                hits.hit[a] and hits.hit[bb]) else c["diam_m"]
        else:
            size = c["diam_m"]
        d = Defect(kind=c["kind"], bbox_px=tuple(float(v) for v in c["bbox"]),
                   pos_enu_m=tuple(float(v) for v in pos), size_m=size, score=min(1.0, max(0.0, c["score"])))
        view_cos = float(abs(hits.normal[i] @ dirs[i]) / np.linalg.norm(dirs[i]))
        out.append(Found(photo_id, d, c["partial"], view_cos))
    return out


def detect_photo(photo: Any, site: Site, params: DetectParams = DetectParams()) -> list[Found]:
    """:func:`detect` on a skynet.messages.Photo (its JPEG and camera pose)."""
    return detect(photo.jpeg, CameraPose.of(photo), site, params, photo_id=photo.photo_id)
