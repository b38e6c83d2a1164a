"""Compiled kernels of the LED detector (numba): the frame is read once, the work is per candidate.

What numpy cannot do without copies or per-blob Python overhead:

* ``block_max``: the largest value of each ``block x block`` tile, one pass over the frame (the
  threshold pass reads each pixel once; only tiles that can hold a pixel above the threshold are
  looked at again).
* ``block_stats``: the median and the clipped mean absolute deviation of each tile's sampled pixels
  (a histogram per tile for frames of 12 bits or less, exact; a sort otherwise), the same numbers as
  the numpy reference (``np.median`` of the samples, float32 deviations).
* ``measure``: the per-component measurement of :mod:`cabletrack.vision.detect` (ring background,
  weighted centroid, moments, hot-pixel, structure and contrast tests, the propagated sigma) for all
  components of a labelled crop in one call.
* ``roi_detect``: tracking windows: each window's own median and noise, threshold, 8-connected
  labelling and ``measure``, for all windows in one call.

Rows out: ``(x, y, sigma, peak, flux, area, saturated, snr, width, elongation, code)`` with code -1
for an accepted blob, else the index of the reason in ``detect.REASONS`` (x, y, area and code only).
All arithmetic follows the numpy reference (float32 pixels and weights, float64 moments).
"""

from __future__ import annotations

import numpy as np
from numba import njit

# Indices into detect.REASONS (kept in step by detect.py's check at import).
R_TOO_SMALL, R_HOT, R_LOW, R_TOUCH, R_UNMEASURED, R_EXT, R_SATEXT, R_NEAR_SUN, R_ELONG, R_WIDE, R_ROI_EDGE = range(11)
NCOL = 11
_SQRT_2_OVER_PI = np.sqrt(2 / np.pi)


@njit(cache=True, nogil=True)
def block_max(img, block):
    """(nby, nbx) largest value of each block x block tile of img (partial tiles at the edges).
    Row by row: the running maximum of a tile row's columns (a vectorised elementwise max), then the
    maximum of each tile's columns."""
    H, W = img.shape
    nby, nbx = (H + block - 1) // block, (W + block - 1) // block
    out = np.zeros((nby, nbx), img.dtype)
    col = np.empty(W, img.dtype)
    for by in range(nby):
        y0 = by * block
        y1 = min(y0 + block, H)
        col[:] = img[y0]
        for y in range(y0 + 1, y1):
            row = img[y]
            for x in range(W):
                col[x] = max(col[x], row[x])
        for bx in range(nbx):
            x0 = bx * block
            m = col[x0]
            for x in range(x0 + 1, min(x0 + block, W)):
                m = max(m, col[x])
            out[by, bx] = m
    return out


@njit(cache=True, nogil=True)
def _kth_from_hist(hist, lo, k):
    """The k-th smallest (0-based) value of the samples counted in hist (value v at hist[v - lo])."""
    c = 0
    for i in range(hist.shape[0]):
        c += hist[i]
        if c > k:
            return lo + i
    return lo + hist.shape[0] - 1


@njit(cache=True, nogil=True)
def _kth_dev_from_hist(hist, lo, med, k):
    """The k-th smallest |v - med| of the samples in hist: walk outward from the median."""
    n = hist.shape[0]
    # first index at or above med, last below
    up = int(np.ceil(med)) - lo
    dn = up - 1
    c = 0
    while True:
        du = (lo + up - med) if up < n else np.inf
        dd = (med - (lo + dn)) if dn >= 0 else np.inf
        if du <= dd:
            c += hist[up]
            if c > k:
                return du
            up += 1
        else:
            c += hist[dn]
            if c > k:
                return dd
            dn -= 1


