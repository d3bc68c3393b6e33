"""Task functions (pure torch): reward terms, thrown / success / crossing events, outcomes.

Success, precisely: after release (no tray contact), the object's centre moves down through
the crossing elevation ``z_c = max(z_t, sqrt(w^2 + h^2) / 2)`` (w, h: object width and
height; the second term is the highest its centre can be while touching the floor, so a
target lower than that is judged where the object lands, whatever its tilt); the crossing point ``x_c`` is
interpolated between substeps. The throw succeeds when ``|x_c - r_t| <= success_radius``:
a basket of that half-width whose rim is at the target elevation. The reward's success
indicator is the paper's: the object centre within ``success_radius`` of the target point.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import torch

from np_throw.envs.config import OBJECT_TERMS, PENALTY_TERMS, REWARD_TERMS, RewardConfig

# ---------------------------------------------------------------- reward terms


def live_thrown(live: torch.Tensor, thrown: torch.Tensor) -> torch.Tensor:
    """i_live * i_thrown."""
    return live.float() * thrown.float()


def position_error(p_obj: torch.Tensor, p_target: torch.Tensor) -> torch.Tensor:
    """||p_O - p_target|| in the throwing plane (m)."""
    return torch.linalg.vector_norm(p_obj - p_target, dim=-1)


def velocity_to_target(v_obj: torch.Tensor, p_obj: torch.Tensor, p_target: torch.Tensor,
                       eps: float = 1e-6) -> torch.Tensor:
    """Cosine between the object velocity and the direction to the target (0 at rest)."""
    d = p_target - p_obj
    vn = torch.linalg.vector_norm(v_obj, dim=-1)
    dn = torch.linalg.vector_norm(d, dim=-1)
    return (v_obj * d).sum(-1) / (vn * dn).clamp_min(eps) * (vn > eps)


def ballistic_landing(p_obj: torch.Tensor, v_obj: torch.Tensor, z_c: torch.Tensor,
                      g: float = 9.81) -> tuple[torch.Tensor, torch.Tensor]:
    """Where the object's ballistic flight from (p_obj, v_obj) [N, 2] descends through the
    elevation z_c [N]: (x there [N], whether the flight reaches z_c [N]); an unreached z_c gives
    the apex's x."""
    x, z = p_obj[:, 0], p_obj[:, 1]
    vx, vz = v_obj[:, 0], v_obj[:, 1]
    disc = vz**2 + 2 * g * (z - z_c)
    t_land = (vz + disc.clamp_min(0).sqrt()) / g
    reached = disc >= 0
    return x + vx * torch.where(reached, t_land, vz.clamp_min(0) / g), reached


def ballistic_error(p_obj: torch.Tensor, v_obj: torch.Tensor, r_t: torch.Tensor, z_c: torch.Tensor,
                    g: float = 9.81) -> torch.Tensor:
    """|x_land - r_t| of the object's ballistic flight from (p_obj, v_obj) [N, 2] to its crossing
    elevation z_c [N] (m); a flight that cannot reach z_c scores its apex's horizontal distance
    from r_t plus how far the apex stays below z_c."""
    x_land, reached = ballistic_landing(p_obj, v_obj, z_c, g)
    apex_z = p_obj[:, 1] + v_obj[:, 1].clamp_min(0) ** 2 / (2 * g)
    return (x_land - r_t).abs() + torch.where(reached, torch.zeros_like(apex_z), (z_c - apex_z).clamp_min(0))


def success_kernel(r: torch.Tensor, a: float) -> torch.Tensor:
    """K(r; a) = 1 / (e^{a r} + e^{-a r}), 0.5 at r = 0."""
    return 0.5 / torch.cosh(a * r)


def success(dist: torch.Tensor, radius: float, a: float) -> torch.Tensor:
    """i_success * K(r_p; a) with i_success = (r_p < radius)."""
    return (dist < radius).float() * success_kernel(dist, a)


def joint_vel(qd: torch.Tensor, thrown: torch.Tensor) -> torch.Tensor:
    """||qd|| after release."""
    return torch.linalg.vector_norm(qd, dim=-1) * thrown.float()


def joint_acc(qdd: torch.Tensor) -> torch.Tensor:
    """||qdd||."""
    return torch.linalg.vector_norm(qdd, dim=-1)


def jerk(j: torch.Tensor) -> torch.Tensor:
    """||jerk||."""
    return torch.linalg.vector_norm(j, dim=-1)


def crossing(entered: torch.Tensor, cross_err: torch.Tensor, a: float) -> torch.Tensor:
    """2 K(|x_c - r_t|; a) in the step the object crosses into the basket, else 0."""
    return entered.float() * 2 * success_kernel(cross_err, a)


