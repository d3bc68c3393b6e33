"""What the identified model does to the throw: the sim-to-real gap where the user sees it.

    python -m np_throw.study transfer --checkpoint CKPT --model DIR/model.yaml --out OUT \\
        [--finetuned CKPT2] [--num-configs N] [--target R Z] [--object NAME]

``--model`` is a ``model.yaml`` that ``sysid diagnose`` (or ``diagnose-throws``) wrote: its
``env.robot`` (named effects, identified gains, the learned actuator model) and the object
corrections of its ``env.object`` replace the policy's; nothing else of it is used, so the
configurations and the task stay the policy's own.

1. **Evaluation**: the policy (and ``--finetuned``, the same policy fine-tuned under the identified
   model, ``train.init_from``) on the same N fresh configurations under the nominal and under the
   identified model: success and landing error (|crossing - target|) side by side.
2. **A planned throw** (``plan``: ``--object`` to ``--target``, the planner's candidates) on each
   model, from the same initial joints: the exported command streams and their difference, the
   predicted landing, and each stream **replayed open loop on the identified model** (what the
   identified robot does with a stream, as ``sysid diagnose-throws`` replays measured throws):
   how far the throw planned on the nominal model lands from where it was planned, and what
   planning on the identified model (or with the fine-tuned policy) leaves of that.

Writes ``OUT/transfer.csv`` (the rows of both parts), ``transfer.md``, ``transfer.png`` and
``transfer.json``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from np_throw.config import ConfigError, read_yaml, to_dict  # noqa: E402
from np_throw.envs.config import OBJECT_FIELDS, EnvConfig, load_env_config  # noqa: E402
from np_throw.rollout import Policy  # noqa: E402
from np_throw.study.cells import Cell, markdown_table, run_cells  # noqa: E402
from np_throw.ur5e import UR_PLANAR, ur_to_planar  # noqa: E402

MODEL_OBJECT_KEYS = ("mu_s_scale", "mu_k_scale", "restitution", "drag")  # the object corrections of diagnose-throws
MODELS = ("nominal", "identified")


def model_overrides(env: dict[str, Any]) -> list[str]:
    """The ``env.*`` overrides that put the model of the env section ``env`` into any policy's
    config: its whole ``robot`` and its object corrections (nothing of the task or the ranges)."""
    out = [f"env.robot={json.dumps(env['robot'])}"]
    obj = env.get("object") or {}
    out += [f"env.object.{k}={json.dumps(obj[k])}" for k in MODEL_OBJECT_KEYS if k in obj]
    return out


def nominal_overrides(checkpoint: str | Path) -> list[str]:
    """The model a policy was trained on (its checkpoint's), as overrides for any other policy:
    a policy fine-tuned under the identified model is evaluated under the nominal one with these."""
    return model_overrides(to_dict(Policy(checkpoint).cfg.env))


def identified_overrides(model: str | Path) -> list[str]:
    """The model of ``model`` (a ``model.yaml``) as overrides (``model_overrides``); a relative
    ``actuator_model`` path is taken from the model file's directory when not found from here."""
    path = Path(model)
    data = read_yaml(path)
    env = data.get("env") or {}
    robot = env.get("robot")
    if not isinstance(robot, dict):
        raise ConfigError(f"{path}: no env.robot section (expected a model.yaml written by sysid diagnose)")
    net = robot.get("actuator_model")
    if net and not Path(net).is_absolute() and not Path(net).is_file() and (path.parent / Path(net).name).is_file():
        env = {**env, "robot": {**robot, "actuator_model": str(path.parent / Path(net).name)}}
    out = model_overrides(env)
    load_env_config(None, out)  # refuse a model that does not make a valid env now, not after the evaluation
    return out


def evaluation(policies: dict[str, Path], models: dict[str, list[str]], n: int, seeds: list[int], batch: int,
               progress: bool, overrides: list[str] | None = None) -> pd.DataFrame:
    """Part 1: one row per policy and model (``models``: name -> its overrides, ``MODELS``):
    episodes, success (%), mean and median landing error (``overrides``: ``env.*`` for all)."""
    cells = [Cell(m, models[m]) for m in MODELS]
    rows = []
    for label, ck in policies.items():
        df = run_cells(ck, cells, n, seeds, batch, overrides, progress=progress)
        for model in MODELS:
            d = df[df["cell"] == model]
            rows.append({"part": "evaluation", "policy": label, "model": model, "episodes": len(d),
                         "success_rate": round(100 * float(d["success"].mean()), 2),
                         "mean_error_m": round(float(d["error"].mean()), 4),
                         "median_error_m": round(float(d["error"].median()), 4)})
    return pd.DataFrame(rows)


@dataclass
class PlannedThrow:
    """One plan's chosen (or best) stream and where it lands."""

    policy: str
    model: str  # the model it was planned on
    exported: bool
    q0: np.ndarray
    time: np.ndarray  # [T] the 500 Hz stream
    q: np.ndarray  # [T, 6] UR joints
    qd: np.ndarray
    predicted_x: float  # the plan's own crossing of the target height (m; nan: never)
    obj: np.ndarray  # (mass, width, height, mu_s, mu_k)
    plan_cfg: Any  # the PlanConfig it was planned with (its UR joint map)
    replayed_x: dict[str, float] = field(default_factory=dict)  # the stream replayed open loop on each model


def replay(cfg: EnvConfig, throws: list[PlannedThrow], z: float) -> np.ndarray:
    """The crossing x [n] of the target height ``z`` (the task's crossing elevation: at least
    half the object's diagonal) when each planned UR stream is played open loop on the model
    ``cfg`` with its object resting on the tray, all side by side."""
    from np_throw.sysid.throws import Throw, ThrowSim

    rows = []
    for t in throws:
        fields = dict(zip(OBJECT_FIELDS, map(float, t.obj), strict=True))
        z_c = max(z, math.hypot(fields["width"], fields["height"]) / 2)
        rows.append(Throw("plan", t.time - t.time[0], ur_to_planar(t.q, t.plan_cfg), t.qd[:, list(UR_PLANAR)],
                          fields, z_c, math.nan))
    return ThrowSim(cfg, rows).crossing([], 1)[0]


def planned_throws(policies: dict[str, Path], models: dict[str, list[str]], target: tuple[float, float],
                   obj_name: str, overrides: list[str] | None = None) -> tuple[list[PlannedThrow], dict[str, Any]]:
    """Part 2: every policy plans on each model from the same candidate starts (the planner's
    defaults and seed; ``overrides``: ``env.*`` for both), each choosing by its own model's
    prediction, and each chosen stream is replayed on both models. (A policy observes its own
    command, not the arm, so on another model it sends the same stream from the same start:
    planning on the identified model changes the throw only by choosing another start.) Also
    returns how every candidate of the first plan (the first policy on the nominal model) that
    the nominal model predicts to succeed lands when the identified robot plays it, against the
    nominal model playing it."""
    from np_throw.planning.config import PlanConfig
    from np_throw.planning.objects import parse_object
    from np_throw.planning.plan import plan_throw

    plan = PlanConfig()
    obj = parse_object(obj_name)
    env_ov = list(overrides or [])
    out = []
    envs: dict[str, EnvConfig] = {}
    first = None
    for label, ck in policies.items():
        for model in MODELS:
            res = plan_throw(ck, target, obj, None, plan, env_ov + models[model])
            first = first or res
            envs.setdefault(model, res.env_cfg)
            c = res.best
            p = c.predicted(res.plan_cfg)
            out.append(PlannedThrow(label, model, res.chosen is not None, c.q0, c.trajectory.time, c.trajectory.q,
                                    c.trajectory.qd, math.nan if p["crossing_x_m"] is None else p["crossing_x_m"],
                                    c.obj, res.plan_cfg))
    for t in out:  # once both models' configs are known
        t.replayed_x = {m: float(replay(envs[m], [t], target[1])[0]) for m in MODELS}
    ok = [PlannedThrow("", "nominal", True, c.q0, c.trajectory.time, c.trajectory.q, c.trajectory.qd,
                       float(c.outcome["cross_x"]), c.obj, first.plan_cfg) for c in first.candidates if c.success]
    # both open-loop replays of the same streams: the shift is the model's alone (the env's own
    # float32 command differs from the float64 stream by ~1e-7 rad, which a tumbling object can turn
    # into centimetres of its predicted landing)
    x_nom, x = (replay(envs[m], ok, target[1]) if ok else np.zeros(0) for m in MODELS)
    shift = x - x_nom
    radius = first.env_cfg.task.success_radius
    cands = {"candidates": len(first.candidates), "predicted_success": len(ok),
             "median_abs_shift_m": float(np.median(np.abs(shift))) if ok else math.nan,
             "max_abs_shift_m": float(np.abs(shift).max()) if ok else math.nan,
             "within_success_radius_on_identified": int((np.abs(x - target[0]) <= radius).sum()),
             "success_radius_m": radius}
    return out, cands


def plan_rows(throws: list[PlannedThrow], target: tuple[float, float]) -> pd.DataFrame:
    """One row per planned stream: where it was planned to land, where it lands on each model,
    and how far its command differs from the nominal plan's."""
    ref = throws[0]
    rows = []
    for t in throws:
        n = min(len(t.q), len(ref.q))
        rows.append({"part": "plan", "policy": t.policy, "model": t.model, "exported": t.exported,
                     "predicted_x_m": round(t.predicted_x, 4),
                     "replayed_nominal_x_m": round(t.replayed_x["nominal"], 4),
                     "replayed_identified_x_m": round(t.replayed_x["identified"], 4),
                     "landing_error_identified_m": round(abs(t.replayed_x["identified"] - target[0]), 4),
                     "max_dq_vs_nominal_plan_rad": round(float(np.abs(t.q[:n] - ref.q[:n]).max()), 4),
                     "max_dqd_vs_nominal_plan_rad_s": round(float(np.abs(t.qd[:n] - ref.qd[:n]).max()), 4),
                     "duration_s": round(float(t.time[-1] - t.time[0]), 3)})
    return pd.DataFrame(rows)


def figure(ev: pd.DataFrame, throws: list[PlannedThrow], target: tuple[float, float]) -> Figure:
    """Success and landing error per policy and model; the planned streams' shoulder velocity
    commands, labelled with where each lands on the identified model."""
    fig, (a, b, c) = plt.subplots(1, 3, figsize=(15, 4.2))
    labels = list(dict.fromkeys(ev["policy"]))
    x = np.arange(len(labels))
    for k, model in enumerate(MODELS):
        d = ev[ev["model"] == model].set_index("policy").loc[labels]
        a.bar(x + (k - 0.5) * 0.38, d["success_rate"], 0.38, label=f"{model} model")
        b.bar(x + (k - 0.5) * 0.38, 100 * d["mean_error_m"], 0.38, label=f"{model} model")
    for ax, ylabel in ((a, "success (%)"), (b, "mean landing error (cm)")):
        ax.set_xticks(x, labels)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3, axis="y")
        ax.legend(fontsize=8)
    a.set_ylim(max(0.0, float(ev["success_rate"].min()) - 10), 100.5)
    for t in throws:
        c.plot(t.time - t.time[0], t.qd[:, 1], lw=1, label=f"{t.policy}, planned on {t.model}: lands "
               f"{100 * (t.replayed_x['identified'] - target[0]):+.1f} cm")
    c.set_xlabel("time (s)")
    c.set_ylabel("shoulder velocity command (rad/s)")
    c.set_title("planned streams; landing on the identified model vs target", fontsize=9)
    c.legend(fontsize=7)
    c.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def text(ev: pd.DataFrame, pl: pd.DataFrame, cands: dict[str, Any], target: tuple[float, float],
         obj: str) -> tuple[str, dict[str, Any]]:
    """The markdown and the summary numbers (success cost, recovered share, landing shift)."""
    s = ev.set_index(["policy", "model"])["success_rate"]
    first = ev["policy"].iloc[0]
    cost = float(s[(first, "nominal")] - s[(first, "identified")])
    summary: dict[str, Any] = {"success_cost_points": round(cost, 2)}
    lines = ["# What the identified model does to the throw", "",
             "## Evaluation (the same configurations under each model)", "",
             markdown_table(ev.drop(columns=["part"])), "",
             f"The identified model costs the policy {cost:.2f} points of success."]
    if len(ev["policy"].unique()) > 1:
        tuned = ev["policy"].unique()[1]
        gain = float(s[(tuned, "identified")] - s[(first, "identified")])
        recovered = gain / cost if cost > 0 else math.nan
        summary.update(finetuned_gain_points=round(gain, 2), recovered_share=None if math.isnan(recovered)
                       else round(recovered, 3))
        lines.append(f"The fine-tuned policy gains {gain:+.2f} points under it"
                     + (f": {100 * recovered:.0f} % of the cost recovered." if cost > 0 else "."))
    p0 = pl.iloc[0]
    shift = float(p0["replayed_identified_x_m"] - p0["replayed_nominal_x_m"])
    summary.update(nominal_plan_predicted_x_m=float(p0["predicted_x_m"]),
                   nominal_plan_on_identified_x_m=float(p0["replayed_identified_x_m"]),
                   nominal_plan_landing_shift_m=round(shift, 4), nominal_plan_candidates=cands)
    lines += ["", f"## A planned throw: `{obj}` to r = {target[0]} m, z = {target[1]} m", "",
              markdown_table(pl.drop(columns=["part"])), "",
              f"Planned on the nominal model, the stream lands {100 * shift:+.1f} cm from where the nominal model "
              f"puts it when the identified robot plays it ({p0['replayed_identified_x_m']:.3f} m against "
              f"{p0['replayed_nominal_x_m']:.3f} m; target {target[0]} m). Over all "
              f"{cands['predicted_success']} of its {cands['candidates']} candidates that the nominal model predicts "
              f"to succeed, the identified robot moves the landing by {100 * cands['median_abs_shift_m']:.1f} cm "
              f"(median; up to {100 * cands['max_abs_shift_m']:.1f} cm), and "
              f"{cands['within_success_radius_on_identified']} still land within the success radius "
              f"({cands['success_radius_m']} m)."]
    for r in pl.iloc[1:].itertuples():
        miss = 100 * (r.replayed_identified_x_m - target[0])
        lines.append(f"- {r.policy}, planned on the {r.model} model: lands {miss:+.1f} cm from the target on the "
                     f"identified model; its command differs from the nominal plan's by up to "
                     f"{r.max_dq_vs_nominal_plan_rad:.3f} rad, {r.max_dqd_vs_nominal_plan_rad_s:.3f} rad/s.")
    return "\n".join(lines) + "\n", summary
