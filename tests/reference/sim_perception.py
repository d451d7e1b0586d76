"""NumPy references for the simulated perception, loop by loop: ground-truth relations of a house, an
image's per-instance statistics, the detection probability and confusion row of one instance and the
false positives' category distribution. `p` is a PerceptionParams (its leaves read as floats / arrays)."""
import math

import numpy as np


def relations(house):
    """[N, N, 4] (on, near, above, below) over instances (furniture f -> f, object o -> F + o)."""
    F, O = len(house.furn_mask), len(house.obj_mask)
    n = F + O
    valid = np.r_[house.furn_mask, house.obj_mask]
    rel = np.zeros((n, n, 4), bool)
    for f in range(F):
        s = house.furn_support[f]
        if house.furn_mask[f] and s >= 0:
            rel[f, s, 0] = rel[f, s, 2] = rel[s, f, 3] = True
        for g in range(F):
            if house.furn_near[f, g]:
                rel[f, g, 1] = rel[g, f, 1] = True
    for o in range(O):
        s = house.obj_support[o]
        if house.obj_mask[o] and s >= 0:
            rel[F + o, s, 0] = rel[F + o, s, 2] = rel[s, F + o, 3] = True
        for g in range(F):
            if house.obj_near[o, g]:
                rel[F + o, g, 1] = rel[g, F + o, 1] = True
    for a in range(n):
        for b in range(n):
            if not (valid[a] and valid[b]):
                rel[a, b] = False
    return rel


def instance_stats(depth, instance, n):
    """(pixel count [n], mean depth [n], touches the image border [n]) over pixels with depth > 0, pixel by
    pixel."""
    h, w = depth.shape
    area, dsum, border = np.zeros(n), np.zeros(n), np.zeros(n, bool)
    for r in range(h):
        for c in range(w):
            i = instance[r, c]
            if i >= 0 and depth[r, c] > 0:
                area[i] += 1
                dsum[i] += depth[r, c]
                border[i] |= r == 0 or c == 0 or r == h - 1 or c == w - 1
    return area, dsum / np.maximum(area, 1.0), border


def visibility(area, depth, border, p):
    """The area-distance factor in [0, 1] of one instance: a / (a + area_half) * exp(-max(d - dist_free, 0) /
    dist_decay), with the area of an instance cut by the image border weighed by border_weight."""
    a = area * (float(p.border_weight) if border else 1.0)
    return (a / (a + float(p.area_half))
            * math.exp(-max(depth - float(p.dist_free), 0.0) / float(p.dist_decay)))


def detection_probability(area, depth, p_max, area_half, dist_free, dist_decay):
    return p_max * area / (area + area_half) * math.exp(-max(depth - dist_free, 0.0) / dist_decay)


def confusion_row(true, hardness, p):
    """P(reported j | true category `true`) [K] at a detection of hardness h = 1 - visibility, category by
    category: the confusion rate min(1, confuse_base + confuse_extra h), times isolated_factor for a category
    without look-alikes, leaves the true category; lookalike_share of it goes uniformly to the look-alikes,
    the rest uniformly to the other categories of the same confusion class (all of it uniformly to the
    class when there is no look-alike, all to the look-alikes when nothing else is in the class)."""
    look = np.asarray(p.lookalike, bool)
    cls = np.asarray(p.confusion_class)
    K = len(cls)
    same = [j for j in range(K) if j != true and cls[j] == cls[true]]
    looks = [j for j in range(K) if j != true and look[true, j]]
    others = [j for j in same if j not in looks]
    rate = min(max(float(p.confuse_base) + float(p.confuse_extra) * hardness, 0.0), 1.0)
    row = np.zeros(K)
    if looks:
        share = float(p.lookalike_share) if others else 1.0
        for j in looks:
            row[j] += rate * share / len(looks)
        for j in others:
            row[j] += rate * (1 - share) / len(others)
    elif same:
        rate *= float(p.isolated_factor)
        for j in same:
            row[j] += rate / len(same)
    else:
        rate = 0.0
    row[true] += 1 - rate
    return row


def false_positive_distribution(visible_categories, p):
    """P(category) [K] of a false positive: with fp_context, a category in view (each visible instance
    equally) or, equally likely, one of its look-alikes; otherwise uniform. Nothing in view: uniform."""
    look = np.asarray(p.lookalike, bool)
    K = look.shape[0]
    ctx = np.zeros(K)
    for c in visible_categories:
        alike = [j for j in range(K) if j != c and look[c, j]]
        for j in [c] + alike:
            ctx[j] += 1.0 / (1 + len(alike)) / len(visible_categories)
    if not len(visible_categories):
        ctx[:] = 1.0 / K
    return float(p.fp_context) * ctx + (1 - float(p.fp_context)) / K


