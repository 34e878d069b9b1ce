"""Figures run headless on small inputs and write PNGs of the expected size; the README's
figures command runs; Gymnasium-style video recording captures whole executions."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import kmpgym  # noqa: F401  (registers the environments)

pytest.importorskip("matplotlib")


def png_size(path) -> tuple[int, int]:
    import struct

    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n", f"{path} is not a PNG"
    w, h = struct.unpack(">II", head[16:24])
    return int(w), int(h)


def test_push_button_figure_marks_vias_and_limits(tmp_path) -> None:
    from kmpgym.plots import plot_push_button
    from kmpgym.task import BASELINE_VIA_POINTS, PushButtonTask

    task = PushButtonTask()
    attempts = {
        "reproduction": task.attempt((), record=True),
        "baseline": task.attempt(BASELINE_VIA_POINTS, record=True),
    }
    path = plot_push_button(
        attempts,
        tmp_path / "pb.png",
        "nominal",
        {"reproduction": [], "baseline": list(BASELINE_VIA_POINTS)},
        required_force=12.0,
    )
    w, h = png_size(path)
    assert 500 <= w <= 1100 and 600 <= h <= 900  # legible at README width, no huge canvas
    assert path.stat().st_size < 200_000
    with pytest.raises(ValueError, match="traces"):
        plot_push_button({"x": task.attempt(())}, tmp_path / "no.png")


def test_experiment_figures_are_written(tmp_path) -> None:
    from kmpgym.experiments import manipulability, msd

    msd.run(3, 30, 0, tmp_path / "msd")
    manipulability.run(40, 0, tmp_path / "manip")
    for name in ("msd_fig5.png", "msd_fig6.png", "msd_fig7.png", "msd_fig8.png"):
        w, h = png_size(tmp_path / "msd" / name)
        assert 400 <= w <= 1000 and 150 <= h <= 500, (name, w, h)
    for name in ("manipulability_fig3.png", "manipulability_fig4.png"):
        w, h = png_size(tmp_path / "manip" / name)
        assert 600 <= w <= 1400 and 150 <= h <= 450, (name, w, h)


def test_learning_curve_and_success_figure(tmp_path) -> None:
    from agents.evaluate import plot

    log = tmp_path / "evaluations.npz"
    rng = np.random.default_rng(0)
    np.savez(
        log,
        timesteps=np.array([100, 200, 300]),
        results=rng.normal(size=(3, 5)),
        ep_lengths=np.ones((3, 5)),
        successes=rng.random((3, 5)) > 0.5,
    )
    episodes = [{"required_force": f, "is_success": f < 20} for f in np.linspace(6, 30, 12)]
    path = plot({"agent": {"episodes": episodes}}, tmp_path / "rl.png", log)
    assert path is not None
    w, h = png_size(path)
    assert 700 <= w <= 1000 and 250 <= h <= 400


def test_the_readme_figures_command_runs(tmp_path) -> None:
    from agents.figures import main

    main(["--out", str(tmp_path), "--no-agent"])
    for name in ("msd_fig5.png", "msd_fig8.png", "manipulability_fig3.png"):
        assert (tmp_path / name).stat().st_size < 200_000
    assert (tmp_path / "push_button_episodes.png").exists()


def test_record_video_captures_the_whole_execution(tmp_path) -> None:
    pytest.importorskip("moviepy")
    import imageio.v2 as imageio

    from kmpgym.wrappers import RecordVideo

    for mode in ("rgb_array", "rgb_array_list"):
        env = gym.make("kmpgym/PushButtonViaSPD-v0", render_mode=mode)
        fps = env.metadata["render_fps"]
        rec = RecordVideo(env, str(tmp_path / mode), episode_trigger=lambda e: e == 0)
        rec.reset(seed=0)
        rec.step(np.zeros(14, np.float32))
        rec.close()
        (video,) = (tmp_path / mode).glob("*.mp4")
        frames = imageio.get_reader(video).count_frames()
        # The start state plus the 4 s execution at render_fps (the encoder may drop one).
        assert 4 * fps - 1 <= frames <= 4 * fps + 1, (mode, frames)
