"""The separation's flood: markers on each bone from the anatomy, then a marker-based watershed.

Markers: the femoral head and neck, the sacrum on the midline behind the pubis, each ilium above its
hip; the flood runs over the bone's distance map and density with a ridge on each joint sphere, so
that parts meet in the thin, faint valleys of the joints; pieces no marker reached go whole to the
nearest marked bone. Used by `separate.py`, which owns the frame, the checks and the result.
"""

from __future__ import annotations

import numpy as np
import SimpleITK as sitk
from scipy import ndimage

from acetadesk.segmentation.pelvis_anatomy import FemoralHead, Midline, find_femoral_head, solid_bone_edt

HEMIPELVIS, FEMUR, SACRUM, OTHER_HEMIPELVIS, OTHER = 1, 2, 3, 4, 5
ILIUM_MIN_LATERAL_MM = 60.0
"""Bone this far from the midline and above the hip is ilium: the marker of a hemipelvis."""
SACRUM_HALF_WIDTH_MM = 12.0
FAR_PIECE_MM = 20.0
"""A piece no marker reached and farther than this from every bone is 'other' (table, calcification)."""
DENSITY_WEIGHT_MM = 4.0
"""How much dense (cortical) bone counts against thin bone in the watershed relief, in mm of depth."""
NECK_CONE_DEG = 30.0


def ball(shape, centre_zyx, spacing, radius_mm: float) -> np.ndarray:
    """Voxels of a grid within `radius_mm` of a centre given in voxel indices."""
    zz, yy, xx = (np.arange(n) * s for n, s in zip(shape, spacing, strict=True))
    c = np.asarray(centre_zyx) * spacing
    d2 = (zz[:, None, None] - c[0]) ** 2 + (yy[None, :, None] - c[1]) ** 2 + (xx[None, None, :] - c[2]) ** 2
    return d2 <= radius_mm**2


def lateral_mm(shape, spacing, midline: Midline, side: str) -> np.ndarray:
    """Signed distance (mm) of each column from the midline, positive towards `side`."""
    x = (np.arange(shape[2]) - midline.x_index) * spacing[2]
    return x if side == "left" else -x


def place_markers(bone, marrow, spacing, midline: Midline, side: str, seed_work):
    """Marker image (uint8 labels 1-4 on the working grid) and the femoral heads found per side."""
    markers = np.zeros(bone.shape, dtype=np.uint8)
    head_bone = bone | marrow
    solid = solid_bone_edt(head_bone, spacing)
    z_mm = np.arange(bone.shape[0]) * spacing[0]
    y_idx = np.flatnonzero(bone.any(axis=(0, 2)))
    y_lo, y_hi = y_idx[0], y_idx[-1]
    sides = [side] + ([("right" if side == "left" else "left")] if midline.bilateral else [])
    heads: dict[str, FemoralHead | None] = {}
    for s in sides:
        lat = lateral_mm(bone.shape, spacing, midline, s)[None, None, :]
        region = np.broadcast_to(lat > 45.0, bone.shape)
        head = find_femoral_head(head_bone, solid, spacing, region, medial_x=1.0 if s == "right" else -1.0)
        heads[s] = head
        label = HEMIPELVIS if s == side else OTHER_HEMIPELVIS
        ilium = bone & (lat > ILIUM_MIN_LATERAL_MM)
        if head is not None:
            c = head.centre_zyx
            cz = c[0] * spacing[0]
            ilium &= (z_mm > cz + head.split_radius_mm + 6.0)[:, None, None]
            core = bone & ball(bone.shape, c, spacing, head.radius_mm - 1.5 * spacing.max())
            if head.cup_centre_zyx is not None:  # and inside the cup, clear of the joint ridge
                inner = head.cup_radius_mm - max(1.5 * spacing.max(), head.cup_radius_mm - head.radius_mm)
                core &= ball(bone.shape, head.cup_centre_zyx, spacing, inner - spacing.max())
            markers[core | _neck(bone, spacing, head)] = FEMUR
        else:
            reach = float(lat[0, 0][bone.any(axis=(0, 1)) & (lat[0, 0] > 0)].max(initial=0.0))
            ilium &= lat > max(ILIUM_MIN_LATERAL_MM, 0.6 * reach)
        if head is not None and midline.bilateral:  # the pubis beside the symphysis, in front
            cz = head.centre_zyx[0] * spacing[0]
            level = ((z_mm > cz - head.radius_mm - 40.0) & (z_mm < cz + 10.0))[:, None, None]
            ys = np.flatnonzero((bone & level).any(axis=(0, 2)))
            front = (np.arange(bone.shape[1]) < ys[0] + 0.3 * (ys[-1] - ys[0]))[None, :, None]
            pubis = bone & front & level & (lat > 6.0) & (lat < 35.0)
            markers[pubis & (markers == 0)] = label
        ilium = ndimage.binary_erosion(ilium, iterations=1) | (ilium & ~ndimage.binary_erosion(bone))
        markers[_largest_pieces(ilium) & (markers == 0)] = label
    # the sacrum: bone on the midline, behind the anterior third (the pubis lies in front)
    lat = lateral_mm(bone.shape, spacing, midline, side)[None, None, :]
    if midline.bilateral:
        slab = np.abs(lat) < SACRUM_HALF_WIDTH_MM
    else:  # one side in view: the sacrum is the bone at the medial edge
        cols = np.flatnonzero(bone.any(axis=(0, 1)))
        edge = float(np.min(lat[0, 0, cols]))
        slab = lat < edge + 2 * SACRUM_HALF_WIDTH_MM
    y_ok = (np.arange(bone.shape[1]) > y_lo + 0.35 * (y_hi - y_lo))[None, :, None]
    sacrum = bone & slab & y_ok & (markers == 0)
    head = heads.get(side)
    if head is not None:  # the sacrum lies above the hip joints
        sacrum &= (z_mm > head.centre_zyx[0] * spacing[0] - 10.0)[:, None, None]
    lab, n = ndimage.label(sacrum)
    if n:
        sizes = np.bincount(lab.ravel())
        sizes[0] = 0
        markers[lab == int(np.argmax(sizes))] = SACRUM
    if seed_work is not None:
        seed_ball = ball(bone.shape, seed_work, spacing, 4.0) & bone
        markers[seed_ball] = HEMIPELVIS
    return markers, heads


