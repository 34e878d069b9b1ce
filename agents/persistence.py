"""What a training run keeps on disk, and how a resume finds it again: the run's identity
(``run.json``), its checkpoints (model, replay buffer, the envs' random streams, the monitor
rows seen), and the checks that refuse a resume that would lose or mix data."""

from __future__ import annotations

import json
import re
import warnings
from pathlib import Path
from typing import Any

RUN_FILE = "run.json"
"""What a run is (algorithm, env id and kwargs, seed, evaluation episodes), written when it
starts: a ``--resume`` must match it."""


def check_resume_identity(log_folder: Path, identity: dict[str, Any]) -> None:
    """The one resume contract: a run continues only as the run it is. Refuses (one line, the
    logs untouched) when ``log_folder``'s recorded run differs in algorithm (CrossQ and SBX
    SAC checkpoints load into each other and then crash), env id or kwargs (the policy would
    act on another env), seed, or evaluation episodes (``evaluations.npz`` holds one row
    length). A run recorded before this file existed is resumed as before."""
    path = log_folder / RUN_FILE
    if not path.exists():
        return
    try:
        recorded = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise SystemExit(f"--resume: {path} is unreadable ({e}); nothing was changed") from None
    differs = [
        f"{key} {recorded.get(key)!r} → {value!r}"
        for key, value in identity.items()
        if json.loads(json.dumps(value)) != recorded.get(key)
    ]
    if differs:
        raise SystemExit(
            f"--resume: {log_folder} is another run ({'; '.join(differs)}); nothing was "
            "changed. Resume with the run's own arguments, or train into a new --log-folder"
        )


def check_resumable_logs(log_folder: Path) -> None:
    """The logs a resume appends to must be there and readable: a deleted ``monitor/`` or a
    corrupt ``eval/evaluations.npz`` is refused (one line, nothing changed), since the
    resumed run's logs would otherwise start mid-run or be overwritten."""
    import numpy as np

    monitor = log_folder / "monitor"
    if not any(monitor.glob("*monitor.csv")):
        raise SystemExit(
            f"--resume: {monitor} holds no monitor CSV (deleted?); the resumed logs would "
            "start mid-run. Restore it, or pass --restart to start afresh"
        )
    npz = log_folder / "eval" / "evaluations.npz"
    if npz.exists():
        try:
            with np.load(npz) as f:
                if not {"timesteps", "results", "ep_lengths"} <= set(f.files):
                    raise ValueError(f"it holds only {sorted(f.files)}")
        except Exception as e:
            raise SystemExit(
                f"--resume: {npz} is unreadable ({e}); nothing was changed. Move it away to "
                "resume without the earlier evaluations, or pass --restart"
            ) from None


def checkpoints(folder: Path) -> list[tuple[Path, int]]:
    """``model_<steps>_steps.zip`` in ``folder``, newest first."""
    found = []
    for p in folder.glob("model_*_steps.zip"):
        m = re.fullmatch(r"model_(\d+)_steps\.zip", p.name)
        if m:
            found.append((p, int(m.group(1))))
    return sorted(found, key=lambda c: -c[1])


def latest_checkpoint(folder: Path) -> tuple[Path, int] | None:
    """Newest ``model_<steps>_steps.zip`` in ``folder``."""
    found = checkpoints(folder)
    return found[0] if found else None


def replay_buffer_path(folder: Path, steps: int) -> Path:
    return folder / f"model_replay_buffer_{steps}_steps.pkl"