@dataclass
class StepRecord:
    """What one policy step leaves for the reward terms: tensors [N] or [N, k], at the step's end."""

    live: torch.Tensor  # bool, the episode goes on (not terminated)
    thrown: torch.Tensor  # bool, the object is off the tray
    released: torch.Tensor  # bool, the object has left the tray this episode
    p_obj: torch.Tensor  # [N, 2] m, object x, z
    v_obj: torch.Tensor  # [N, 2] m/s
    p_target: torch.Tensor  # [N, 2] m
    qd: torch.Tensor  # [N, J] rad/s, commanded joint velocity
    qdd: torch.Tensor  # [N, J] rad/s^2
    jerk: torch.Tensor  # [N, J] rad/s^3
    entered: torch.Tensor  # bool, the object crossed into the basket this step
    crossed_now: torch.Tensor  # bool, it crossed the basket height this step, anywhere
    cross_err: torch.Tensor  # m, |x_c - r_t| once crossed, else the closest approach
    decided_now: torch.Tensor  # bool, the outcome was decided in this step
    decided_before: torch.Tensor  # bool, it was decided in an earlier step (the object's terms stop)
    progress: torch.Tensor  # m, the step's decrease of the predicted (then final) error; 0 once decided


def reward_terms(rec: StepRecord, cfg: RewardConfig, radius: float) -> dict[str, torch.Tensor]:
    """The paper's seven raw terms plus the optional one-time bonuses, keyed as ``REWARD_TERMS``
    (the weights of ``RewardConfig``); each [N]. The object's terms (``OBJECT_TERMS``) are 0 in
    the steps after its outcome was decided."""
    dist = position_error(rec.p_obj, rec.p_target)
    terms = {
        "live_thrown": live_thrown(rec.live, rec.thrown),
        "position_error": dist,
        "velocity_to_target": velocity_to_target(rec.v_obj, rec.p_obj, rec.p_target),
        "success": success(dist, radius, cfg.kernel_a),
        "joint_vel": joint_vel(rec.qd, rec.thrown),
        "joint_acc": joint_acc(rec.qdd),
        "jerk": jerk(rec.jerk),
        "crossing": crossing(rec.entered, rec.cross_err, cfg.kernel_a),
        "landing": crossing(rec.crossed_now, rec.cross_err, cfg.landing_kernel_a),
        "outcome": crossing(rec.decided_now, rec.cross_err, cfg.outcome_kernel_a),
        "throw_progress": rec.progress,
    }
    flying = (~rec.decided_before).to(dist.dtype)
    return {k: v * flying if k in OBJECT_TERMS else v for k, v in terms.items()}


def total_reward(terms: dict[str, torch.Tensor], cfg: RewardConfig, released: torch.Tensor | None = None,
                 decided: torch.Tensor | None = None, success_rate: float = 1.0) -> torch.Tensor:
    """Weighted sum; the penalties are scaled by the batch mean of the success term, and the
    terms in ``cfg.after_release_only`` count only where ``released`` (bool [N]) is set, those in
    ``cfg.after_decision_only`` only where ``decided`` (the outcome is decided) is; with
    ``cfg.scale_penalties_by_success_rate`` the penalties are scaled by ``success_rate`` instead."""
    if cfg.scale_penalties_by_success:
        scale = terms["success"].mean()
    else:
        scale = torch.tensor(float(success_rate) if cfg.scale_penalties_by_success_rate else 1.0)
    total = torch.zeros_like(terms["success"])
    for name in REWARD_TERMS:  # a term missing from ``terms`` is a KeyError
        value = terms[name]
        w = cfg.weight(name)
        for gate, flag, what in ((cfg.after_release_only, released, "released"),
                                 (cfg.after_decision_only, decided, "decided")):
            if name in gate:
                if flag is None:
                    raise ValueError(f"reward term {name!r} counts only once {what}: pass {what}")
                value = value * flag.to(value.dtype)
        total = total + (w * scale if name in PENALTY_TERMS else w) * value
    return total


# ---------------------------------------------------------------- events and outcomes


@dataclass
class Outcome:
    """Per-episode running outcome, tensors [N]; final when the episode ends."""

    success: torch.Tensor  # bool
    crossed: torch.Tensor  # bool, the descending object crossed z_c after release
    cross_x: torch.Tensor  # m, crossing point
    error: torch.Tensor  # m, |x_c - r_t| once crossed, else the closest approach so far
    min_dist: torch.Tensor  # m, closest approach of the object centre to the target
    released: torch.Tensor  # bool
    release_time: torch.Tensor  # s since the episode start
    release_vel: torch.Tensor  # [N, 2] m/s, object vx, vz at release
    num_releases: torch.Tensor  # tray-contact -> no-contact transitions before crossing (hops + 1)
    max_ee_speed: torch.Tensor  # m/s
    arm_hit: torch.Tensor  # bool, the object touched the robot other than the tray
    clear: torch.Tensor  # bool, the object has been off the tray for task.clear_steps whole policy steps

    @classmethod
    def zeros(cls, n: int, dtype: torch.dtype = torch.float32) -> Outcome:
        """Fresh outcomes for n episodes."""
        f = torch.zeros(n, dtype=dtype)
        b = torch.zeros(n, dtype=torch.bool)
        return cls(success=b.clone(), crossed=b.clone(), cross_x=f.clone(), error=f.clone() + float("inf"),
                   min_dist=f.clone() + float("inf"), released=b.clone(), release_time=f.clone(),
                   release_vel=torch.zeros(n, 2, dtype=dtype), num_releases=f.clone(), max_ee_speed=f.clone(),
                   arm_hit=b.clone(), clear=b.clone())

    def reset(self, mask: torch.Tensor) -> None:
        """Clear the episodes in ``mask``."""
        fresh = Outcome.zeros(int(mask.sum()), self.cross_x.dtype)
        for f in fields(self):
            getattr(self, f.name)[mask] = getattr(fresh, f.name)

    def keep(self, mask: torch.Tensor, old: dict[str, torch.Tensor]) -> None:
        """Put back the values of ``old`` (an ``as_dict`` of clones) in the episodes in ``mask``."""
        for f in fields(self):
            getattr(self, f.name)[mask] = old[f.name][mask]

    def as_dict(self) -> dict[str, torch.Tensor]:
        """Field name -> tensor."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


def first_true(mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(any, index of the first True) along the last dim."""
    anyv = mask.any(-1)
    idx = torch.argmax(mask.int(), dim=-1)
    return anyv, idx