@njit(cache=True, nogil=True)
def _stats_hist(vals, nv, hist, lo):
    """Median and noise of the nv integer samples vals[:nv] (all in [lo, lo + len(hist))), as the
    numpy reference computes them; hist is zero on entry and on return."""
    vmin, vmax = vals[0], vals[0]
    for i in range(nv):
        v = vals[i]
        hist[v - lo] += 1
        vmin = min(vmin, v)
        vmax = max(vmax, v)
    if nv % 2 == 1:
        med = float(_kth_from_hist(hist, lo, nv // 2))
    else:
        med = 0.5 * (float(_kth_from_hist(hist, lo, nv // 2 - 1)) + float(_kth_from_hist(hist, lo, nv // 2)))
    med32 = np.float32(med)
    if nv % 2 == 1:
        mad = _kth_dev_from_hist(hist, lo, med32, nv // 2)
    else:
        mad = 0.5 * (_kth_dev_from_hist(hist, lo, med32, nv // 2 - 1) + _kth_dev_from_hist(hist, lo, med32, nv // 2))
    clip = np.float32(4.0) * max(np.float32(1.4826) * np.float32(mad), np.float32(1.0))
    s = 0.0
    cnt = 0
    for v in range(vmin, vmax + 1):  # over the values present, not the samples
        c = hist[v - lo]
        if c:
            d = abs(np.float32(v) - med32)
            if d <= clip:
                s += c * d
                cnt += c
            hist[v - lo] = 0
    mean_dev = s / max(cnt, 1)
    return med32, np.float32(mean_dev / _SQRT_2_OVER_PI)


@njit(cache=True, nogil=True)
def _stats_sort(vals, nv):
    """Median and noise of vals[:nv] by sorting (deep frames)."""
    v = np.sort(vals[:nv].astype(np.float64))
    med = v[nv // 2] if nv % 2 == 1 else 0.5 * (v[nv // 2 - 1] + v[nv // 2])
    med32 = np.float32(med)
    dev = np.empty(nv, np.float32)
    for i in range(nv):
        dev[i] = abs(np.float32(vals[i]) - med32)
    ds = np.sort(dev)
    mad = ds[nv // 2] if nv % 2 == 1 else np.float32(0.5) * (ds[nv // 2 - 1] + ds[nv // 2])
    clip = np.float32(4.0) * max(np.float32(1.4826) * np.float32(mad), np.float32(1.0))
    s = 0.0
    cnt = 0
    for i in range(nv):
        if dev[i] <= clip:
            s += dev[i]
            cnt += 1
    return med32, np.float32(s / max(cnt, 1) / _SQRT_2_OVER_PI)


@njit(cache=True, nogil=True)
def block_stats(img, block, step, bits):
    """Block medians and noise on the sampled grid img[::step, ::step] (edge-padded to whole blocks),
    as ``detect.background_map``'s reference: (nby, nbx) float32 each [DN]."""
    H, W = img.shape
    nby, nbx = (H + block - 1) // block, (W + block - 1) // block
    bs = block // step
    hs, ws = (H + step - 1) // step, (W + step - 1) // step  # sampled grid size
    med = np.empty((nby, nbx), np.float32)
    noise = np.empty((nby, nbx), np.float32)
    vals = np.empty(bs * bs, np.int64)
    use_hist = bits <= 12
    hist = np.zeros((1 << bits) if use_hist else 1, np.int64)
    for by in range(nby):
        for bx in range(nbx):
            k = 0
            for i in range(bs):
                sy = min(by * bs + i, hs - 1) * step
                for j in range(bs):
                    sx = min(bx * bs + j, ws - 1) * step
                    vals[k] = img[sy, sx]
                    k += 1
            if use_hist:
                m, s = _stats_hist(vals, k, hist, 0)
            else:
                m, s = _stats_sort(vals, k)
            med[by, bx] = m
            noise[by, bx] = s
    return med, noise


@njit(cache=True, nogil=True)
def _sample_bilinear(small, block, x, y):
    gx = min(max((x + 0.5) / block - 0.5, 0.0), small.shape[1] - 1)
    gy = min(max((y + 0.5) / block - 0.5, 0.0), small.shape[0] - 1)
    x0, y0 = int(gx), int(gy)
    x1, y1 = min(x0 + 1, small.shape[1] - 1), min(y0 + 1, small.shape[0] - 1)
    fx, fy = gx - x0, gy - y0
    return ((small[y0, x0] * (1 - fx) + small[y0, x1] * fx) * (1 - fy)
            + (small[y1, x0] * (1 - fx) + small[y1, x1] * fx) * fy)


@njit(cache=True, nogil=True)
def label8(mask):
    """8-connected components of a boolean/uint8 mask, labelled in raster order of their first pixel.
    Returns (labels int32 (H, W), n including the background, stats (n, 5) int64 as OpenCV's
    left, top, width, height, area, centroids (n, 2) float64)."""
    H, W = mask.shape
    labels = np.zeros((H, W), np.int32)
    stack = np.empty(H * W, np.int64)
    # grows as needed
    cap = 16
    st = np.zeros((cap, 5), np.int64)
    sx = np.zeros(cap)
    sy = np.zeros(cap)
    n = 1
    for y0 in range(H):
        for x0 in range(W):
            if mask[y0, x0] == 0 or labels[y0, x0] != 0:
                continue
            if n >= cap:
                cap *= 2
                st2 = np.zeros((cap, 5), np.int64)
                st2[:n] = st[:n]
                st = st2
                sx2 = np.zeros(cap)
                sx2[:n] = sx[:n]
                sx = sx2
                sy2 = np.zeros(cap)
                sy2[:n] = sy[:n]
                sy = sy2
            lab = n
            n += 1
            labels[y0, x0] = lab
            top = 0
            stack[top] = y0 * W + x0
            top += 1
            xmin, xmax, ymin, ymax, area = x0, x0, y0, y0, 0
            sumx, sumy = 0.0, 0.0
            while top > 0:
                top -= 1
                p = stack[top]
                y, x = p // W, p % W
                area += 1
                sumx += x
                sumy += y
                xmin, xmax = min(xmin, x), max(xmax, x)
                ymin, ymax = min(ymin, y), max(ymax, y)
                for yy in range(max(y - 1, 0), min(y + 2, H)):
                    for xx in range(max(x - 1, 0), min(x + 2, W)):
                        if mask[yy, xx] != 0 and labels[yy, xx] == 0:
                            labels[yy, xx] = lab
                            stack[top] = yy * W + xx
                            top += 1
            st[lab, 0], st[lab, 1], st[lab, 2], st[lab, 3], st[lab, 4] = (xmin, ymin, xmax - xmin + 1,
                                                                          ymax - ymin + 1, area)
            sx[lab] = sumx / area
            sy[lab] = sumy / area
    cents = np.empty((n, 2))
    cents[:, 0] = sx[:n]
    cents[:, 1] = sy[:n]
    st[0, 4] = H * W - st[1:n, 4].sum()
    return labels, n, st[:n].copy(), cents


@njit(cache=True, nogil=True)
def _dilate(src, r):
    """Square (2r+1)^2 dilation of a 0/1 array (outside counts as 0), separable."""
    H, W = src.shape
    tmp = np.zeros((H, W), np.uint8)
    for y in range(H):
        for x in range(W):
            if src[y, x]:
                for xx in range(max(x - r, 0), min(x + r + 1, W)):
                    tmp[y, xx] = 1
    out = np.zeros((H, W), np.uint8)
    for y in range(H):
        for x in range(W):
            if tmp[y, x]:
                for yy in range(max(y - r, 0), min(y + r + 1, H)):
                    out[yy, x] = 1
    return out


@njit(cache=True, nogil=True)
def _median_f32(v, n):
    s = np.sort(v[:n])
    if n % 2 == 1:
        return s[n // 2]
    return np.float32(0.5) * (s[n // 2 - 1] + s[n // 2])


@njit(cache=True, nogil=True)
def measure(img, labels, n, stats, cents, bgmap, noisemap, block, mox, moy, ox, oy, roi_w, roi_h, sat, p):
    """Measure and filter the n - 1 components of one labelled (sub)frame.

    img, labels: (H, W) crop and its labels (0 background); stats, cents: OpenCV-style per label.
    bgmap, noisemap: block maps [DN] sampled bilinearly at (x + mox, y + moy) for the fallback
    background and noise (a 1 x 1 map: a constant). ox, oy: the crop's offset in the frame [px];
    roi_w, roi_h: the frame size in ROI mode (spots cut by a window edge are rejected), 0 otherwise.
    p: float64 parameters (see detect._kernel_params). Returns (rows, NCOL) float64.
    """
    thr_sigma, max_area, max_sat, min_area, max_elong, max_width, hot_ratio, sun_margin = (
        p[0], p[1], p[2], p[3], p[4], p[5], p[6], p[7])
    pad, adj_frac, peak_frac, g_dn, floor_px, max_cand, min_peak_sigma, min_contrast = (
        int(p[8]), p[9], p[10], p[11], p[12], int(p[13]), p[14], p[15])
    H, W = img.shape
    out = np.empty((max(n - 1, 0), NCOL))
    if n <= 1:
        return out
    nr = 0
    sat_counts = np.zeros(n, np.int64)
    for y in range(H):
        for x in range(W):
            if img[y, x] >= sat:
                sat_counts[labels[y, x]] += 1
    big = np.zeros(n, np.bool_)
    small = np.zeros(n, np.bool_)
    longb = np.zeros(n, np.bool_)
    nsun = 0
    suns = np.empty((n, 3))
    for lab in range(1, n):
        area = stats[lab, 4]
        big[lab] = area > max_area or sat_counts[lab] > max_sat
    for lab in range(1, n):
        if big[lab]:
            cx, cy = cents[lab, 0], cents[lab, 1]
            area = stats[lab, 4]
            code = R_EXT
            if sat_counts[lab] > max_sat:
                code = R_SATEXT
                suns[nsun, 0], suns[nsun, 1] = cx, cy
                suns[nsun, 2] = np.sqrt(max(sat_counts[lab], area) / np.pi)
                nsun += 1
            out[nr, 0], out[nr, 1], out[nr, 5], out[nr, 10] = cx + ox, cy + oy, area, code
            nr += 1
    for lab in range(1, n):
        area = stats[lab, 4]
        small[lab] = (not big[lab]) and area < min_area
        if small[lab]:
            cx, cy = cents[lab, 0], cents[lab, 1]
            pk = float(img[int(np.rint(cy)), int(np.rint(cx))]) - _sample_bilinear(bgmap, block, cx + mox, cy + moy)
            code = R_HOT if pk > 2 * thr_sigma * _sample_bilinear(noisemap, block, cx + mox, cy + moy) else R_TOO_SMALL
            out[nr, 0], out[nr, 1], out[nr, 5], out[nr, 10] = cx + ox, cy + oy, area, code
            nr += 1
    for lab in range(1, n):
        bw, bh = stats[lab, 2], stats[lab, 3]
        longb[lab] = (not big[lab]) and (not small[lab]) and max(bw, bh) > 3 * max_elong * min(bw, bh) + 2
        if longb[lab]:
            out[nr, 0], out[nr, 1], out[nr, 5], out[nr, 10] = cents[lab, 0] + ox, cents[lab, 1] + oy, stats[lab, 4], R_ELONG
            nr += 1
    compact = np.zeros(n, np.bool_)
    ncand = 0
    for lab in range(1, n):
        compact[lab] = not (big[lab] or small[lab] or longb[lab])
        if compact[lab]:
            ncand += 1
    cand = np.empty(ncand, np.int64)
    k = 0
    for lab in range(1, n):
        if compact[lab]:
            cand[k] = lab
            k += 1
    if ncand > max_cand:  # a frame that is not an NIR LED scene: bound the work, the largest first
        areas = np.empty(ncand, np.int64)
        for i in range(ncand):
            areas[i] = -stats[cand[i], 4]
        order = np.argsort(areas, kind="mergesort")
        keep = np.zeros(n, np.bool_)
        for i in range(max_cand):
            keep[cand[order[i]]] = True
        for i in range(ncand):
            lab = cand[i]
            if not keep[lab]:
                out[nr, 0], out[nr, 1], out[nr, 5], out[nr, 10] = cents[lab, 0] + ox, cents[lab, 1] + oy, stats[lab, 4], R_UNMEASURED
                nr += 1
        cand2 = np.empty(max_cand, np.int64)
        k = 0
        for i in range(ncand):
            if keep[cand[i]]:
                cand2[k] = cand[i]
                k += 1
        cand = cand2
    ring_out = pad + 3
    for lab in cand:
        left, top, bw, bh, area = stats[lab, 0], stats[lab, 1], stats[lab, 2], stats[lab, 3], stats[lab, 4]
        cx0, cy0 = cents[lab, 0], cents[lab, 1]
        if roi_w > 0 and ((left == 0 and ox > 0) or (top == 0 and oy > 0) or (left + bw == W and ox + W < roi_w)
                          or (top + bh == H and oy + H < roi_h)):
            out[nr, 0], out[nr, 1], out[nr, 5], out[nr, 10] = cx0 + ox, cy0 + oy, area, R_ROI_EDGE
            nr += 1
            continue
        near = False
        for s in range(nsun):
            if np.hypot(suns[s, 0] - cx0, suns[s, 1] - cy0) < suns[s, 2] * (1 + sun_margin):
                near = True
        if near:
            out[nr, 0], out[nr, 1], out[nr, 5], out[nr, 10] = cx0 + ox, cy0 + oy, area, R_NEAR_SUN
            nr += 1
            continue
        x0, y0 = max(left - ring_out, 0), max(top - ring_out, 0)
        x1, y1 = min(left + bw + ring_out, W), min(top + bh + ring_out, H)
        h, w = y1 - y0, x1 - x0
        comp = np.zeros((h, w), np.uint8)
        other = np.zeros((h, w), np.bool_)
        for y in range(h):
            for x in range(w):
                lw = labels[y0 + y, x0 + x]
                if lw == lab:
                    comp[y, x] = 1
                elif lw != 0:
                    other[y, x] = True
        dm = _dilate(comp, pad)
        dr = _dilate(comp, pad + 3)
        s_b = _sample_bilinear(noisemap, block, cx0 + mox, cy0 + moy)
        ringv = np.empty(h * w, np.float32)
        nring = 0
        for y in range(h):
            for x in range(w):
                if dr[y, x] and not (dm[y, x] and not other[y, x]) and not other[y, x]:
                    ringv[nring] = np.float32(img[y0 + y, x0 + x])
                    nring += 1
        if nring >= 8:
            b = float(_median_f32(ringv, nring))
        else:
            b = _sample_bilinear(bgmap, block, cx0 + mox, cy0 + moy)
        b32 = np.float32(b)
        if nring >= 24:
            sd = np.float32(0.0)
            for i in range(nring):
                sd += abs(ringv[i] - b32)
            s_b = max(float(sd / np.float32(nring)) / _SQRT_2_OVER_PI, 1 / np.sqrt(12))
        pk0 = -np.inf
        for y in range(h):
            for x in range(w):
                if comp[y, x]:
                    e = np.float32(img[y0 + y, x0 + x]) - b32
                    if e > pk0:
                        pk0 = e
        floor = peak_frac * pk0
        f32 = np.float32(floor)
        F = 0.0
        sxw, syw = 0.0, 0.0
        for y in range(h):
            for x in range(w):
                if dm[y, x] and not other[y, x]:
                    e = np.float32(img[y0 + y, x0 + x]) - b32
                    wt = max(e - f32, np.float32(0.0)) if floor > 0 else e
                    F += wt
                    sxw += wt * (x0 + x)
                    syw += wt * (y0 + y)
        F = float(np.float32(F))
        if F <= 0:
            out[nr, 0], out[nr, 1], out[nr, 5], out[nr, 10] = cx0 + ox, cy0 + oy, area, R_TOO_SMALL
            nr += 1
            continue
        xc, yc = sxw / F, syw / F
        Fp, sxx, syy, sxy = 0.0, 0.0, 0.0, 0.0
        s2b = s_b * s_b
        vx, vy, sm_e, sm_v = 0.0, 0.0, 0.0, 0.0
        pkv, py, px = -1.0, 0, 0
        ring_max = -np.inf
        for y in range(h):
            for x in range(w):
                v = np.float32(img[y0 + y, x0 + x])
                e = v - b32
                inm = dm[y, x] and not other[y, x]
                if comp[y, x] and v > pkv:
                    pkv, py, px = v, y, x
                if dr[y, x] and not inm and not compact[labels[y0 + y, x0 + x]]:
                    if v > ring_max:
                        ring_max = v
                if not inm:
                    continue
                wt = max(e - f32, np.float32(0.0)) if floor > 0 else e
                dx, dy = (x0 + x) - xc, (y0 + y) - yc
                wp = max(wt, np.float32(0.0))
                Fp += wp
                sxx += wp * dx * dx
                syy += wp * dy * dy
                sxy += wp * dx * dy
                var_i = np.float32(s2b) + max(e, np.float32(0.0)) / np.float32(g_dn)
                if floor <= 0 or wt > 0:
                    vx += dx * dx * var_i
                    vy += dy * dy * var_i
                sm_e += e
                sm_v += var_i
        sxx, syy, sxy = sxx / Fp, syy / Fp, sxy / Fp
        tr, det = sxx + syy, sxx * syy - sxy * sxy
        disc = np.sqrt(max(tr * tr / 4 - det, 0.0))
        l1, l2 = tr / 2 + disc, max(tr / 2 - disc, 1e-9)
        elong = np.sqrt(l1 / l2)
        width = np.sqrt(tr / 2)
        peak = pkv - b
        neigh = -np.inf
        for yy in range(max(py - 1, 0), min(py + 2, h)):
            for xx in range(max(px - 1, 0), min(px + 2, w)):
                if yy != py or xx != px:
                    v = float(np.float32(img[y0 + yy, x0 + xx]))
                    if v > neigh:
                        neigh = v
        neigh = neigh - b
        saturated = sat_counts[lab] > 0
        sigma = np.sqrt(0.5 * (vx + vy) / F ** 2 + floor_px ** 2)
        snr = float(np.float32(sm_e)) / np.sqrt(float(np.float32(sm_v)))
        ring_max = ring_max - b if ring_max > -np.inf else 0.0
        if peak < max(min_peak_sigma * s_b, 2 * min_contrast):
            code = R_LOW
        elif ring_max > max(adj_frac * peak, thr_sigma * s_b, min_contrast):
            code = R_TOUCH
        elif (not saturated) and neigh < hot_ratio * peak:
            code = R_HOT
        elif elong > max_elong:
            code = R_ELONG
        elif width > max_width:
            code = R_WIDE
        else:
            code = -1
        out[nr, 0], out[nr, 1], out[nr, 2], out[nr, 3], out[nr, 4] = xc + ox, yc + oy, sigma, peak, F
        out[nr, 5], out[nr, 6], out[nr, 7], out[nr, 8], out[nr, 9], out[nr, 10] = (area, saturated, snr, width,
                                                                                   elong, code)
        nr += 1
    return out[:nr]


@njit(cache=True, nogil=True)
def roi_detect(img, pts, r, sat, bits, p):
    """Tracking windows of half side r [px] around pts (m, 2) [px]: per window its own background
    (median) and noise, the threshold, the components and :func:`measure`. Returns (rows, NCOL)
    (pixel coordinates of the frame; blobs found twice by overlapping windows once), and (median
    background, median noise, components) over the processed windows (3,)."""
    thr_sigma, min_contrast = p[0], p[15]
    H, W = img.shape
    m = pts.shape[0]
    chunks = []
    bn = np.empty((m, 3))
    nw = 0
    side = 2 * r + 1
    vals = np.empty(side * side, np.int64)
    use_hist = bits <= 12
    hist = np.zeros((1 << bits) if use_hist else 1, np.int64)
    for i in range(m):
        u, v = pts[i, 0], pts[i, 1]
        if not (np.isfinite(u) and np.isfinite(v)) or u < -r or v < -r or u > W - 1 + r or v > H - 1 + r:
            continue
        ui, vi = int(np.rint(u)), int(np.rint(v))
        x0, y0 = max(ui - r, 0), max(vi - r, 0)
        x1, y1 = min(ui + r + 1, W), min(vi + r + 1, H)
        if x1 - x0 < 4 or y1 - y0 < 4:
            continue
        win = img[y0:y1, x0:x1]
        h, w = win.shape
        bs = max(h, w)  # one block, edge-padded to a square, as background_map(win, max(win.shape), 1)
        k = 0
        if h == w:
            for yy in range(h):
                for xx in range(w):
                    vals[k] = win[yy, xx]
                    k += 1
        else:
            for yy in range(bs):
                for xx in range(bs):
                    vals[k] = win[min(yy, h - 1), min(xx, w - 1)]
                    k += 1
        if use_hist:
            b, s = _stats_hist(vals, k, hist, 0)
        else:
            b, s = _stats_sort(vals, k)
        b = float(b)
        s = max(float(s), 1 / np.sqrt(12))
        thr = min(np.ceil(b + max(thr_sigma * s, min_contrast)), sat)
        mask = np.zeros((h, w), np.uint8)
        for yy in range(h):
            for xx in range(w):
                if win[yy, xx] > thr:
                    mask[yy, xx] = 1
        labels, n, stats, cents = label8(mask)
        bm = np.full((1, 1), b)
        nm = np.full((1, 1), s)
        rows = measure(win, labels, n, stats, cents, bm, nm, 1, 0.0, 0.0, x0, y0, W, H, sat, p)
        chunks.append(rows)
        bn[nw, 0], bn[nw, 1], bn[nw, 2] = b, s, n - 1
        nw += 1
    tot = 0
    for c in chunks:
        tot += c.shape[0]
    out = np.empty((tot, NCOL))
    k = 0
    for c in chunks:
        # duplicates from overlapping windows: a blob within 0.5 px of one kept before it
        for j in range(c.shape[0]):
            if c[j, 10] < 0:
                dup = False
                for q in range(k):
                    if out[q, 10] < 0 and np.hypot(out[q, 0] - c[j, 0], out[q, 1] - c[j, 1]) <= 0.5:
                        dup = True
                        break
                if dup:
                    continue
            out[k] = c[j]
            k += 1
    summary = np.full(3, np.nan)  # median background, median noise, components
    if nw:
        summary[0] = np.median(bn[:nw, 0])
        summary[1] = np.median(bn[:nw, 1])
    summary[2] = bn[:nw, 2].sum()
    return out[:k].copy(), summary
