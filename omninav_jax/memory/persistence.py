"""Bayesian persistence filter of mapped instances (paper Section PIMSSE, Eqs. hmm_trans ... death_rule).

Each instance γ has a latent z ∈ {1 valid, 0 invalid} with an absorbing invalid state; its belief
b = P(z = 1 | O_1:t) is updated from depth-consistency counts of its surface points:

    τ_d(d̂) = τ0 + κ d̂²        support |d − d̂| < τ_d,  empty d > d̂ + τ_d,  occluded d < d̂ − τ_d
    n | z=1 ~ Mult(N, (φ_s⁺, φ_e⁺, φ_o)),   n | z=0 ~ Mult(N, (φ_s⁻, φ_e⁻, φ_o))        (obs_model)
    b̂ = (1 − ε) b                                                                (persistence_prediction)
    b' = P(n|1) b̂ / (P(n|1) b̂ + P(n|0)(1 − b̂))                                  (filter_update)
    b' < τ_death  ⇒  γ leaves Γ_t                                                (death_rule)

The multinomial coefficient is common to both states and cancels; the update is done in log space, so
hundreds of points never underflow. An update happens only when the instance is scheduled and has at least
`min_points` informative (support + empty) points; otherwise b is unchanged. Counting only support + empty
for that gate makes occlusion exactly neutral: since φ_o is shared, occluded points cancel from the
likelihood ratio, and a fully occluded instance is not "sufficiently observed" to be checked, so neither
its likelihood nor the prediction step touches b (the paper: occlusion is neutral evidence).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from .. import geometry
from ..types import DepthFrame
from .params import MemoryParams

SUPPORT, EMPTY, OCCLUDED = 0, 1, 2


def classify_points(points: Float[Array, "n p 3"], point_valid: Bool[Array, "n p"], frame: DepthFrame,
                    params: MemoryParams) -> Int[Array, "n p"]:
    """Per-point label SUPPORT / EMPTY / OCCLUDED, or -1 for points that give no observation.

    A point gives no observation when it is padding, projects outside the image or behind the camera, its
    projected depth d̂ is beyond the sensor's max range, the observed depth there is invalid, or
    |d − d̂| = τ_d exactly (the paper's three cases are strict inequalities)."""
    cam = frame.camera
    pc = geometry.transform(geometry.inverse(frame.pose), points)
    row, col, d_hat, inside = geometry.project(cam, pc)
    d = frame.depth[row, col]
    ok = point_valid & inside & frame.valid[row, col] & (d_hat <= cam.max_depth)
    tau = params.tau0 + params.kappa * d_hat**2
    label = jnp.where(jnp.abs(d - d_hat) < tau, SUPPORT,
                      jnp.where(d > d_hat + tau, EMPTY, jnp.where(d < d_hat - tau, OCCLUDED, -1)))
    return jnp.where(ok, label, -1)


def count_observations(points: Float[Array, "n p 3"], point_valid: Bool[Array, "n p"], frame: DepthFrame,
                       params: MemoryParams) -> Float[Array, "n 3"]:
    """Count vector n_t = (n_s, n_e, n_o) per instance (floats, so the filter is differentiable in φ)."""
    label = classify_points(points, point_valid, frame, params)
    return jnp.stack([(label == c).sum(-1) for c in (SUPPORT, EMPTY, OCCLUDED)], -1).astype(jnp.float32)


def log_likelihoods(counts: Float[Array, "... 3"], params: MemoryParams):
    """log P(n | z=1), log P(n | z=0) without the multinomial coefficient (it cancels in the update)."""
    log_phi1 = jnp.log(jnp.stack([params.phi_s_pos, params.phi_e_pos, params.phi_o]))
    log_phi0 = jnp.log(jnp.stack([params.phi_s_neg, params.phi_e_neg, params.phi_o]))
    return counts @ log_phi1, counts @ log_phi0


def filter_update(belief: Float[Array, "..."], counts: Float[Array, "... 3"],
                  params: MemoryParams) -> Float[Array, "..."]:
    """One prediction + correction step, Eqs. persistence_prediction and filter_update, in log space.

    b = 0 stays 0 (absorbing) and b = 1 with ε = 0 stays 1: log(0) = −inf enters only as a summand of
    logaddexp next to a finite term, so neither edge gives NaN."""
    ll1, ll0 = log_likelihoods(counts, params)
    # log b̂ = log(1 − ε) + log b: no underflow of b̂ itself for tiny b.
    num = ll1 + jnp.log1p(-params.epsilon) + jnp.log(belief)
    den = jnp.logaddexp(num, ll0 + jnp.log1p(-(1.0 - params.epsilon) * belief))
    return jnp.clip(jnp.exp(num - den), 0.0, 1.0)


def scheduled(category: Int[Array, "n"], last_check: Int[Array, "n"], t, params: MemoryParams) -> Bool[Array, "n"]:
    """Movable categories are checked at every frame; structural ones when K frames have passed since
    their last check. Unknown categories (outside the table) are treated as movable, the cautious choice."""
    k = params.movable.shape[-1]
    known = (category >= 0) & (category < k)
    movable = jnp.where(known, params.movable[jnp.clip(category, 0, k - 1)], True)
    return movable | (t - last_check >= params.check_period)


def update(belief: Float[Array, "n"], active: Bool[Array, "n"], points: Float[Array, "n p 3"],
           point_valid: Bool[Array, "n p"], category: Int[Array, "n"], last_check: Int[Array, "n"], t,
           frame: DepthFrame, params: MemoryParams):
    """The persistence step for all instances of one map: counts, gated filter update, death rule.

    Args:
      belief: b_{t-1} per instance slot; active: the slot holds an instance of Γ_{t-1}.
      points / point_valid: surface points S^γ (world frame, m) with their padding mask.
      category: cat(γ) (id in the vocabulary); last_check: frame index of γ's last filter update.
      t: the current frame index; frame: the posed depth frame; params: `MemoryParams`.
    Returns a dict with `belief` (b_t), `checked` (the filter ran), `died` (b_t < τ_death, so γ leaves
    Γ_t: Eq. death_rule), `counts` [n, 3] and `last_check`. Inactive slots are never updated or killed.
    With params.dynamic False, no belief changes (the OmniNav* ablation).
    """
    if points.shape[:-1] != point_valid.shape or points.shape[0] != belief.shape[0]:
        raise ValueError(f"points {points.shape}, point_valid {point_valid.shape} and belief "
                         f"{belief.shape} disagree on instances / points")
    counts = count_observations(points, point_valid, frame, params)
    informative = counts[:, SUPPORT] + counts[:, EMPTY]
    checked = (active & params.dynamic & scheduled(category, last_check, t, params)
               & (informative >= params.min_points))
    new_belief = jnp.where(checked, filter_update(belief, counts, params), belief)
    died = active & (new_belief < params.tau_death)
    return dict(belief=new_belief, checked=checked, died=died, counts=counts,
                last_check=jnp.where(checked, t, last_check))
