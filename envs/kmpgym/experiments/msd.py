"""Variable stiffness of a 2-D mass–spring–damper (paper, sections 6.2–6.3, Figs. 5–8).

    python -m kmpgym.experiments.msd [--out DIR] [--seed 0] [--demos 5] [--steps 100]

A unit mass starts at rest at (5, 0) with a horizontally aligned stiffness ellipsoid;
external forces drive it while the stiffness rotates (RᵀKR) until it is vertical. Several
noisy demonstrations are learned with input = external force (as in the paper) and with
input = time, under the Cholesky and the Riemannian mapping, by KMP (σf² = 1, r = 30, λ = 1,
4 Gaussians: the paper's settings) and by GMR alone; then the KMP (time input, Cholesky, as
in Fig. 8) is adapted to new start and end stiffness. Prints the tables, writes ``msd.json``
and the figures ``msd_fig5.png`` … ``msd_fig8.png``.
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from kmpgym import Gmm, SpdSkill, spd
from kmpgym.datasets import rotation_2d
from kmpgym.experiments.common import (
    F64,
    METRICS,
    draw_ellipse,
    per_demo_distance,
    pyplot,
    roughness,
)

DURATION = 2.0
EIGENVALUES = (150.0, 30.0)
"""Stiffness eigenvalues (N/m): the major axis starts horizontal, ends vertical."""
REST = np.array([5.0, 0.0])
PAPER: dict[str, Any] = {
    "n_components": 4,
    "sigma_f2": 1.0,
    "r": 30.0,
    "lam": 1.0,
    "center_outputs": False,
}
"""The paper's KMP settings (section 6.2), exactly."""


@dataclass(frozen=True)
class MsdDemos:
    time: F64  # [T]
    force: F64  # [L, T, 2]
    stiffness: F64  # [L, T, 2, 2]
    position: F64  # [L, T, 2]