def load_latest_valid(
    cls: Any, folder: Path, verbose: int, off_policy: bool = False, n_envs: int | None = None
) -> tuple[Any, Path, int, list[Any] | None] | None:
    """The newest checkpoint whose files all load: the model zip, for off-policy algorithms
    its replay buffer, and the env streams saved with it (``n_envs`` of them). A corrupt one
    (e.g. truncated by a kill while it was written) is skipped with a warning, falling back
    to the one before. Returns (model with its buffer, path, steps, env streams or None)."""
    for path, steps in checkpoints(folder):
        try:
            model = cls.load(path, device="cpu")
            buffer = replay_buffer_path(folder, steps)
            if off_policy:
                if not buffer.exists():
                    raise FileNotFoundError(f"its replay buffer {buffer.name} is missing")
                model.load_replay_buffer(buffer)
                held = getattr(model.replay_buffer, "obs_shape", None)
                if held is not None and tuple(held) != tuple(model.observation_space.shape):
                    raise ValueError(
                        f"its replay buffer holds observations of shape {tuple(held)}, the "
                        f"model's are {tuple(model.observation_space.shape)} (another run's)"
                    )
            streams = read_env_rng(rng_state_path(folder, steps), n_envs)
            return model, path, steps, streams
        except Exception as e:
            warnings.warn(
                f"checkpoint {path} is unusable ({type(e).__name__}: {e}); "
                "falling back to the previous one",
                RuntimeWarning,
                stacklevel=2,
            )
    return None


def rng_state_path(folder: Path, steps: int) -> Path:
    return folder / f"env_rng_{steps}_steps.json"


def save_env_rng(env: Any, path: Path) -> None:
    """The training envs' random generators (their context streams), as JSON."""
    states = [g.bit_generator.state for g in env.get_attr("np_random")]
    path.write_text(json.dumps(states))


def read_env_rng(path: Path, n_envs: int | None) -> list[Any] | None:
    """The env streams saved at ``path`` as generators (None if absent); an error if
    unreadable or saved for another number of envs."""
    import numpy as np

    if not path.exists():
        return None
    states = json.loads(path.read_text())
    if not isinstance(states, list) or (n_envs is not None and len(states) != n_envs):
        count = len(states) if isinstance(states, list) else "no"
        raise ValueError(f"{path.name} holds {count} env streams, the run has {n_envs}")
    generators = []
    for state in states:
        g = np.random.Generator(getattr(np.random, state["bit_generator"])())
        g.bit_generator.state = state
        generators.append(g)
    return generators


def restore_env_rng(env: Any, generators: list[Any] | None) -> bool:
    """Continues the training envs' context streams with ``generators``; False if None."""
    if generators is None:
        return False
    for i, g in enumerate(generators):
        env.set_attr("np_random", g, indices=[i])
    return True


def monitor_rows_path(folder: Path, steps: int) -> Path:
    return folder / f"monitor_rows_{steps}_steps.json"


def count_monitor_rows(monitor_dir: Path) -> dict[str, int]:
    """Episodes (data rows) in each monitor CSV now: two header lines, then one per episode."""
    counts = {}
    for csv in sorted(monitor_dir.glob("*monitor.csv")):
        with csv.open() as f:
            counts[csv.name] = max(0, sum(1 for _ in f) - 2)
    return counts


def trim_monitor_to_checkpoint(monitor_dir: Path, ckpt_dir: Path, steps: int) -> int:
    """Makes the monitor CSVs describe the run the checkpoint saw: the episodes logged after
    it (a kill, or a fallback to an older checkpoint) move to a marked side file,
    ``<name>.after_<steps>_steps.csv``; returns how many moved. Nothing is trimmed for a
    checkpoint saved before the row counts were recorded."""
    record = monitor_rows_path(ckpt_dir, steps)
    if not record.exists():
        return 0
    moved = 0
    for name, keep in json.loads(record.read_text()).items():
        csv = monitor_dir / name
        if not csv.exists():
            continue
        lines = csv.read_text().splitlines(keepends=True)
        head, rows = lines[:2], lines[2:]
        if len(rows) <= keep:
            continue
        side = monitor_dir / f"{name.removesuffix('.csv')}.after_{steps}_steps.csv"
        side.write_text("".join(head + rows[keep:]))
        csv.write_text("".join(head + rows[:keep]))
        moved += len(rows) - keep
    return moved
