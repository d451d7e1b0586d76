"""Bayesian persistence filter of mapped instances (paper Section PIMSSE, Eqs. hmm_trans ... death_rule).

Each instance γ has a latent z ∈ {1 valid, 0 invalid} with an absorbing invalid state; its belief
b = P(z = 1 | O_1:t) is updated from depth-consistency counts of its surface points:

    τ_d(d̂) = τ0 + κ d̂²        support |d − d̂| < τ_d,  empty d_win > d̂ + τ_d,  occluded d < d̂ − τ_d
    n | z=1 ~ Mult(N, (φ_s⁺, φ_e⁺, φ_o)),   n | z=0 ~ Mult(N, (φ_s⁻, φ_e⁻, φ_o))        (obs_model)
    b̂ = (1 − ε) b                                                                (persistence_prediction)
    b' = P(n|1) b̂ / (P(n|1) b̂ + P(n|0)(1 − b̂))                                  (filter_update)
    b' < τ_death  ⇒  γ leaves Γ_t                                                (death_rule)

The multinomial coefficient is common to both states and cancels; the update is done in log space, so
hundreds of points never underflow. An update happens only when the instance is scheduled and has enough
informative (support + empty) points (`sufficient_points`: min_points, fewer for an instance that stores
few); otherwise b is unchanged. Counting only support + empty for that gate makes occlusion exactly
neutral: since φ_o is shared, occluded points cancel from the likelihood ratio, and a fully occluded
instance is not "sufficiently observed" to be checked, so neither its likelihood nor the prediction step
touches b (the paper: occlusion is neutral evidence).

One deviation, in the EMPTY test (`MemoryParams.empty_margin`, δ = 5 cm; δ = 0 is the paper's test at the
projected pixel alone): a point is EMPTY only if every pixel within δ of it laterally (a window of radius
ceil(f δ / d̂) pixels, at most `margin_px`) reads a valid depth beyond d̂ + τ_d. d_win is the smallest
depth of that window, with invalid pixels and pixels outside the image reading 0. Its pixel reading
beyond while d_win does not gives no observation. Why: surface points are voxel centres, up to half a
voxel (5 cm) off the surface, and a 64 x 48 pixel is ~5 cm wide at 2.5 m, so with the one-pixel test the
points at an object's silhouette edge read the wall behind it and kill objects that have not moved
(docs/parameters.md, MemoryParams.empty_margin).

Inputs held to their ranges at entry (never a NaN belief out): a belief is a probability, clipped to
[0, 1]; a NaN belief is corrupt state, read as 0, and its instance dies (`update`: died, whatever the
schedule, `dynamic` or τ_death); counts that are negative or not finite are 0 (they are counts).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ..types import DepthFrame
from ..xla import cpu_fusion_barrier, matmul
from .params import MemoryParams

SUPPORT, EMPTY, OCCLUDED = 0, 1, 2
# Static cap on the EMPTY test's window radius in pixels (`empty_margin`). 4 covers 5 cm down to the head
# camera's 0.5 m minimum depth at 64 x 48 (f = 38.8 px: ceil(38.8 * 0.05 / 0.5) = 4).
MARGIN_PX = 4


def free_window_depth(frame: DepthFrame, margin_px: int) -> Float[Array, "r hw"]:
    """[margin_px + 1, H*W]: row r is the smallest depth within r pixels (Chebyshev) of each pixel, where an
    invalid pixel or one outside the image reads 0. Row 0 is the depth image itself (0 where invalid).

    The EMPTY test reads it: a point is seen through only if every pixel of its window reads beyond it."""
    depth = jnp.where(frame.valid, frame.depth, 0.0)          # 0: invalid (too near, too far, dropout)
    rows = [depth]
    for _ in range(margin_px):                                # a 3 x 3 min r times = the (2r + 1)^2 min
        padded = jnp.pad(rows[-1], 1)                         # outside the image reads 0: unverifiable
        rows.append(jax.lax.reduce_window(padded, jnp.inf, jax.lax.min, (3, 3), (1, 1), "VALID"))
    return jnp.stack(rows).reshape(margin_px + 1, -1)


def _observe(points, point_valid, frame: DepthFrame, params: MemoryParams, margin_px: int):
    """Projected depth d̂, observed depth d, the window's smallest depth d_win (`free_window_depth`),
    tolerance τ_d(d̂) and the mask of points that give an observation.

    The hot loop of the memory factor, over instances x points, in two passes on the CPU: the projection
    (coordinates read as three planes, written per coordinate rather than as a matrix product over the
    trailing axis of 3) gives d̂ and the pixel index packed as one complex64 pair, materialised; then one
    gather of (d, d_win) pairs. A point that gives no observation indexes an extra table entry reading
    d = 0, so the gather alone decides `ok` (d > 0), as it does for an invalid pixel."""
    cam = frame.camera
    rot, trans = frame.pose.rot, frame.pose.trans
    planes = jnp.moveaxis(points, -1, 0)                     # [3, ...]: unit-stride loads, vectorised
    w = [planes[i] - trans[i] for i in range(3)]
    x, y, d_hat = ((rot[0, j] * w[0] + rot[1, j] * w[1] + rot[2, j] * w[2]) for j in range(3))   # Rᵀ(p − t)
    inv_z = 1.0 / d_hat
    u = cam.fx * x * inv_z + cam.cx
    v = cam.fy * y * inv_z + cam.cy
    # Points behind the camera give non-finite or meaningless u, v: `ok` masks them, and the pixel
    # index is computed only under `ok`, where u, v >= 0 makes truncation equal to floor.
    ok = ((d_hat > 0) & (u >= 0) & (u < cam.width) & (v >= 0) & (v < cam.height) & point_valid
          & (d_hat <= cam.max_depth))
    # The lateral margin in pixels at this depth, ceil(f δ / d̂), capped by the table's rows.
    r = jnp.clip(jnp.ceil(cam.fx * params.empty_margin * inv_z), 0, margin_px).astype(jnp.int32)
    hw = cam.width * cam.height
    none = (margin_px + 1) * hw                              # the extra entry: d = 0, no observation
    pix = jnp.where(ok, r * hw + v.astype(jnp.int32) * cam.width + u.astype(jnp.int32), none)
    # One materialised pass (the projection fused into the gather runs unvectorised on CPU); the index,
    # < 2^24, is exact as a float32.
    packed = cpu_fusion_barrier(jax.lax.complex(d_hat, pix.astype(jnp.float32)))
    d_hat, pix = packed.real, packed.imag.astype(jnp.int32)
    win = free_window_depth(frame, margin_px)
    # one gather of (d, d_win) pairs packed as complex64 (two scalar gathers are slower on the CPU)
    table = jax.lax.complex(jnp.tile(win[0], margin_px + 1), win.reshape(-1))
    table = jnp.concatenate([table, jnp.zeros(1, table.dtype)])
    dd = table[pix]
    d, d_win = dd.real, dd.imag
    ok = d > 0                            # d = 0: no observation, or an invalid pixel (zeroed above)
    tau = params.tau0 + params.kappa * d_hat * d_hat
    return d_hat, d, d_win, tau, ok


def classify_points(points: Float[Array, "n p 3"], point_valid: Bool[Array, "n p"], frame: DepthFrame,
                    params: MemoryParams, margin_px: int = MARGIN_PX) -> Int[Array, "n p"]:
    """Per-point label SUPPORT / EMPTY / OCCLUDED, or -1 for points that give no observation.

    A point gives no observation when it is padding, projects outside the image or behind the camera, its
    projected depth d̂ is beyond the sensor's max range, the observed depth there is invalid, or
    |d − d̂| = τ_d exactly (the paper's three cases are strict inequalities), or its pixel reads beyond it
    but a pixel within the lateral margin does not (`empty_margin`: an edge or a border, not free space)."""
    d_hat, d, d_win, tau, ok = _observe(points, point_valid, frame, params, margin_px)
    label = jnp.where(jnp.abs(d - d_hat) < tau, SUPPORT,
                      jnp.where(d_win > d_hat + tau, EMPTY, jnp.where(d < d_hat - tau, OCCLUDED, -1)))
    return jnp.where(ok, label, -1)


def count_observations(points: Float[Array, "n p 3"], point_valid: Bool[Array, "n p"], frame: DepthFrame,
                       params: MemoryParams, margin_px: int = MARGIN_PX) -> Float[Array, "n 3"]:
    """Count vector n_t = (n_s, n_e, n_o) per instance (floats, so the filter is differentiable in φ)."""
    d_hat, d, d_win, tau, ok = _observe(points, point_valid, frame, params, margin_px)
    s = ok & (jnp.abs(d - d_hat) < tau)
    e = ok & (d_win > d_hat + tau)
    o = ok & (d < d_hat - tau)
    if points.shape[-2] < 1024:
        # One reduction instead of three: pack the three counts into 10-bit fields of an int32.
        tot = (s.astype(jnp.int32) + (e.astype(jnp.int32) << 10) + (o.astype(jnp.int32) << 20)).sum(-1)
        counts = jnp.stack([tot & 1023, (tot >> 10) & 1023, tot >> 20], -1)
    else:
        counts = jnp.stack([s.sum(-1), e.sum(-1), o.sum(-1)], -1)
    return counts.astype(jnp.float32)


def probability(b):
    """A belief or probability held to [0, 1], NaN read as 0 (`jnp.clip` alone lets NaN through). The
    kernels' entry rule for probabilities (memory and search)."""
    b = jnp.asarray(b, jnp.float32)
    return jnp.where(jnp.isnan(b), 0.0, jnp.clip(b, 0.0, 1.0))


def valid_counts(c):
    """Counts as they are defined: negative or non-finite entries are 0 (the kernels' entry rule)."""
    c = jnp.asarray(c, jnp.float32)
    return jnp.where(jnp.isfinite(c) & (c > 0), c, 0.0)


def log_likelihood_ratio(counts: Float[Array, "... 3"], params: MemoryParams) -> Float[Array, "..."]:
    """log P(n | z=1) − log P(n | z=0) of Eq. obs_model. The multinomial coefficient is common to both and
    cancels, and so does the occlusion term (φ_o is shared): its coefficient is exactly 0, not a float
    difference of two large numbers. Counts [..., 3] that are negative or not finite are 0, so the ratio
    is finite."""
    counts = valid_counts(counts)
    log_phi1 = jnp.log(jnp.stack([params.phi_s_pos, params.phi_e_pos, params.phi_o]))
    log_phi0 = jnp.log(jnp.stack([params.phi_s_neg, params.phi_e_neg, params.phi_o]))
    return matmul(counts, log_phi1 - log_phi0)


def filter_update(belief: Float[Array, "..."], counts: Float[Array, "... 3"],
                  params: MemoryParams) -> Float[Array, "..."]:
    """One prediction + correction step, Eqs. persistence_prediction and filter_update, in log-odds:
    b_t = σ(log P(n|1)/P(n|0) + logit b̂),  b̂ = (1 − ε) b_{t−1}.

    b = 0 stays 0 (absorbing: logit b̂ = −inf) and b = 1 with ε = 0 stays 1 (+inf); the likelihood ratio
    is always finite, so neither edge gives NaN. Subnormal float32 beliefs (< 1.2e-38) may be flushed to 0
    by XLA (it does so on CPU) and are then absorbed too; any τ_death > 0 has removed them long before.
    belief [...] is clipped to [0, 1] first (1.5 is 1, -0.2 is 0, NaN is 0: why, the log-odds of a value
    outside [0, 1] is NaN), counts [..., 3] as in `log_likelihood_ratio`; the result is in [0, 1]."""
    belief = probability(belief)
    log_b_hat = jnp.log1p(-params.epsilon) + jnp.log(belief)      # no underflow of b̂ for tiny b
    logit_b_hat = log_b_hat - jnp.log1p(-(1.0 - params.epsilon) * belief)
    return jax.nn.sigmoid(log_likelihood_ratio(counts, params) + logit_b_hat)


def scheduled(category: Int[Array, "n"], last_check: Int[Array, "n"], t, params: MemoryParams) -> Bool[Array, "n"]:
    """Movable categories are checked at every frame; structural ones when K frames have passed since
    their last check. Unknown categories (outside the table) are treated as movable, the cautious choice."""
    k = params.movable.shape[-1]
    known = (category >= 0) & (category < k)
    movable = jnp.where(known, params.movable[jnp.clip(category, 0, k - 1)], True)
    return movable | (t - last_check >= params.check_period)


def sufficient_points(point_valid: Bool[Array, "n p"], params: MemoryParams) -> Float[Array, "n"]:
    """Informative points an instance needs for a filter update (the paper: "sufficient valid projected
    surface points"): min(min_points, max(1, ceil(min_point_fraction * stored points))). A small object
    stores few points (one per voxel it was fused into), so a fixed count could exclude it forever."""
    stored = point_valid.sum(-1).astype(jnp.float32)
    return jnp.minimum(params.min_points, jnp.maximum(jnp.ceil(params.min_point_fraction * stored), 1.0))


@jax.named_scope("persistence")
def update(belief: Float[Array, "n"], active: Bool[Array, "n"], points: Float[Array, "n p 3"],
           point_valid: Bool[Array, "n p"], category: Int[Array, "n"], last_check: Int[Array, "n"], t,
           frame: DepthFrame, params: MemoryParams, margin_px: int = MARGIN_PX):
    """The persistence step for all instances of one map (Eqs. obs_model, persistence_prediction,
    filter_update, death_rule): depth-consistency counts, gated filter update, death rule.

    Args (N instance slots, P surface points per slot, both padded):
      belief: [N] float, b_{t-1} per instance slot; active: [N] bool, the slot holds an instance of Γ_{t-1}.
      points / point_valid: [N, P, 3] float (world frame, m) / [N, P] bool, surface points S^γ and their
        padding mask.
      category: [N] int, cat(γ) (vocabulary id; ids outside the table are treated as movable);
      last_check: [N] int, frame index of γ's last filter update.
      t: the current frame index (int scalar); frame: the posed `DepthFrame` (`DepthFrame.create`);
      params: `MemoryParams`. Defaults used here: τ_d = τ0 + κ d̂² with τ0 = 0.05 m, κ = 0.01 /m;
        φ_s⁺ = 0.6, φ_s⁻ = 0.05, φ_o = 0.25; ε = 0.01; τ_death = 0.1; min_points = 10 informative
        (support + empty) points, or half of an instance's stored points if it stores fewer than 20
        (`sufficient_points`); structural categories checked every K = 10 frames, movable ones every
        frame; EMPTY needs the lateral margin empty_margin = 5 cm (module docstring).
      margin_px: static cap on the EMPTY window's radius in pixels (`MARGIN_PX` = 4).
    Returns a dict with `belief` [N] (b_t), `checked` [N] (the filter ran), `died` [N] (b_t < τ_death,
    so γ leaves Γ_t: Eq. death_rule), `counts` [N, 3] float (n_s, n_e, n_o) and `last_check` [N]
    (t where checked). Inactive slots are never updated or killed. With params.dynamic False, no belief
    changes (the OmniNav* ablation). Beliefs enter clipped to [0, 1] (so `belief` is always in [0, 1]);
    an active slot whose belief is NaN dies (died True, belief 0) whatever the schedule, `dynamic` or
    τ_death: its state is corrupt, and a NaN compared with τ_death would keep it forever. Pure: jit / vmap
    over maps and frames; differentiable in the φ's and ε (the counts are piecewise constant in the
    geometry).
    """
    if points.shape[:-1] != point_valid.shape or points.shape[0] != belief.shape[0]:
        raise ValueError(f"points {points.shape}, point_valid {point_valid.shape} and belief "
                         f"{belief.shape} disagree on instances / points")
    corrupt = jnp.isnan(belief)
    belief = probability(belief)
    counts = count_observations(points, point_valid, frame, params, margin_px)
    informative = counts[:, SUPPORT] + counts[:, EMPTY]
    checked = (active & params.dynamic & scheduled(category, last_check, t, params)
               & (informative >= sufficient_points(point_valid, params)) & ~corrupt)
    new_belief = jnp.where(checked, filter_update(belief, counts, params), belief)
    died = active & ((new_belief < params.tau_death) | corrupt)
    return dict(belief=new_belief, checked=checked, died=died, counts=counts,
                last_check=jnp.where(checked, t, last_check))
