"""Learn a stiffness skill from built-in synthetic demonstrations, adapt it, print distances.

    python -m kmpgym.quickstart [--mapping riemannian|cholesky] [--seed 0]

Five noisy demonstrations of a 2×2 stiffness R(θ) diag(500, 100) R(θ)ᵀ rotating from θ = 0
to π/2 over t ∈ [0, 1]; GMM (5 components) → GMR → KMP; then a via-point at t = 0.5 and a
new end-point, and the affine-invariant distances that show the adaptation.
"""

from __future__ import annotations

import argparse

import numpy as np

from kmpgym import SpdSkill, spd
from kmpgym.datasets import rotating_stiffness, rotation_2d


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mapping", choices=["riemannian", "cholesky"], default="riemannian")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    demos = rotating_stiffness(n_demos=5, n_steps=100, seed=args.seed)
    t = demos.inputs[0]
    skill = SpdSkill.learn(demos.inputs, demos.spd, mapping=args.mapping, n_components=5)
    prior = skill.predict(t)
    err = np.mean([spd.distance(demos.spd[k], prior) for k in range(len(demos.spd))])
    print(f"learned {skill!r}")
    print(f"reproduction: mean affine-invariant distance to the demonstrations {err:.4f}")

    via = rotation_2d(0.2) @ np.diag([900.0, 80.0]) @ rotation_2d(0.2).T
    end = np.diag([150.0, 150.0])
    skill.adapt([[0.5], [1.0]], np.stack([via, end]), covariances=1e-10)
    adapted = skill.predict(t)
    at = skill.predict([[0.5], [1.0]])
    print("adapted to a via-point at t=0.5 and a new end-point at t=1.0:")
    print(f"  distance to the via-point  {spd.distance(at[0], via):.2e}")
    print(f"  distance to the end-point  {spd.distance(at[1], end):.2e}")
    moved = np.asarray(spd.distance(prior, adapted))
    print(
        f"  profile change: max {moved.max():.3f} at t={t[np.argmax(moved), 0]:.2f}, "
        f"mean {moved.mean():.3f}"
    )
    print(
        f"  every predicted matrix SPD: {bool(np.all(spd.is_spd(adapted)))}; "
        f"smallest eigenvalue {np.linalg.eigvalsh(adapted).min():.1f} N/m"
    )


if __name__ == "__main__":
    main()
