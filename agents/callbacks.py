"""The training loop's SB3 callbacks: checkpoints with the envs' random streams, evaluations
that continue across a resume, a hook after each checkpoint, and progress lines for logs.

Imported by :func:`agents.train.train` once it runs (SB3 and torch load only then)."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback

from agents.persistence import count_monitor_rows, monitor_rows_path, rng_state_path, save_env_rng


class CheckpointWithRng(CheckpointCallback):
    """SB3's checkpoint, with the envs' random generators (their context streams) and the
    monitor rows seen so far saved next to each model (a resume continues both)."""

    def __init__(self, *args: Any, monitor_dir: Path, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.monitor_dir = Path(monitor_dir)

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            folder = Path(self.save_path)
            save_env_rng(self.training_env, rng_state_path(folder, self.num_timesteps))
            rows = count_monitor_rows(self.monitor_dir)
            monitor_rows_path(folder, self.num_timesteps).write_text(json.dumps(rows))
        return super()._on_step()


class ContinuingEvalCallback(EvalCallback):
    """Keeps the evaluations of the run being resumed in ``evaluations.npz`` (those up to
    ``resumed_from`` steps; later ones are redone), and adds ``wall_seconds``: the training
    wall time at each evaluation (continued on resume)."""

    wall_seconds: list[float]

    def __init__(self, *args: Any, resumed_from: int | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.resumed_from = resumed_from

    def _init_callback(self) -> None:
        super()._init_callback()
        self.wall_seconds = []
        old = Path(self.log_path + ".npz") if self.log_path else None
        if self.resumed_from is not None and old is not None and old.exists():
            with np.load(old) as f:
                # Evaluations after the checkpoint resumed from are redone: drop them.
                keep = [i for i, t in enumerate(f["timesteps"]) if t <= self.resumed_from]
                self.evaluations_timesteps = [int(f["timesteps"][i]) for i in keep]
                self.evaluations_results = [list(f["results"][i]) for i in keep]
                self.evaluations_length = [list(f["ep_lengths"][i]) for i in keep]
                if "successes" in f:
                    self.evaluations_successes = [list(f["successes"][i]) for i in keep]
                if "wall_seconds" in f:
                    self.wall_seconds = [float(f["wall_seconds"][i]) for i in keep]
        self.wall_offset = self.wall_seconds[-1] if self.wall_seconds else 0.0
        self.wall_start = time.perf_counter()

    def _on_step(self) -> bool:
        before = len(self.evaluations_timesteps)
        go_on = super()._on_step()
        if len(self.evaluations_timesteps) > before and self.log_path is not None:
            self.wall_seconds.append(self.wall_offset + time.perf_counter() - self.wall_start)
            successes = self.evaluations_successes
            extra = {"successes": successes} if successes else {}
            np.savez(
                self.log_path,
                timesteps=self.evaluations_timesteps,
                results=self.evaluations_results,
                ep_lengths=self.evaluations_length,
                wall_seconds=self.wall_seconds,
                **extra,  # type: ignore[arg-type]
            )
        return go_on


class NotifyCheckpoint(BaseCallback):
    """Calls ``notify(steps)`` after the checkpoint and evaluation of a step are saved."""

    def __init__(self, every: int, notify: Callable[[int], None]) -> None:
        super().__init__()
        self.every, self.notify = every, notify

    def _on_step(self) -> bool:
        if self.n_calls % self.every == 0:
            self.notify(self.num_timesteps)
        return True


class ProgressLines(BaseCallback):
    """One line per ``every`` of the budget, for stdout that is not a terminal (where SB3's
    progress bar does not draw): decisions, episodes, the last evaluation's success, elapsed
    and estimated remaining time."""

    def __init__(self, total: int, evaluations: Any = None, every: float = 0.1) -> None:
        super().__init__()
        self.total, self.evaluations, self.every = total, evaluations, every

    def _on_training_start(self) -> None:
        self.t0 = time.perf_counter()
        self.start = self.num_timesteps
        self.next = self.start + max(1, int(self.every * (self.total - self.start)))

    def _on_step(self) -> bool:
        total = self.total
        if self.num_timesteps >= self.next or self.num_timesteps >= total:
            self.next += max(1, int(self.every * (total - self.start)))
            elapsed = time.perf_counter() - self.t0
            done = self.num_timesteps - self.start
            left = elapsed / done * (total - self.num_timesteps) if done else float("nan")
            success = ""
            evaluations = self.evaluations
            if isinstance(evaluations, EvalCallback) and evaluations.evaluations_successes:
                last = evaluations.evaluations_successes[-1]
                success = f", eval success {100 * sum(last) / len(last):.0f} %"
            episodes = getattr(self.model, "_episode_num", 0)
            print(
                f"{self.num_timesteps}/{total} decisions, {episodes} episodes{success}, "
                f"{elapsed / 60:.1f} min elapsed, ~{left / 60:.1f} min left",
                flush=True,
            )
        return True