def simulate(n_demos: int = 5, steps: int = 100, seed: int = 0) -> MsdDemos:
    """Seeded demonstrations: stiffness profile, external force and the mass's motion."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0.0, DURATION, steps)
    s = t / DURATION
    dt = t[1] - t[0]
    forces, stiffs, positions = [], [], []
    for _ in range(n_demos):
        theta = 0.5 * np.pi * s + 0.08 * rng.normal() * np.sin(np.pi * s)
        scale = np.exp(0.08 * rng.normal(size=2)[None, :] * np.sin(np.pi * s)[:, None])
        r = rotation_2d(theta)
        k = np.einsum("tij,tj,tkj->tik", r, np.asarray(EIGENVALUES) * scale, r)
        k = 0.5 * (k + np.swapaxes(k, 1, 2))
        amp = 1.0 + 0.05 * rng.normal(size=2)
        f = np.stack([amp[0] * s, 0.5 * amp[1] * np.sin(np.pi * s)], axis=1)
        x, v = REST.copy(), np.zeros(2)
        path = np.empty((steps, 2))
        for i in range(steps):
            path[i] = x
            damping = 2.0 * np.sqrt(np.trace(k[i]) / 2.0)
            a = -k[i] @ (x - REST) - damping * v + f[i]
            v = v + dt * a  # semi-implicit Euler
            x = x + dt * v
        forces.append(f)
        stiffs.append(k)
        positions.append(path)
    return MsdDemos(t, np.stack(forces), np.stack(stiffs), np.stack(positions))


def learn_and_reproduce(
    demos: MsdDemos, input_kind: str, mapping: str, settings: dict[str, Any]
) -> dict[str, Any]:
    """KMP and GMR reproductions of every demonstration (at that demonstration's inputs)."""
    n_demos, steps = demos.force.shape[:2]
    if input_kind == "force":
        inputs = demos.force
    else:
        inputs = np.broadcast_to(demos.time[None, :, None], (n_demos, steps, 1)).copy()
    skill = SpdSkill.learn(inputs, demos.stiffness, mapping=mapping, **settings)
    kmp = [skill.predict(x) for x in inputs]
    # GMR alone: the same EM on the same Euclidean data, regressed at the same inputs.
    b = inputs.shape[2]
    euclid = np.stack([skill.to_euclidean(k) for k in demos.stiffness])
    data = np.concatenate([inputs, euclid], axis=2).reshape(n_demos * steps, -1)
    gmm = Gmm(settings.get("n_components", 4), seed=settings.get("seed", 0)).fit(data)
    out_dims = list(range(b, data.shape[1]))
    gmr = [skill.from_euclidean(gmm.regress(x, list(range(b)), out_dims)[0]) for x in inputs]
    return {"skill": skill, "kmp": kmp, "gmr": gmr}


def run(
    n_demos: int = 5, steps: int = 100, seed: int = 0, out: Path | None = None
) -> dict[str, Any]:
    demos = simulate(n_demos, steps, seed)
    results: dict[str, Any] = {"settings": PAPER, "n_demos": n_demos, "steps": steps}
    accuracy: dict[str, Any] = {}
    fits: dict[tuple[str, str, str], dict[str, Any]] = {}
    variants = {"paper": PAPER, "scaled_sigma_f2": {**PAPER, "sigma_f2": None}}
    for variant, settings in variants.items():
        for input_kind in ("force", "time"):
            for mapping in ("cholesky", "riemannian"):
                fit = learn_and_reproduce(demos, input_kind, mapping, settings)
                fits[(variant, input_kind, mapping)] = fit
                key = f"{variant}/{input_kind}/{mapping}"
                entry: dict[str, Any] = {"sigma_f2": fit["skill"].sigma_f2}
                for method in ("kmp", "gmr"):
                    profiles = np.stack(fit[method])
                    entry[method] = {
                        "mean_distance": {
                            m: float(
                                np.mean(
                                    [
                                        np.mean(np.asarray(spd.distance(d, p, m)))
                                        for d, p in zip(demos.stiffness, profiles, strict=True)
                                    ]
                                )
                            )
                            for m in METRICS
                        },
                        "per_demo_log_euclidean": per_demo_distance(
                            demos.stiffness, list(profiles), "log_euclidean"
                        ),
                        "roughness": float(np.mean([roughness(p) for p in profiles])),
                        "min_eigenvalue": float(np.linalg.eigvalsh(profiles).min()),
                        "all_spd": bool(np.all(spd.is_spd(profiles.reshape(-1, 2, 2)))),
                    }
                accuracy[key] = entry
    results["accuracy"] = accuracy

    # Adaptation (Fig. 8): time input, Cholesky, new start and end stiffness.
    start = rotation_2d(np.pi / 4) @ np.diag([250.0, 40.0]) @ rotation_2d(np.pi / 4).T
    end = rotation_2d(-np.pi / 8) @ np.diag([60.0, 220.0]) @ rotation_2d(-np.pi / 8).T
    skill = fits[("paper", "time", "cholesky")]["skill"]
    skill.adapt([[0.0], [DURATION]], np.stack([start, end]), covariances=1e-10)
    adapted = skill.predict(demos.time[:, None])
    results["adaptation"] = {
        "start_error_affine_invariant": float(spd.distance(adapted[0], start)),
        "end_error_affine_invariant": float(spd.distance(adapted[-1], end)),
        "min_eigenvalue": float(np.linalg.eigvalsh(adapted).min()),
        "all_spd": bool(np.all(spd.is_spd(adapted))),
        "mid_distance_to_prior": float(
            spd.distance(
                adapted[steps // 2], fits[("paper", "time", "cholesky")]["kmp"][0][steps // 2]
            )
        ),
    }
    skill.clear_adaptation()
    results["claims"] = claims(accuracy)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "msd.json").write_text(json.dumps(results, indent=2))
        try:
            figures(demos, fits, adapted, (start, end), out)
        except ImportError:
            pass
    return results


def claims(acc: dict[str, Any]) -> dict[str, Any]:
    """The paper's claims, checked on the measured numbers (force input, as in the paper)."""
    out = {}
    for variant in ("paper", "scaled_sigma_f2"):
        chol = acc[f"{variant}/force/cholesky"]["kmp"]["mean_distance"]
        riem = acc[f"{variant}/force/riemannian"]["kmp"]["mean_distance"]
        kmp = acc[f"{variant}/force/cholesky"]["kmp"]
        gmr = acc[f"{variant}/force/cholesky"]["gmr"]
        out[variant] = {
            "riemannian_more_accurate_than_cholesky": all(riem[m] < chol[m] for m in METRICS),
            "kmp_as_accurate_as_gmr": kmp["mean_distance"]["log_euclidean"]
            <= 1.1 * gmr["mean_distance"]["log_euclidean"],
            "kmp_smoother_than_gmr": kmp["roughness"] < gmr["roughness"],
        }
    return out


def figures(demos: MsdDemos, fits: dict, adapted: F64, targets: tuple[F64, F64], out: Path) -> None:  # type: ignore[type-arg]
    plt = pyplot()
    t = demos.time
    fit = fits[("paper", "force", "cholesky")]
    fig, axes = plt.subplots(2, 1, figsize=(10, 6))
    for i in range(0, len(t), 6):
        for d in demos.stiffness:
            draw_ellipse(axes[0], (t[i] * 40, 0), d[i], 0.08, color="0.75", lw=0.8)
        draw_ellipse(axes[0], (t[i] * 40, 0), fit["gmr"][0][i], 0.08, color="tab:green", lw=1)
        draw_ellipse(axes[0], (t[i] * 40, 0), fit["kmp"][0][i], 0.08, color="tab:red", lw=1)
        p = demos.position[0, i]
        for d in demos.stiffness:
            draw_ellipse(axes[1], p, d[i], 2e-4, color="0.75", lw=0.8)
        draw_ellipse(axes[1], p, fit["kmp"][0][i], 2e-4, color="tab:red", lw=1)
    axes[0].set(
        title="Fig. 5: stiffness over time (gray demos, green GMR, red KMP)",
        aspect="equal",
        xlabel="t × 40",
    )
    axes[1].plot(demos.position[0, :, 0], demos.position[0, :, 1], color="k", lw=0.5)
    axes[1].set(title="along the MSD trajectory", aspect="equal", xlabel="x (m)", ylabel="y (m)")
    fig.tight_layout()
    fig.savefig(out / "msd_fig5.png", dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4))
    width = 0.35
    for j, mapping in enumerate(("cholesky", "riemannian")):
        vals = [
            np.mean(
                [
                    np.mean(np.asarray(spd.distance(d, p, m)))
                    for d, p in zip(
                        demos.stiffness, fits[("paper", "force", mapping)]["kmp"], strict=True
                    )
                ]
            )
            for m in METRICS
        ]
        ax.bar(np.arange(3) + j * width, vals, width, label=mapping)
    ax.set_xticks(np.arange(3) + width / 2, METRICS)
    ax.set(title="Fig. 6: mean distance to the demonstrations (KMP, paper settings)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "msd_fig6.png", dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4))
    for method, color in (("gmr", "tab:green"), ("kmp", "tab:red")):
        d = per_demo_distance(demos.stiffness, fit[method], "log_euclidean")
        ax.plot(np.arange(1, len(d) + 1), d, "o-", color=color, label=method.upper())
    ax.set(title="Fig. 7: per-demonstration log-Euclidean distance", xlabel="demonstration")
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "msd_fig7.png", dpi=100)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(10, 3))
    for i in range(0, len(t), 5):
        for d in demos.stiffness:
            draw_ellipse(ax, (t[i] * 40, 0), d[i], 0.08, color="0.75", lw=0.8)
        draw_ellipse(ax, (t[i] * 40, 0), adapted[i], 0.08, color="tab:red", lw=1)
    for tt, k in zip((t[0], t[-1]), targets, strict=True):
        draw_ellipse(ax, (tt * 40, 0), k, 0.08, color="gold", lw=2)
    ax.set(title="Fig. 8: adaptation to new start and end stiffness (yellow)", aspect="equal")
    fig.tight_layout()
    fig.savefig(out / "msd_fig8.png", dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("runs/msd"))
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--demos", type=int, default=5)
    parser.add_argument("--steps", type=int, default=100)
    args = parser.parse_args(argv)
    res = run(args.demos, args.steps, args.seed, args.out)
    print("mean distance to the demonstrations (KMP | GMR), input × mapping:")
    print(
        "| settings | input | mapping | σf² | log-Euclidean | affine-invariant | JBLD | roughness |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for key, e in res["accuracy"].items():
        variant, inp, mapping = key.split("/")
        k, g = e["kmp"], e["gmr"]
        cells = " | ".join(
            f"{k['mean_distance'][m]:.4f} \\| {g['mean_distance'][m]:.4f}" for m in METRICS
        )
        print(
            f"| {variant} | {inp} | {mapping} | {e['sigma_f2']:.3g} | {cells} | "
            f"{k['roughness']:.4f} \\| {g['roughness']:.4f} |"
        )
    a = res["adaptation"]
    print(
        f"adaptation (time, Cholesky): start error {a['start_error_affine_invariant']:.2e}, "
        f"end error {a['end_error_affine_invariant']:.2e}, all SPD {a['all_spd']}"
    )
    print("paper's claims on these numbers (force input):")
    for variant, c in res["claims"].items():
        print(f"  {variant}: " + ", ".join(f"{k}={v}" for k, v in c.items()))
    print(f"written: {args.out / 'msd.json'} and figures")


if __name__ == "__main__":
    main()