def last_true(mask: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(any, index of the last True) along the last dim."""
    anyv, idx = first_true(mask.flip(-1))
    return anyv, mask.shape[-1] - 1 - idx


def update_outcome(out: Outcome, *, obj_xz: torch.Tensor, obj_vxz: torch.Tensor, contact: torch.Tensor,
                   prev_xz: torch.Tensor, prev_contact: torch.Tensor, ee_speed: torch.Tensor,
                   target: torch.Tensor, z_cross: torch.Tensor, t0: torch.Tensor, dt: float,
                   radius: float) -> Outcome:
    """Advance the outcomes over one policy step of S substeps.

    obj_xz, obj_vxz: [N, S, 2]; contact (object on tray), ee_speed: [N, S]; prev_xz [N, 2] and
    prev_contact [N] are the values before the first substep; t0 [N] the episode time then.
    """
    n, s, _ = obj_xz.shape
    was_crossed = out.crossed.clone()
    # crossing: z goes from >= z_c to < z_c, with the object off the tray
    z = torch.cat([prev_xz[:, None, 1], obj_xz[..., 1]], dim=1)
    x = torch.cat([prev_xz[:, None, 0], obj_xz[..., 0]], dim=1)
    zc = z_cross[:, None]
    cross = (z[:, :-1] >= zc) & (z[:, 1:] < zc) & ~contact
    hit, k = first_true(cross)
    new_cross = hit & ~was_crossed
    ar = torch.arange(n)
    z0, z1 = z[ar, k], z[ar, k + 1]
    frac = ((z0 - z_cross) / (z0 - z1).clamp_min(1e-12)).clamp(0, 1)
    xc = x[ar, k] + frac * (x[ar, k + 1] - x[ar, k])
    out.cross_x = torch.where(new_cross, xc, out.cross_x)
    out.crossed = out.crossed | new_cross
    # release: the last tray-contact -> no-contact transition before crossing
    c = torch.cat([prev_contact[:, None], contact], dim=1)
    rel = c[:, :-1] & ~c[:, 1:]
    after = torch.arange(s)[None, :] >= k[:, None]
    rel = rel & ~(new_cross[:, None] & after)  # nothing after this step's crossing counts
    got, kr = last_true(rel)
    upd = got & ~was_crossed
    out.released = out.released | upd
    out.num_releases = out.num_releases + (rel & ~was_crossed[:, None]).sum(-1).to(out.num_releases.dtype)
    out.release_time = torch.where(upd, t0 + (kr + 1).to(t0.dtype) * dt, out.release_time)
    out.release_vel = torch.where(upd[:, None], obj_vxz[ar, kr], out.release_vel)
    # distances and speeds
    d = obj_xz - target[:, None, :]
    dist = torch.hypot(d[..., 0], d[..., 1]).amin(-1)
    out.min_dist = torch.minimum(out.min_dist, dist)
    out.max_ee_speed = torch.maximum(out.max_ee_speed, ee_speed.amax(-1))
    cross_err = (out.cross_x - target[:, 0]).abs()
    out.error = torch.where(out.crossed, cross_err, out.min_dist)
    out.success = out.crossed & (cross_err <= radius)
    return out


def predict_outcome(out: Outcome, rows: torch.Tensor, *, p_obj: torch.Tensor, v_obj: torch.Tensor,
                    target: torch.Tensor, z_cross: torch.Tensor, radius: float) -> Outcome:
    """Grade the episodes in ``rows`` [N] by the ballistic flight from (p_obj, v_obj) [N, 2]
    (``task.end_when_clear``): crossed where it reaches z_c, at its landing x, success within radius."""
    x_land, reached = ballistic_landing(p_obj, v_obj, z_cross)
    err = ballistic_error(p_obj, v_obj, target[:, 0], z_cross)
    out.crossed = torch.where(rows, reached, out.crossed)
    out.cross_x = torch.where(rows & reached, x_land.to(out.cross_x.dtype), out.cross_x)
    out.error = torch.where(rows, err.to(out.error.dtype), out.error)
    out.success = torch.where(rows, reached & (err <= radius), out.success)
    return out
