"""Regenerates the README's figures (small PNGs under ``docs/figures``).

    python -m agents.figures [--out docs/figures] [--model runs/main-v0/train/model.zip]
                             [--replan-model runs/main/train/best/best_model.zip] [--no-agent]

Writes the paper's Fig. 5 and Fig. 8 (MSD stiffness), Fig. 3 (manipulability transfer),
Figs. 9–10 style push-button executions of one held-out context (reproduction, hand-set
baseline, agent) and the RL figure (learning curve beside success against the button's
force), and, with the closed-loop agent of the main job, one closed-loop episode of the
fragile family. Without a model at ``--model`` the default v0 agent is trained first
(``agents.main --task v0``'s training); ``--no-agent`` leaves the agents
out.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
from pathlib import Path

from agents.common import EVAL_SEED
from agents.evaluate import evaluate, plot_episodes, plot_replan_episode
from agents.train import train
from kmpgym.experiments import manipulability, msd

FIGURES = (
    "msd_fig5.png",
    "msd_fig8.png",
    "manipulability_fig3.png",
    "push_button_episodes.png",
    "rl_success.png",
    "replan_episode.png",
)


def make_figures(
    out: Path, model: Path | None, episodes: int = 50, replan_model: Path | None = None
) -> list[Path]:
    """Writes the figures to ``out`` (the RL ones only with a ``model``, the closed-loop one
    only with a ``replan_model``); returns them."""
    out.mkdir(parents=True, exist_ok=True)
    written = []
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        msd.run(out=work / "msd")
        manipulability.run(out=work / "manipulability")
        for name, folder in (
            ("msd_fig5.png", "msd"),
            ("msd_fig8.png", "msd"),
            ("manipulability_fig3.png", "manipulability"),
        ):
            shutil.copy(work / folder / name, out / name)
            written.append(out / name)
        episodes_png = plot_episodes(model, EVAL_SEED, out / "push_button_episodes.png")
        if episodes_png is not None:
            written.append(episodes_png)
        if model is not None:
            evaluations = model.parent / "eval" / "evaluations.npz"
            evaluate(
                model,
                {"agent", "baseline", "reproduction"},
                episodes,
                EVAL_SEED,
                work / "evaluate",
                evaluations if evaluations.exists() else None,
            )
            shutil.copy(work / "evaluate" / "success_vs_force.png", out / "rl_success.png")
            written.append(out / "rl_success.png")
        if replan_model is not None:
            png = plot_replan_episode(replan_model, EVAL_SEED, out / "replan_episode.png")
            if png is not None:
                written.append(png)
    return written


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("docs/figures"))
    parser.add_argument("--model", type=Path, default=Path("runs/main-v0/train/model.zip"))
    parser.add_argument(
        "--replan-model",
        type=Path,
        default=Path("runs/main/train/best/best_model.zip"),
        help="the closed-loop agent (the main job's); its figure is skipped when absent",
    )
    parser.add_argument("--no-agent", action="store_true", help="leave the agent out")
    parser.add_argument("--episodes", type=int, default=50, help="held-out contexts")
    args = parser.parse_args(argv)
    model: Path | None = None if args.no_agent else args.model
    if model is not None and not model.exists():
        print(f"no model at {model}: training the default agent first")
        train(log_folder=model.parent, progress_bar=False, verbose=0)
    replan = args.replan_model if args.replan_model.exists() and not args.no_agent else None
    if replan is None and not args.no_agent:
        print(f"no closed-loop agent at {args.replan_model}: run python -m agents.main first")
    for path in make_figures(args.out, model, args.episodes, replan):
        print(f"{path} ({path.stat().st_size // 1024} KB)")


if __name__ == "__main__":
    main()