def _neck(bone: np.ndarray, spacing: np.ndarray, head: FemoralHead) -> np.ndarray:
    """Bone just outside the head, opposite the cup's dome: the femoral neck (a femur marker beyond
    the joint ridge, so the neck is never reached from the pelvis first)."""
    c = head.centre_zyx * spacing
    zz, yy, xx = (np.arange(n) * s - cc for n, s, cc in zip(bone.shape, spacing, c, strict=True))
    r = np.sqrt(zz[:, None, None] ** 2 + yy[None, :, None] ** 2 + xx[None, None, :] ** 2)
    d = head.dome_zyx
    cosang = -(zz[:, None, None] * d[0] + yy[None, :, None] * d[1] + xx[None, None, :] * d[2]) / np.maximum(
        r, 1e-6
    )
    shell = (r > head.split_radius_mm + 4.0) & (r < head.split_radius_mm + 20.0)
    return bone & shell & (cosang > np.cos(np.radians(NECK_CONE_DEG)))


def _largest_pieces(mask: np.ndarray, share: float = 0.3) -> np.ndarray:
    """The largest piece of `mask` and those at least `share` of its size (the ilium, not a rib)."""
    lab, n = ndimage.label(mask)
    if n <= 1:
        return mask
    sizes = np.bincount(lab.ravel())
    sizes[0] = 0
    keep = sizes >= share * sizes.max()
    keep[0] = False
    return keep[lab]