def false_positive_patch_fraction(depth, instance, fp_size, min_pixels):
    """P(a false positive's rectangle, its top-left pixel drawn uniformly over the image, covers at least
    min_pixels background pixels with valid depth), by enumerating every top-left pixel."""
    h, w = depth.shape
    hh, ww = max(int(np.round(fp_size * h)), 1), max(int(np.round(fp_size * w)), 1)
    bg = (depth > 0) & (instance < 0)
    ok = [bg[r:r + hh, c:c + ww].sum() >= min_pixels for r in range(h) for c in range(w)]
    return float(np.mean(ok))


def expected_false_positives(rate, free_slots, patch_fraction):
    """E[false positives in a frame]: E[min(N, free_slots)] for N ~ Poisson(rate), each kept with
    patch_fraction (its rectangle has enough background)."""
    p_gt = 1.0                     # P(N > k), from k = 0
    total, pk = 0.0, math.exp(-rate)
    for k in range(free_slots):
        p_gt -= pk
        total += p_gt
        pk *= rate / (k + 1)
    return total * patch_fraction


# ---- the captioner's / VLM's view quality, attribute rates, colour confusions and visible relations ----

def occlusion(depth, instance, n, occ_gap):
    """[n]: per instance, (outline pixels with a nearer foreign neighbour) / (outline pixels), pixel by
    pixel: an outline pixel has valid depth and a 4-neighbour inside the image with another id; it is
    occluded if such a neighbour has valid depth below its own by more than occ_gap."""
    h, w = depth.shape
    out, occ = np.zeros(n), np.zeros(n)
    for r in range(h):
        for c in range(w):
            i = instance[r, c]
            if i < 0 or depth[r, c] <= 0:
                continue
            edge = hidden = False
            for rr, cc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
                if 0 <= rr < h and 0 <= cc < w and instance[rr, cc] != i:
                    edge = True
                    hidden |= 0 < depth[rr, cc] < depth[r, c] - occ_gap
            out[i] += edge
            occ[i] += hidden
    return occ / np.maximum(out, 1.0)


def view_quality(vis, occ, occ_weight):
    return min(max(vis * (1.0 - occ_weight * occ), 0.0), 1.0)


def colour_neighbours(de, scale):
    """(q [C, C], crowd [C]) from a ΔE table, colour by colour: q[i, j] ∝ exp(-de[i, j] / scale) over
    j != i; crowd[i] = the row's total weight / the mean total weight."""
    C = de.shape[0]
    wgt = np.array([[math.exp(-de[i, j] / scale) if i != j else 0.0 for j in range(C)] for i in range(C)])
    tot = wgt.sum(1)
    return wgt / tot[:, None], tot / tot.mean()


def attribute_rates(attr, q, p, crowd):
    """(P(omitted) [4], P(wrong | reported) [4]) of one instance's words `attr` [4] at view quality q:
    attr_omit + attr_omit_extra (1 - q); (attr_error + attr_error_extra (1 - q)) times crowd[colour] for
    the colour word; each clipped to [0, 1]."""
    omit, wrong = np.zeros(4), np.zeros(4)
    for k in range(4):
        omit[k] = float(p.attr_omit[k]) + float(p.attr_omit_extra[k]) * (1 - q)
        wrong[k] = float(p.attr_error[k]) + float(p.attr_error_extra[k]) * (1 - q)
        if k == 0 and attr[0] >= 0:
            wrong[k] *= crowd[attr[0]]
    return np.clip(omit, 0, 1), np.clip(wrong, 0, 1)


def reported_word_distribution(word, kind, n_words, q, p, crowd, colour_q):
    """P(reported = j) [n_words + 1] (last: omitted) of one word of kind index `kind` at view quality q:
    omitted with P(omit); else kept with 1 - P(wrong), else a colour goes to colour_q[word], another kind
    uniformly to the other words."""
    attr = np.full(4, -1)
    attr[kind] = word
    omit, wrong = attribute_rates(attr, q, p, crowd)
    out = np.zeros(n_words + 1)
    out[-1] = omit[kind]
    keep = 1 - omit[kind]
    out[word] += keep * (1 - wrong[kind])
    for j in range(n_words):
        if j != word:
            out[j] += keep * wrong[kind] * (colour_q[word, j] if kind == 0 else 1.0 / (n_words - 1))
    return out


