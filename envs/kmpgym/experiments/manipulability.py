"""Manipulability transfer from a 3-DoF teacher to a 5-DoF learner (paper, section 6.1).

    python -m kmpgym.experiments.manipulability [--out DIR] [--seed 0] [--steps 80]

A planar 3-DoF teacher tracks an L-shaped path (4 noisy demonstrations) and records its
manipulability ellipsoids. We use Υ = J Jᵀ (J the 2×n position Jacobian): the ellipsoid
{ṡ = J q̇ : ‖q̇‖ ≤ 1} is {ṡ : ṡᵀ (J Jᵀ)⁻¹ ṡ ≤ 1}, so its shape matrix is J Jᵀ. The paper writes
(J Jᵀ)⁺, the matrix of that quadratic form; the code it builds on (Jaquier et al.) learns
and tracks J Jᵀ, which is what the JBLD cost of eq. 19 compares, so we do too.

The profile is learned with input = Cartesian position (4 Gaussians; KMP σf² = 1, r = 50,
λ = 1; Cholesky mapping; outputs centred, see ``PAPER``). A planar 5-DoF learner then
tracks the path with the manipulability-tracking controller of eqs. 18–19, in its kinematic
form

    q̇ = J⁺ (ṡ_d + k_p (s_d − s)) − α (I − J⁺ J) ∇_q g(q),
    g(q) = logdet((Υ_d + Υ(q)) / 2) − ½ logdet(Υ_d Υ(q))     (the squared JBLD),

(the paper's torque form with the inertia-weighted pseudo-inverse reduces to this for unit
inertia; ∇g by central differences). Scenarios: reproduction; 1 to 5 via-manipulability
ellipsoids that differ from the demonstrations; a new path with 5 via ellipsoids. Each runs
with tracking (α > 0) and without it (α = 0: plain path tracking).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from kmpgym import SpdSkill, spd
from kmpgym.datasets import rotation_2d
from kmpgym.experiments.common import F64, draw_ellipse, pyplot
from kmpgym.plots import have_matplotlib

TEACHER_LINKS = np.array([1.0, 1.0, 1.0])
LEARNER_LINKS = np.array([0.6, 0.6, 0.6, 0.6, 0.6])
PAPER: dict[str, Any] = {
    "n_components": 4,
    "sigma_f2": 1.0,
    "r": 50.0,
    "lam": 1.0,
    "center_outputs": True,
}
"""The paper's KMP settings; outputs centred (kmpgym's default) so that the new path, which
leaves the demonstrated positions, decays to the mean manipulability instead of to the
singular 0 of the Cholesky mapping (with centring off its distances were ~4x larger)."""
ALPHA = 3.0
"""Gain of the manipulability gradient in the nullspace."""
VIA_COVARIANCE = 1e-8


def fk(q: F64, links: F64) -> F64:
    angles = np.cumsum(q)
    return np.array([np.sum(links * np.cos(angles)), np.sum(links * np.sin(angles))])


def joints(q: F64, links: F64) -> F64:
    """Base, joint and tip positions, [n + 1, 2]."""
    angles = np.cumsum(q)
    steps = np.stack([links * np.cos(angles), links * np.sin(angles)], axis=1)
    return np.vstack([np.zeros(2), np.cumsum(steps, axis=0)])


def jacobian(q: F64, links: F64) -> F64:
    angles = np.cumsum(q)
    sx = links * np.sin(angles)
    cx = links * np.cos(angles)
    # d tip / d q_i sums the links from i on.
    return np.stack([-np.cumsum(sx[::-1])[::-1], np.cumsum(cx[::-1])[::-1]])


def manipulability(q: F64, links: F64) -> F64:
    j = jacobian(q, links)
    return j @ j.T


def l_path(steps: int, corner: F64 | None = None, size: float = 1.2) -> F64:
    """Down from corner + (0, size) to the corner, then right to corner + (size, 0)."""
    c = np.array([1.0, 1.0]) if corner is None else np.asarray(corner, float)
    half = steps // 2
    down = np.linspace(c + np.array([0.0, size]), c, half, endpoint=False)
    right = np.linspace(c, c + np.array([size, 0.0]), steps - half)
    return np.vstack([down, right])


def track(
    path: F64,
    links: F64,
    q0: F64,
    desired: F64 | None = None,
    alpha: float = 0.0,
    substeps: int = 20,
    kp: float = 20.0,
    dt: float = 0.01,
    posture: F64 | None = None,
) -> tuple[F64, F64]:
    """Follows ``path`` (one waypoint per step, ``substeps`` control steps each); with
    ``desired`` manipulabilities and ``alpha`` > 0, also descends the JBLD cost in the
    nullspace. Returns joint angles [T, n] and actual manipulability [T, 2, 2]."""
    q = q0.astype(float).copy()
    n = len(q)
    qs, ups = [], []
    for t, target in enumerate(path):
        for _ in range(substeps):
            j = jacobian(q, links)
            jp = np.linalg.pinv(j)
            err = target - fk(q, links)
            dq = jp @ (kp * err)
            null = np.eye(n) - jp @ j
            if desired is not None and alpha > 0:
                dq -= alpha * null @ cost_gradient(q, links, desired[t])
            elif posture is not None:
                dq += null @ (posture - q)
            q = q + dt * dq
        qs.append(q.copy())
        ups.append(manipulability(q, links))
    return np.array(qs), np.array(ups)


def cost_gradient(q: F64, links: F64, target: F64, eps: float = 1e-6) -> F64:
    g = np.zeros_like(q)
    for i in range(len(q)):
        dq = np.zeros_like(q)
        dq[i] = eps
        plus = spd.distance(target, manipulability(q + dq, links), "jbld_squared")
        minus = spd.distance(target, manipulability(q - dq, links), "jbld_squared")
        g[i] = (float(plus) - float(minus)) / (2 * eps)  # type: ignore[arg-type]
    return g


def ik(target: F64, links: F64, q0: F64) -> F64:
    q = q0.astype(float).copy()
    for _ in range(500):
        j = jacobian(q, links)
        err = target - fk(q, links)
        if np.linalg.norm(err) < 1e-10:
            break
        q += j.T @ np.linalg.solve(j @ j.T + 1e-6 * np.eye(2), err)
    return q


TEACHER_Q0 = np.array([0.3, 1.2, 0.9])
LEARNER_Q0 = np.array([0.2, 0.6, 0.6, 0.5, 0.4])


def demonstrations(n_demos: int, steps: int, seed: int) -> tuple[F64, F64, F64]:
    """Teacher positions [L, T, 2], manipulabilities [L, T, 2, 2] and joint angles [L, T, 3]."""
    rng = np.random.default_rng(seed)
    positions, ups, joint_angles = [], [], []
    for _ in range(n_demos):
        base = l_path(steps)
        wobble = 0.02 * rng.normal(size=2)[None, :] * np.sin(np.linspace(0, np.pi, steps))[:, None]
        path = base + wobble
        q0 = ik(path[0], TEACHER_LINKS, TEACHER_Q0 + 0.05 * rng.normal(size=3))
        qs, up = track(path, TEACHER_LINKS, q0, posture=q0)
        positions.append(np.array([fk(q, TEACHER_LINKS) for q in qs]))
        ups.append(up)
        joint_angles.append(qs)
    return np.stack(positions), np.stack(ups), np.stack(joint_angles)


def via_targets(skill: SpdSkill, points: F64) -> F64:
    """Via ellipsoids unlike the demonstrations: the prior's ellipse turned by 60° and
    made rounder and larger (more manipulability in the direction the teacher had least)."""
    prior = skill.predict(points)
    out = []
    for k in prior:
        w = np.linalg.eigvalsh(k)
        r = rotation_2d(np.pi / 3)
        out.append(r @ np.diag([1.2 * w[1], 0.8 * w[1]]) @ r.T)
    return np.stack(out)


def scenario(skill: SpdSkill, path: F64, via_idx: list[int], q0: F64) -> dict[str, Any]:
    skill.clear_adaptation()
    vias = None
    if via_idx:
        vias = via_targets(skill, path[via_idx])
        skill.adapt(path[via_idx], vias, covariances=VIA_COVARIANCE)
    desired = skill.predict(path)
    skill.clear_adaptation()
    out: dict[str, Any] = {"desired_all_spd": bool(np.all(spd.is_spd(desired)))}
    runs = {}
    for label, alpha in (("tracking", ALPHA), ("no_tracking", 0.0)):
        qs, actual = track(path, LEARNER_LINKS, q0, desired, alpha, posture=q0)
        dist = np.asarray(spd.distance(desired, actual, "jbld"))
        runs[label] = (qs, actual)
        tip = np.array([fk(q, LEARNER_LINKS) for q in qs])
        out[label] = {
            "mean_jbld": float(dist.mean()),
            "mean_affine_invariant": float(np.mean(spd.distance(desired, actual))),
            "path_error_max": float(np.linalg.norm(tip - path, axis=1).max()),
            "via_jbld": [float(dist[i]) for i in via_idx],
        }
    if vias is not None:
        out["via_error_of_desired_profile"] = [
            float(spd.distance(desired[i], v)) for i, v in zip(via_idx, vias, strict=True)
        ]
    out["_arrays"] = {"desired": desired, "runs": runs, "vias": vias, "via_idx": via_idx}
    return out


def run(steps: int = 80, seed: int = 0, out: Path | None = None) -> dict[str, Any]:
    positions, ups, teacher_joints = demonstrations(4, steps, seed)
    skill = SpdSkill.learn(positions, ups, mapping="cholesky", **PAPER)
    path = positions.mean(axis=0)
    q0 = ik(path[0], LEARNER_LINKS, LEARNER_Q0)
    scenarios: dict[str, Any] = {"reproduction": scenario(skill, path, [], q0)}
    candidates = [int(steps * f) for f in (0.15, 0.35, 0.55, 0.7, 0.85)]
    for k in range(1, 6):
        scenarios[f"via_{k}"] = scenario(skill, path, candidates[:k], q0)
    new_path = l_path(steps, corner=np.array([1.2, 0.7]), size=1.1)
    q_new = ik(new_path[0], LEARNER_LINKS, LEARNER_Q0)
    scenarios["new_path_5_via"] = scenario(skill, new_path, candidates, q_new)
    arrays = {k: v.pop("_arrays") for k, v in scenarios.items()}
    results = {
        "definition": "J J^T",
        "settings": PAPER,
        "alpha": ALPHA,
        "demos_all_spd": bool(np.all(spd.is_spd(ups.reshape(-1, 2, 2)))),
        "scenarios": scenarios,
    }
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "manipulability.json").write_text(json.dumps(results, indent=2))
        if have_matplotlib():
            figures(positions, ups, path, new_path, arrays, out, teacher_joints)
    return results


SHAPE_SCALE = 0.08
"""m per √(m²) of the manipulability ellipses: {ṡ : ṡᵀ(JJᵀ)⁻¹ṡ ≤ 1} drawn at 0.08 m per m/s."""


def _arm(ax, q, links, color, alpha):  # type: ignore[no-untyped-def]
    j = joints(q, links)
    return ax.plot(j[:, 0], j[:, 1], "-o", color=color, lw=1.4, ms=3, alpha=alpha)[0]


def figures(positions, ups, path, new_path, arrays, out: Path, teacher_joints) -> None:  # type: ignore[no-untyped-def]
    from matplotlib.lines import Line2D

    from kmpgym.plots import add_scale_bar

    plt = pyplot()
    names = ["reproduction", "via_3", "via_5", "new_path_5_via"]
    fig, axes = plt.subplots(1, len(names) + 1, figsize=(3.3 * (len(names) + 1), 3.9))
    ax = axes[0]
    for p, u in zip(positions, ups, strict=True):
        ax.plot(p[:, 0], p[:, 1], color="0.6", lw=0.8)
        for i in range(0, len(p), 10):
            draw_ellipse(ax, p[i], u[i], SHAPE_SCALE, color="0.55", lw=0.7)
    for i in range(0, len(teacher_joints[0]), 26):
        _arm(ax, teacher_joints[0][i], TEACHER_LINKS, "tab:brown", 0.7)
    ax.set(
        title="(a) 3-DoF teacher: demonstrations", aspect="equal", xlabel="x (m)", ylabel="y (m)"
    )
    for ax, name in zip(axes[1:], names, strict=True):
        a = arrays[name]
        pth = new_path if name.startswith("new") else path
        qs, actual = a["runs"]["tracking"]
        ax.plot(pth[:, 0], pth[:, 1], color="0.6", lw=0.8)
        for i in range(0, len(pth), 10):
            draw_ellipse(ax, pth[i], a["desired"][i], SHAPE_SCALE, color="tab:purple", lw=0.8)
            draw_ellipse(ax, pth[i], actual[i], SHAPE_SCALE, color="tab:green", lw=0.8)
        if a["vias"] is not None:
            for i, v in zip(a["via_idx"], a["vias"], strict=True):
                draw_ellipse(ax, pth[i], v, SHAPE_SCALE, color="tab:red", lw=2.0)
        for i in range(0, len(pth), 26):
            _arm(ax, qs[i], LEARNER_LINKS, "0.25", 0.55)
        ax.set(title=f"(b) 5-DoF learner: {name.replace('_', ' ')}", aspect="equal", xlabel="x (m)")
    add_scale_bar(axes[-1], SHAPE_SCALE, "1 m/s", loc="lower right")
    legend = [
        Line2D([], [], color="0.55", label="demonstrated (teacher)"),
        Line2D([], [], color="tab:purple", label="desired (KMP)"),
        Line2D([], [], color="tab:green", label="actual (learner, with tracking)"),
        Line2D([], [], color="tab:red", lw=2, label="via ellipsoids"),
        Line2D([], [], color="0.25", marker="o", ms=3, label="arm (links, joints)"),
    ]
    fig.legend(handles=legend, loc="lower center", ncol=5, fontsize=8)
    fig.suptitle("Fig. 3: manipulability transfer (ellipses: velocities reachable with |q̇| ≤ 1)")
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    fig.savefig(out / "manipulability_fig3.png", dpi=80, bbox_inches="tight")
    plt.close(fig)

    a = arrays["via_5"]
    fig, axes = plt.subplots(1, 4, figsize=(12, 3.0))
    for d, ax in enumerate(axes):
        for k, (i, v) in enumerate(zip(a["via_idx"], a["vias"], strict=True)):
            draw_ellipse(ax, (k, 0), ups[d, i], 0.3, color="0.5", lw=1)
            draw_ellipse(ax, (k, 0), v, 0.3, color="tab:red", lw=1.4)
        ax.set(
            title=f"demonstration {d + 1}",
            aspect="equal",
            xlabel="via point",
            yticks=[],
            xticks=range(len(a["via_idx"])),
        )
    fig.legend(
        handles=[
            Line2D([], [], color="0.5", label="demonstrated manipulability"),
            Line2D([], [], color="tab:red", label="via ellipsoid (turned 60°, rounder)"),
        ],
        loc="lower center",
        ncol=2,
        fontsize=8,
    )
    fig.suptitle("Fig. 4: the via ellipsoids against the demonstrations at the same points")
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    fig.savefig(out / "manipulability_fig4.png", dpi=80, bbox_inches="tight")
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/manipulability"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=80)
    args = parser.parse_args(argv)
    res = run(args.steps, args.seed, args.out)
    print("distance between desired and actual manipulability along the path (JBLD):")
    print("| scenario | with tracking | without tracking | at the vias, with | without |")
    print("|---|---|---|---|---|")
    for name, s in res["scenarios"].items():
        t, n = s["tracking"], s["no_tracking"]
        vt = f"{np.mean(t['via_jbld']):.3f}" if t["via_jbld"] else "-"
        vn = f"{np.mean(n['via_jbld']):.3f}" if n["via_jbld"] else "-"
        print(f"| {name} | {t['mean_jbld']:.3f} | {n['mean_jbld']:.3f} | {vt} | {vn} |")
    print(f"written: {args.out / 'manipulability.json'} and figures")


if __name__ == "__main__":
    main()
