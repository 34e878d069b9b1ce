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
from kmpgym.plots import have_matplotlib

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
        if have_matplotlib():
            figures(demos, fits, adapted, (start, end), out)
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


TIME_SCALE = 4e-4
"""Seconds of the time axis per N/m of an ellipse semi-axis in Figs. 5 and 8 (100 N/m = 0.04 s):
ellipse sizes are the stiffness itself, so a stiffer matrix is a larger ellipse."""


def _along_time(ax, t, profile, every, y=0.0, **kw):  # type: ignore[no-untyped-def]
    line = None
    for i in range(0, len(t), every):
        line = draw_ellipse(ax, (t[i], y), profile[i], TIME_SCALE, sqrt=False, **kw)
    return line


def _time_axes(ax, title: str) -> None:  # type: ignore[no-untyped-def]
    from kmpgym.plots import add_scale_bar

    ax.set(title=title, xlabel="t (s)", aspect="equal", yticks=[])
    add_scale_bar(ax, 100 * TIME_SCALE, "100 N/m", loc="lower right")


ROW_GAP = 0.085
"""Vertical distance (time-axis units) between the rows of Fig. 5."""


def figures(demos: MsdDemos, fits: dict, adapted: F64, targets: tuple[F64, F64], out: Path) -> None:  # type: ignore[type-arg]
    plt = pyplot()
    t = demos.time
    fit = fits[("paper", "force", "cholesky")]
    every = max(1, len(t) // 16)
    fig, ax = plt.subplots(figsize=(10, 3.6))
    handles = []
    for row, (label, key, color) in enumerate(
        [("demonstrations", None, "0.45"), ("GMR", "gmr", "tab:green"), ("KMP", "kmp", "tab:red")]
    ):
        y = -row * ROW_GAP
        if key is None:
            for d in demos.stiffness:
                line = _along_time(ax, t, d, every, y, color=color, lw=0.7)
        else:
            for d in demos.stiffness:  # the demonstrations, faint, under each reproduction
                _along_time(ax, t, d, every, y, color="0.85", lw=0.7)
            line = _along_time(ax, t, fit[key][0], every, y, color=color, lw=1.4)
        line.set_label(label)
        handles.append(line)
        ax.text(t[0] - 0.1, y, label, ha="right", va="center", fontsize=9, color=color)
    ax.set_xlim(t[0] - 0.42, t[-1] + 0.1)
    ax.legend(handles=handles, fontsize=8, loc="upper center", ncol=3, bbox_to_anchor=(0.5, -0.5))
    _time_axes(ax, "Fig. 5: MSD stiffness along time (force input, Cholesky, paper settings)")
    fig.tight_layout()
    fig.savefig(out / "msd_fig5.png", dpi=90, bbox_inches="tight")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 3.6))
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
        ax.bar(np.arange(3) + j * width, vals, width, label=f"{mapping} mapping")
    ax.set_xticks(np.arange(3) + width / 2, METRICS)
    ax.set(
        title="Fig. 6: KMP's mean distance to the demonstrations (paper settings)",
        ylabel="distance (dimensionless)",
        xlabel="metric",
    )
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "msd_fig6.png", dpi=90, bbox_inches="tight")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 3.6))
    for method, color in (("gmr", "tab:green"), ("kmp", "tab:red")):
        d = per_demo_distance(demos.stiffness, fit[method], "log_euclidean")
        ax.plot(np.arange(1, len(d) + 1), d, "o-", color=color, label=method.upper())
    ax.set(
        title="Fig. 7: log-Euclidean distance to each demonstration",
        xlabel="demonstration",
        ylabel="mean distance (dimensionless)",
    )
    ax.legend()
    fig.tight_layout()
    fig.savefig(out / "msd_fig7.png", dpi=90, bbox_inches="tight")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(10, 2.8))
    grey = None
    for d in demos.stiffness:
        grey = _along_time(ax, t, d, every, color="0.75", lw=0.7)
    red = _along_time(ax, t, adapted, every, color="tab:red", lw=1.3)
    gold = None
    for tt, k in zip((t[0], t[-1]), targets, strict=True):
        gold = draw_ellipse(ax, (tt, 0.0), k, TIME_SCALE, sqrt=False, color="goldenrod", lw=2.4)
    assert grey is not None and gold is not None
    grey.set_label("demonstrations")
    red.set_label("KMP adapted (time input, Cholesky)")
    gold.set_label("new start and end stiffness")
    ax.legend(
        handles=[grey, red, gold],
        fontsize=8,
        loc="upper center",
        ncol=3,
        bbox_to_anchor=(0.5, -0.35),
    )
    _time_axes(ax, "Fig. 8: adaptation to a new start and end stiffness")
    fig.tight_layout()
    fig.savefig(out / "msd_fig8.png", dpi=90, bbox_inches="tight")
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