def flood(
    bone: np.ndarray, density: np.ndarray, spacing: np.ndarray, markers: np.ndarray, heads: dict, side: str
) -> np.ndarray:
    """Marker-based watershed of the bone's distance map and density, with a ridge on each joint sphere.

    Joints and fracture lines are where the bone is thin and faint: high relief, where floods meet.
    """
    dist = ndimage.distance_transform_edt(bone, sampling=spacing).astype(np.float32)
    relief = -np.minimum(dist, 12.0) - DENSITY_WEIGHT_MM * density
    relief[~bone] = 50.0
    bands = []
    for s, head in heads.items():
        if head is None:
            continue
        band, inside = _joint_band(bone.shape, spacing, head)
        relief[band] = np.maximum(relief[band], 40.0)
        bands.append((band, inside, HEMIPELVIS if s == side else OTHER_HEMIPELVIS))
    img = sitk.GetImageFromArray(relief)
    img.SetSpacing(tuple(float(s) for s in spacing[::-1]))
    mk = sitk.GetImageFromArray(markers)
    mk.CopyInformation(img)
    ws = sitk.MorphologicalWatershedFromMarkers(img, mk, markWatershedLine=False, fullyConnected=False)
    labels = sitk.GetArrayFromImage(ws).astype(np.uint8)
    labels[~bone] = 0
    for band, inside, pelvis in bands:  # on the ridge itself the cup's sphere decides
        contested = band & ((labels == FEMUR) | (labels == pelvis))
        labels[contested & inside] = FEMUR
        labels[contested & ~inside] = pelvis
    return labels


def _joint_band(shape, spacing, head: FemoralHead) -> tuple[np.ndarray, np.ndarray]:
    """The shell across the cup's surface, over the part of the head the cup covers, and which of
    its voxels lie inside the cup's sphere (femur side).

    Where the head is pushed onto the cup (no joint space), the cup's sphere still says where the
    pelvis begins."""
    centre = head.centre_zyx if head.cup_centre_zyx is None else head.cup_centre_zyx
    c = centre * spacing
    zz, yy, xx = (np.arange(n) * s - cc for n, s, cc in zip(shape, spacing, c, strict=True))
    r = np.sqrt(zz[:, None, None] ** 2 + yy[None, :, None] ** 2 + xx[None, None, :] ** 2)
    d = head.dome_zyx
    cosang = (zz[:, None, None] * d[0] + yy[None, :, None] * d[1] + xx[None, None, :] * d[2]) / np.maximum(
        r, 1e-6
    )
    thick = max(1.5 * float(spacing.max()), head.cup_radius_mm - head.radius_mm)
    outer = head.cup_radius_mm if head.cup_radius_mm > 0 else head.split_radius_mm + 0.5 * thick
    band = (np.abs(r - outer) <= 0.5 * thick + 0.5 * float(spacing.max())) & (
        cosang >= np.cos(np.radians(head.coverage_deg))
    )
    return band, r < outer


def assign_loose_pieces(
    bone: np.ndarray, labels: np.ndarray, markers: np.ndarray, spacing: np.ndarray
) -> np.ndarray:
    """Pieces of bone without a marker go whole to the nearest marked bone; far ones are 'other'.

    (The watershed floods across the air too; a loose piece is judged by distance instead.)"""
    pieces, n = ndimage.label(bone)
    if n == 0:
        return labels
    has_marker = np.zeros(n + 1, dtype=bool)
    has_marker[np.unique(pieces[markers > 0])] = True
    has_marker[0] = False
    loose = bone & ~has_marker[pieces]
    if not loose.any():
        return labels
    anchored = bone & has_marker[pieces]
    if not anchored.any():
        labels[loose] = OTHER
        return labels
    dist, idx = ndimage.distance_transform_edt(~anchored, sampling=spacing, return_indices=True)
    nearest = labels[idx[0], idx[1], idx[2]]
    ids = np.unique(pieces[loose])
    where = ndimage.minimum_position(dist, pieces, ids)
    lookup = np.zeros(n + 1, dtype=np.uint8)
    # a hemipelvis has nothing above its crest: loose pieces up there are ribs or calcifications
    top = {lab: _top_slice(anchored & (labels == lab)) for lab in (HEMIPELVIS, OTHER_HEMIPELVIS)}
    bottom = ndimage.minimum(np.arange(bone.shape[0])[:, None, None] * np.ones_like(pieces), pieces, ids)
    for pid, pos, low in zip(
        ids, where, bottom, strict=True
    ):  # each loose piece goes whole to its nearest bone
        lab = int(nearest[pos]) if dist[pos] <= FAR_PIECE_MM else OTHER
        if lab in top and low > top[lab]:
            lab = OTHER
        lookup[pid] = lab
    out = labels.copy()
    out[loose] = lookup[pieces[loose]]
    return out


def _top_slice(mask: np.ndarray) -> int:
    rows = np.flatnonzero(mask.any(axis=(1, 2)))
    return int(rows[-1]) if rows.size else -1
