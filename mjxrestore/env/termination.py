"""Early-termination conditions: a dict of named boolean terms for one env (any one ends the episode).

Strict mode (pre-training) and relative mode (adaptation, the paper's relaxed early termination)
are described in `env.config.TerminationConfig`. Heights of the reference are measured from its own
floor estimate (its lowest sole), so a floating or sunken capture does not trigger the height and
contact conditions.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from mjxrestore.env.observation import BodyState
from mjxrestore.env.reward import rela
from mjxrestore.humanoid import skeleton as S
from mjxrestore.motion.processing import lowest_sole_height

_PELVIS_HEAD = np.array([S.JOINT_INDEX["Pelvis"], S.JOINT_INDEX["Head"]])
# Bodies that should touch the floor only when the reference's do (not feet, not hands).
_NO_TOUCH = np.array([j for j, n in enumerate(S.JOINT_NAMES)
                      if n not in ("L_Ankle", "R_Ankle", "L_Foot", "R_Foot", "L_Wrist", "R_Wrist",
                                   "L_Hand", "R_Hand")])
_KIDS = S.children()
# For each body, the joints its geometry spans (itself and its children) and its radius.
_SPAN = [[j] + _KIDS[j] for j in range(S.NUM_JOINTS)]
_SPAN_PAD = np.array([s + [s[0]] * (4 - len(s)) for s in _SPAN])  # [24, 4], padded with self
_RADII = np.asarray(S.RADII, dtype=np.float32)


def body_lowest_points(pos):
    """Approximate lowest point [.., 24] of each body's geometry: the lowest of the joints its
    capsule spans, minus its radius."""
    z = pos[..., 2]
    return jnp.min(z[..., _SPAN_PAD], axis=-1) - _RADII


def termination_terms(hp, sim: BodyState, ref: BodyState, strict: bool, use_height: bool,
                      use_contact: bool) -> dict:
    """Boolean terms for one env. `hp` holds the thresholds (TerminationHP)."""
    if strict:
        dist = jnp.linalg.norm(sim.pos - ref.pos, axis=-1)
        return {
            "body_far": jnp.any(dist > hp.max_body_dist),
            "root_low": sim.pos[0, 2] < hp.min_root_height,
        }
    err = jnp.linalg.norm(rela(sim.pos, sim.pos[0]) - rela(ref.pos, ref.pos[0]), axis=-1)
    terms = {"rel_dist": jnp.mean(err) > hp.d_term}
    ref_floor = lowest_sole_height(ref.pos)
    if use_height:
        sim_h = sim.pos[_PELVIS_HEAD, 2]
        ref_h = ref.pos[_PELVIS_HEAD, 2] - ref_floor
        terms["fallen"] = jnp.any((sim_h < hp.fall_height) & (ref_h > hp.fall_height + hp.margin))
    if use_contact:
        sim_low = body_lowest_points(sim.pos)[_NO_TOUCH]
        ref_low = body_lowest_points(ref.pos)[_NO_TOUCH] - ref_floor
        terms["bad_contact"] = jnp.any((sim_low < hp.contact_height)
                                       & (ref_low > hp.contact_height + hp.margin))
    return terms