def visible_geometry(depth, instance, rot, trans, fx, fy, cx, cy, n):
    """Per instance [n]: (lo [3], hi [3], centroid [3], reach) of its valid-depth pixels back-projected
    to the world (p = rot (depth ((c + 0.5 - cx) / fx, (r + 0.5 - cy) / fy, 1)) + trans), pixel by pixel;
    reach: the smallest horizontal distance of one of them from trans."""
    lo, hi = np.full((n, 3), np.inf), np.full((n, 3), -np.inf)
    s, cnt, reach = np.zeros((n, 3)), np.zeros(n), np.full(n, np.inf)
    h, w = depth.shape
    for r in range(h):
        for c in range(w):
            i, d = instance[r, c], depth[r, c]
            if i < 0 or d <= 0:
                continue
            x = rot @ (d * np.array([(c + 0.5 - cx) / fx, (r + 0.5 - cy) / fy, 1.0])) + trans
            lo[i], hi[i] = np.minimum(lo[i], x), np.maximum(hi[i], x)
            s[i] += x
            cnt[i] += 1
            reach[i] = min(reach[i], math.hypot(x[0] - trans[0], x[1] - trans[1]))
    return lo, hi, s / np.maximum(cnt, 1)[:, None], reach


def visible_relations(lo, hi, cen, reach, depth, seen, furniture, eye, fy, p, bottom_cut=None):
    """[n, n, 4] (on, near, above, below) by the world's rules on visible bounds, pair by pair (the rule
    of `perception.visible_relations`): on(a, b) for the furniture b whose visible top is at a's visible
    bottom (not cut by the image's bottom row) within tol (up to the sight line over b's front edge when
    the camera sees b's top from below or from less than top_elevation above) with a's centroid over b's
    visible footprint (extended by hidden_depth away from the camera then), the smallest excess winning;
    near(a, b) for a visible footprint gap <= near_dist, a or b furniture, neither on the other."""
    n = len(seen)
    rel = np.zeros((n, n, 4), bool)
    on = np.zeros((n, n), bool)
    tol_of = lambda a, b: float(p.rel_tol) + float(p.rel_tol_px) * max(depth[a], depth[b]) / fy
    for a in range(n):
        best, best_score = -1, np.inf
        if bottom_cut is not None and bottom_cut[a]:
            continue
        for b in range(n):
            if a == b or not (seen[a] and seen[b] and furniture[b]):
                continue
            tol, top = tol_of(a, b), hi[b, 2]
            below = eye[2] - top < math.tan(float(p.top_elevation)) * reach[b]
            dz = lo[a, 2] - top
            lift = 0.0
            if below:
                ra = math.hypot(cen[a, 0] - eye[0], cen[a, 1] - eye[1])
                lift = max(eye[2] + (top - eye[2]) * ra / max(reach[b], 1e-3) - top, 0.0)
            excess = max(-dz, dz - lift, 0.0)
            inside = True
            for k in range(2):
                blo, bhi = lo[b, k], hi[b, k]
                if below and eye[k] > hi[b, k]:
                    blo -= float(p.hidden_depth)
                if below and eye[k] < lo[b, k]:
                    bhi += float(p.hidden_depth)
                inside &= blo - tol <= cen[a, k] <= bhi + tol
            score = excess + 1e-3 * abs(dz)
            if excess <= tol and inside and score < best_score:
                best, best_score = b, score
        if best >= 0:
            on[a, best] = True
    for a in range(n):
        for b in range(n):
            rel[a, b, 0] = rel[a, b, 2] = on[a, b]
            rel[a, b, 3] = on[b, a]
            if a == b or not (seen[a] and seen[b]) or not (furniture[a] or furniture[b]) or on[a, b] or on[b, a]:
                continue
            d = [max(lo[b, k] - hi[a, k], lo[a, k] - hi[b, k], 0.0) for k in range(2)]
            rel[a, b, 1] = math.hypot(*d) <= float(p.near_dist)
    return rel


def edge_rates(q_pair, p):
    h = 1.0 - min(max(q_pair, 0.0), 1.0)
    return (min(max(float(p.edge_miss) + float(p.edge_miss_extra) * h, 0.0), 1.0),
            min(max(float(p.edge_false) + float(p.edge_false_extra) * h, 0.0), 1.0))
