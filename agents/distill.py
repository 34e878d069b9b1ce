"""Teacher-student distillation: a closed-loop full-SPD policy that imitates the sensed-spring
controller told the truth, from what the robot senses.

    python -m agents.distill [--env kmpgym/PushButtonTiltedReplanSPD-v5] [--env-kwargs JSON]
                             [--seeds 0] [--rounds 15] [--episodes 600] [--history 5]
                             [--contexts 400] [--out runs/distill]

The teacher (:class:`ToldTeacher`) is v4's controller told the true spring and axis
(``SpringPress.told_spring`` / ``told_axis``): 98.2 % of the held-out contexts as a rule,
97 % through v4's residual action box. No robot senses either, so it cannot act at test
time; the student, an MLP from the observation (v4's, with the controller's own state:
``StiffnessAction(observe_anchor=True)``) to the residual action, learns to act like it. It
is trained by DAgger (Ross, Gordon and Bagnell, AISTATS 2011): round 0 rolls the teacher out,
each later round rolls the student out (the teacher with probability β = 0.5^round) and labels
every visited decision with the teacher's action; the student is refitted (mean squared
error) on everything collected so far. This is the privileged-teacher recipe of Learning by
Cheating (Chen et al., CoRL 2019) and of teacher-student locomotion (Lee et al., Science
Robotics 2020), here with a hand-written teacher.

The defaults are the registered id's (``agents/hyperparams/dagger.yml``, the same that
``python -m agents.train --env kmpgym/PushButtonTiltedReplanSPD-v5`` trains): 600 episodes a
round, as many rounds as the 100 000-decision budget holds (15: 99 000 labelled decisions),
the last 5 observations. The README's tilted section gives what they press, per seed.

Training contexts are drawn from the env's distribution with the run's seed (never the
held-out seed); the student is then evaluated on the held-out contexts (seed
``HELD_OUT_SEED``, context i reset with it + i, as every table of the README), with the
failure kinds. Each round's dataset and student are written to ``--out/seed_<s>/``, so a
stopped run resumes at its first missing round. With several seeds the report adds rliable's
mean and IQM with stratified-bootstrap intervals (``agents.sweep.statistics.aggregate``).
Writes ``distill.json``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.common import (
    HELD_OUT_SEED,
    env_kwargs_json,
    evaluation_contexts,
    wilson_interval,
)
from agents.evaluate import failure_counts, policy_actor, run_method
from agents.feedback_rule import action_towards, require_spring_anchor

DEFAULT_ENV = "kmpgym/PushButtonTiltedReplanSPD-v5"
"""The env the student acts in (its registered action, with ``observe_anchor`` on)."""

HIDDEN = (256, 256)
"""The student's hidden layers."""
EPOCHS = 40
"""Passes over the aggregated dataset per round."""
BATCH = 256
LEARNING_RATE = 1e-3


class ToldTeacher:
    """A shadow of the env's sensed-spring controller, told the true spring and axis, updated
    from the same sensed segments as the env's own. :meth:`label` is once per decision: it
    updates the shadow and returns the env's action whose via-point moves towards the
    shadow's target (:func:`agents.feedback_rule.action_towards`: the residual about the env's
    own, sensed, controller, clipped to the action box)."""

    def __init__(self, env: Any) -> None:
        e = env.unwrapped
        if e.press_controller is None:
            raise ValueError(
                "the teacher is the sensed-spring controller told the truth: the env's action "
                f'must be anchored at it (anchor "spring", e.g. {DEFAULT_ENV}), not '
                f"{e.action.anchor!r}"
            )
        self.press = e.action.spring_press()

    def begin(self, env: Any) -> None:
        """A new episode (after ``reset``): the shadow forgets and is told the context."""
        e = env.unwrapped
        self.press.reset()
        self.press.told_spring = float(e.context.spring_stiffness)
        self.press.told_axis = np.asarray(e.context.axis, float)

    def label(self, env: Any) -> np.ndarray:
        e = env.unwrapped
        axis = np.asarray(e.perception.axis, float)
        vectors, progress = e.sensed_segment
        self.press.update(
            progress,
            vectors @ axis,
            e.tcp_position,
            axis,
            e.task.desired_path[-1],
            e.segment_samples,
        )
        return action_towards(e, self.press.target(axis))


class History:
    """The last ``n`` observations of an episode, newest last, concatenated (zeros before the
    first): the student's input, so it sees more than one segment's samples."""

    def __init__(self, n: int, width: int) -> None:
        self.n, self.width = n, width
        self.rows = np.zeros((n, width), np.float32)

    def start(self, obs: np.ndarray) -> np.ndarray:
        self.rows[:] = 0.0
        return self.push(obs)

    def push(self, obs: np.ndarray) -> np.ndarray:
        self.rows = np.roll(self.rows, -1, axis=0)
        self.rows[-1] = obs
        return self.rows.ravel().copy()


class Student:
    """The student: an MLP (:data:`HIDDEN`, ReLU) from the observation to the action, tanh
    at the output (the action box), fitted by mean squared error to the teacher's labels."""

    def __init__(self, obs_dim: int, act_dim: int, seed: int) -> None:
        import torch

        torch.manual_seed(seed)
        layers: list[Any] = []
        width = obs_dim
        for hidden in HIDDEN:
            layers += [torch.nn.Linear(width, hidden), torch.nn.ReLU()]
            width = hidden
        layers += [torch.nn.Linear(width, act_dim), torch.nn.Tanh()]
        self.net = torch.nn.Sequential(*layers)
        self.obs_dim, self.act_dim, self.seed = obs_dim, act_dim, seed

    def act(self, obs: np.ndarray) -> np.ndarray:
        import torch

        with torch.no_grad():
            x = torch.as_tensor(np.asarray(obs, np.float32)[None])
            return self.net(x)[0].numpy().astype(np.float32)

    def fit(
        self,
        obs: np.ndarray,
        labels: np.ndarray,
        epochs: int,
        seed: int,
        batch_size: int = BATCH,
        learning_rate: float = LEARNING_RATE,
    ) -> float:
        """Refits on the whole dataset (Adam, mini-batches of ``batch_size``); the last
        epoch's mean loss."""
        import torch

        x = torch.as_tensor(np.asarray(obs, np.float32))
        y = torch.as_tensor(np.asarray(labels, np.float32))
        optimiser = torch.optim.Adam(self.net.parameters(), lr=learning_rate)
        generator = torch.Generator().manual_seed(seed)
        loss_sum = 0.0
        for _ in range(epochs):
            order = torch.randperm(len(x), generator=generator)
            loss_sum, batches = 0.0, 0
            for start in range(0, len(x), batch_size):
                idx = order[start : start + batch_size]
                loss = torch.nn.functional.mse_loss(self.net(x[idx]), y[idx])
                optimiser.zero_grad()
                loss.backward()
                optimiser.step()
                loss_sum, batches = loss_sum + loss.item(), batches + 1
            loss_sum /= max(batches, 1)
        return loss_sum

    def save(self, path: Path, meta: dict[str, Any]) -> None:
        import torch

        torch.save({"state_dict": self.net.state_dict(), "meta": meta}, path)

    @classmethod
    def load(cls, path: Path) -> tuple[Student, dict[str, Any]]:
        import torch

        saved = torch.load(path, weights_only=True)
        meta = saved["meta"]
        student = cls(meta["obs_dim"], meta["act_dim"], meta["seed"])
        student.net.load_state_dict(saved["state_dict"])
        return student, meta


def collect(
    env: Any,
    teacher: ToldTeacher,
    student: Student | None,
    beta: float,
    contexts: list[Any],
    reset_seeds: list[int],
    rng: np.random.Generator,
    history: int = 1,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Rolls out on ``contexts``: each decision labelled by the teacher, acted by the teacher
    with probability ``beta`` (always without a student), else by the student. The student's
    inputs (the last ``history`` observations), the labels and the episodes' success rate."""
    observations, labels, successes = [], [], []
    stack = History(history, env.observation_space.shape[0])
    for ctx, reset_seed in zip(contexts, reset_seeds, strict=True):
        obs, _ = env.reset(seed=reset_seed, options={"context": ctx})
        x = stack.start(obs)
        teacher.begin(env)
        done = False
        while not done:
            label = teacher.label(env)
            observations.append(x)
            labels.append(label)
            by_teacher = student is None or rng.random() < beta
            action = label if by_teacher else student.act(x)  # type: ignore[union-attr]
            obs, _, terminated, truncated, info = env.step(action)
            x = stack.push(obs)
            done = terminated or truncated
        successes.append(bool(info["is_success"]))
    return np.array(observations), np.array(labels), float(np.mean(successes))


def student_env_kwargs(env_id: str, env_kwargs: dict[str, Any]) -> dict[str, Any]:
    """``env_kwargs`` with the registered action's ``observe_anchor`` switched on (the
    student sees the controller's state)."""
    action = env_kwargs.get("action", gym.spec(env_id).kwargs.get("action"))
    if not isinstance(action, dict):
        raise SystemExit(
            f"--env-kwargs: the action must be a dict of StiffnessAction fields, got {action!r}"
        )
    return {**env_kwargs, "action": {**action, "observe_anchor": True}}


class DAgger:
    """DAgger as a learner of ``agents.train`` (``--algo dagger``, the default of
    :data:`~kmpgym.envs.TILTED_REPLAN_SPD_V5_ID`): its budget is labelled decisions.

    The run has ⌊budget / (``episodes_per_round`` × the env's decisions per episode)⌋ rounds,
    so it never labels more decisions than its budget (the default 100 000 at 600 episodes of
    11 decisions: 15 rounds, 99 000 decisions). Each round is a checkpoint (its dataset, its
    student and its log in ``folder``); a stopped run resumes at its first missing round.
    Arguments (the YAML entry's keys, ``agents/hyperparams/dagger.yml``): ``history`` (the
    observations the student sees), ``epochs`` per refit, ``batch_size``, ``learning_rate``.
    """

    def __init__(
        self,
        env: Any,
        seed: int = 0,
        episodes_per_round: int = 600,
        history: int = 3,
        epochs: int = EPOCHS,
        batch_size: int = BATCH,
        learning_rate: float = LEARNING_RATE,
    ) -> None:
        self.check_settings(episodes_per_round, history, epochs, batch_size, learning_rate)
        self.env, self.seed = env, int(seed)
        self.teacher = ToldTeacher(env)  # refuses an env without the sensed-spring anchor
        self.episodes_per_round, self.history = episodes_per_round, history
        self.epochs, self.batch_size, self.learning_rate = epochs, batch_size, learning_rate
        self.obs_dim = env.observation_space.shape[0] * history
        self.act_dim = env.action_space.shape[0]
        self.decisions_per_episode = int(env.unwrapped.n_decisions)

    @staticmethod
    def check_settings(
        episodes_per_round: int = 600,
        history: int = 3,
        epochs: int = EPOCHS,
        batch_size: int = BATCH,
        learning_rate: float = LEARNING_RATE,
        seed: int = 0,
    ) -> None:
        """Refuses (``ValueError``) a setting out of range, before any env is made."""
        for name, value in (
            ("episodes_per_round", episodes_per_round),
            ("history", history),
            ("epochs", epochs),
            ("batch_size", batch_size),
        ):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"DAgger: {name} must be an integer >= 1, got {value!r}")
        if not (isinstance(learning_rate, (int, float)) and learning_rate > 0):
            raise ValueError(f"DAgger: learning_rate must be > 0, got {learning_rate!r}")

    def rounds_for(self, budget: int) -> int:
        """The number of whole rounds within ``budget`` labelled decisions (≥ 1, or a
        ``ValueError`` that says which budget one round needs)."""
        per_round = self.episodes_per_round * self.decisions_per_episode
        if budget < per_round:
            raise ValueError(
                f"DAgger: a budget of {budget} labelled decisions is less than one round "
                f"({self.episodes_per_round} episodes × {self.decisions_per_episode} decisions "
                f"= {per_round}); give --n-timesteps >= {per_round} or a smaller "
                "episodes_per_round"
            )
        return budget // per_round

    def learn(
        self,
        rounds: int,
        folder: Path,
        meta: dict[str, Any],
        on_round: Callable[[Student], dict[str, Any]] | None = None,
        after_round: Callable[[list[dict[str, Any]]], None] | None = None,
        verbose: int = 1,
    ) -> tuple[Student, list[dict[str, Any]]]:
        """Runs (or resumes) ``rounds`` rounds, their files in ``folder``. After a new round's
        refit, ``on_round(student)`` returns entries for its log (e.g. an evaluation); once
        the round is written, ``after_round(log)`` is told the rounds so far. The last
        student and the rounds' logs."""
        meta = {**meta, "seed": self.seed, "history": self.history}
        meta |= {"obs_dim": self.obs_dim, "act_dim": self.act_dim}
        student: Student | None = None
        log: list[dict[str, Any]] = []
        data_obs, data_labels = [], []
        for k in range(rounds):
            data_path, model_path, log_path = round_files(folder, k)
            if round_complete(folder, k):  # resume
                with np.load(data_path) as saved:
                    data_obs.append(saved["obs"])
                    data_labels.append(saved["labels"])
                student, _ = Student.load(model_path)
                log.append(json.loads(log_path.read_text()))
                continue
            rng = np.random.default_rng([self.seed, k])
            contexts = [
                self.env.unwrapped.contexts.sample(rng) for _ in range(self.episodes_per_round)
            ]
            reset_seeds = [int(s) for s in rng.integers(0, 2**31 - 1, self.episodes_per_round)]
            beta = 0.5**k
            t0 = time.perf_counter()
            obs, labels, rate = collect(
                self.env, self.teacher, student, beta, contexts, reset_seeds, rng, self.history
            )
            data_obs.append(obs)
            data_labels.append(labels)
            student = Student(self.obs_dim, self.act_dim, self.seed)
            loss = student.fit(
                np.concatenate(data_obs),
                np.concatenate(data_labels),
                self.epochs,
                self.seed,
                self.batch_size,
                self.learning_rate,
            )
            entry = {
                "round": k,
                "beta": beta,
                "episodes": self.episodes_per_round,
                "decisions": len(obs),
                "dataset": int(sum(len(o) for o in data_obs)),
                "rollout_success": rate,
                "loss": loss,
                "seconds": time.perf_counter() - t0,
            }
            if on_round is not None:
                entry |= on_round(student)
            folder.mkdir(parents=True, exist_ok=True)
            np.savez_compressed(data_path, obs=obs, labels=labels)
            student.save(model_path, meta)
            log_path.write_text(json.dumps(entry, indent=2))  # last: the round is complete
            log.append(entry)
            if after_round is not None:
                after_round(log)
            if verbose:
                print(
                    f"seed {self.seed} round {k}: β {beta:.3f}, rollouts {100 * rate:.1f} %, "
                    f"{entry['dataset']} labelled decisions, loss {loss:.4f} "
                    f"({entry['seconds']:.0f} s)",
                    flush=True,
                )
        if student is None:
            raise ValueError("DAgger: rounds must be >= 1")
        return student, log


class StudentPolicy:
    """A saved student as a policy with SB3's ``predict`` (the recurrent form: the last
    observations are its ``state``, forgotten where ``episode_start`` is true)."""

    def __init__(self, student: Student, history: int) -> None:
        self.student, self.history = student, history
        self.width = student.obs_dim // history

    @classmethod
    def load(cls, path: Path) -> StudentPolicy:
        student, meta = Student.load(path)
        return cls(student, int(meta["history"]))

    def predict(
        self,
        observation: np.ndarray,
        state: np.ndarray | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The action for one observation (a deterministic net: ``deterministic`` is moot)
        and the new state."""
        obs = np.asarray(observation, np.float32).reshape(-1)
        if obs.shape[0] != self.width:
            raise ValueError(
                f"the student was trained on observations of {self.width} entries, got "
                f"{obs.shape[0]}: evaluate it on the env it was trained on"
            )
        start = episode_start is not None and bool(np.asarray(episode_start).reshape(-1)[0])
        rows = np.zeros((self.history, self.width), np.float32)
        if state is not None and not start:
            rows[:] = state
        rows = np.roll(rows, -1, axis=0)
        rows[-1] = obs
        return self.student.act(rows.ravel()), rows


def train_seed(
    env_id: str,
    env_kwargs: dict[str, Any],
    seed: int,
    rounds: int,
    episodes: int,
    out: Path,
    history: int = 1,
) -> tuple[Student, list[dict[str, Any]]]:
    """DAgger for one seed; resumes from the rounds already in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    env: Any = gym.make(env_id, **env_kwargs)
    learner = DAgger(env, seed, episodes_per_round=episodes, history=history)
    meta = {"env_id": env_id, "env_kwargs": env_kwargs}
    student, log = learner.learn(rounds, out, meta)
    env.close()
    return student, log


def make_dagger(
    env_id: str, env_kwargs: dict[str, Any], hp: dict[str, Any], total: int, seed: int
) -> tuple[DAgger, int]:
    """The learner of a YAML entry (with its overrides) and its number of rounds within
    ``total`` labelled decisions; a bad setting is a one-line ``SystemExit``."""
    env: Any = gym.make(env_id, **env_kwargs)
    try:
        learner = DAgger(env, seed, **hp)
        return learner, learner.rounds_for(total)
    except ValueError as e:
        env.close()
        raise SystemExit(f"agents/hyperparams/dagger.yml, {env_id}: {e}") from e


def train_dagger(
    learner: DAgger,
    rounds: int,
    env_id: str,
    env_kwargs: dict[str, Any],
    log_folder: Path,
    eval_episodes: int,
    on_checkpoint: Callable[[int], None] | None = None,
    verbose: int = 1,
) -> dict[str, Any]:
    """``agents.train``'s run of :class:`DAgger` (identity and resume checks are
    ``agents.train``'s): rounds in ``DIR/checkpoints``, each evaluated on ``eval_episodes``
    fixed contexts (``EVAL_SEED``) into ``DIR/eval/evaluations.npz`` (against labelled
    decisions), the last student in ``DIR/model.pt``; returns the run's summary."""
    from agents.common import EVAL_SEED

    eval_env: Any = gym.make(env_id, **env_kwargs)
    eval_contexts = evaluation_contexts(eval_episodes, EVAL_SEED, eval_env.unwrapped.contexts)

    def evaluate_round(student: Student) -> dict[str, Any]:
        policy = StudentPolicy(student, learner.history)
        result = run_method(eval_env, eval_contexts, policy_actor(policy), EVAL_SEED)
        return {
            "eval_success": [bool(e["is_success"]) for e in result["episodes"]],
            "eval_reward": [float(e["reward"]) for e in result["episodes"]],
        }

    def after_round(log: list[dict[str, Any]]) -> None:
        write_evaluations(log_folder / "eval", log)
        if on_checkpoint is not None:
            on_checkpoint(int(sum(e["decisions"] for e in log)))

    ckpt_dir = log_folder / "checkpoints"
    done = len([k for k in completed_rounds(ckpt_dir) if k < rounds])
    t0 = time.perf_counter()
    meta = {"env_id": env_id, "env_kwargs": env_kwargs}
    _, log = learner.learn(rounds, ckpt_dir, meta, evaluate_round, after_round, verbose)
    elapsed = time.perf_counter() - t0
    learner.env.close()
    eval_env.close()
    write_evaluations(log_folder / "eval", log)
    model = log_folder / "model.pt"
    shutil.copy2(ckpt_dir / f"student_{rounds - 1}.pt", model)  # the last round's student
    decisions = int(sum(e["decisions"] for e in log))
    labelled_before = int(sum(e["decisions"] for e in log[:done]))
    return {
        "algo": "dagger",
        "env_id": env_id,
        "vec_env": None,
        "env_kwargs": env_kwargs,
        "seed": learner.seed,
        "rounds": rounds,
        "resumed_from": labelled_before,
        "num_timesteps": decisions,
        "train_seconds": elapsed,
        "timesteps_per_second": (decisions - labelled_before) / elapsed if elapsed > 0 else None,
        "model": str(model),
    }


def round_files(folder: Path, k: int) -> tuple[Path, Path, Path]:
    """Round ``k``'s dataset, student and log (the log is written last)."""
    return folder / f"round_{k}.npz", folder / f"student_{k}.pt", folder / f"round_{k}.json"


def round_complete(folder: Path, k: int) -> bool:
    return all(path.exists() for path in round_files(folder, k))


def completed_rounds(folder: Path) -> list[int]:
    """The rounds in ``folder`` whose files are all written."""
    found = (int(p.stem.split("_")[1]) for p in folder.glob("round_*.json"))
    return sorted(k for k in found if round_complete(folder, k))


def write_evaluations(folder: Path, log: list[dict[str, Any]]) -> None:
    """The rounds' evaluations as SB3's ``evaluations.npz`` (``timesteps``: labelled
    decisions so far; ``results``; ``successes``), the learning curve of reports."""
    rows = [e for e in log if "eval_success" in e]
    if not rows:
        return
    folder.mkdir(parents=True, exist_ok=True)
    np.savez(
        folder / "evaluations.npz",
        timesteps=np.array([e["dataset"] for e in rows]),
        results=np.array([e["eval_reward"] for e in rows]),
        successes=np.array([e["eval_success"] for e in rows]),
        ep_lengths=np.array([[0] * len(e["eval_success"]) for e in rows]),
        wall_seconds=np.cumsum([e["seconds"] for e in rows]),
    )


def evaluate_student(
    student: Student, env_id: str, env_kwargs: dict[str, Any], n: int, history: int = 1
) -> dict[str, Any]:
    """The student on ``n`` held-out contexts (deterministic), with the failure kinds."""
    env: Any = gym.make(env_id, **env_kwargs)
    contexts = evaluation_contexts(n, HELD_OUT_SEED, env.unwrapped.contexts)
    act = policy_actor(StudentPolicy(student, history))
    result = run_method(env, contexts, act, HELD_OUT_SEED)
    result["failures"] = failure_counts(result["episodes"], env.unwrapped.task)
    env.close()
    return result


def main(argv: list[str] | None = None) -> None:
    from agents.common import load_hyperparams, require_env_kwargs, require_kmpgym_env

    # The defaults are the registered id's (agents/hyperparams/dagger.yml): one configuration.
    entry = load_hyperparams("dagger", DEFAULT_ENV)
    budget, episodes = int(entry["n_timesteps"]), int(entry["episodes_per_round"])
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default=DEFAULT_ENV)
    parser.add_argument("--env-kwargs", type=env_kwargs_json, default={})
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument(
        "--rounds", type=int, default=None, help=f"default: as many as {budget} decisions hold"
    )
    parser.add_argument(
        "--episodes", type=int, default=episodes, help="rollouts per round (default: %(default)s)"
    )
    parser.add_argument("--contexts", type=int, default=400, help="held-out contexts")
    parser.add_argument(
        "--history",
        type=int,
        default=int(entry["history"]),
        help="observations the student sees, newest last (default: %(default)s)",
    )
    parser.add_argument("--out", type=Path, default=Path("runs/distill"))
    args = parser.parse_args(argv)
    require_kmpgym_env(args.env)
    if "Replan" not in args.env:
        raise SystemExit(f"{args.env} is a one-shot id: the teacher is a closed-loop controller")
    if min(args.rounds or 1, args.episodes, args.contexts, args.history) < 1:
        raise SystemExit("--rounds, --episodes, --contexts and --history must be >= 1")
    require_env_kwargs(args.env, args.env_kwargs)
    require_spring_anchor(args.env, args.env_kwargs, "the teacher is it, told the truth")
    env_kwargs = student_env_kwargs(args.env, args.env_kwargs)
    if args.rounds is None:
        probe: Any = gym.make(args.env, **env_kwargs)
        args.rounds = budget // (args.episodes * int(probe.unwrapped.n_decisions))
        probe.close()
        if args.rounds < 1:
            raise SystemExit(f"--episodes {args.episodes}: not one round within {budget} decisions")
    import torch

    torch.set_num_threads(1)  # small nets: one thread is as fast, and reproducible
    per_seed = []
    for seed in args.seeds:
        t0 = time.perf_counter()
        out = args.out / f"seed_{seed}"
        student, history = train_seed(
            args.env, env_kwargs, seed, args.rounds, args.episodes, out, args.history
        )
        held_out = evaluate_student(student, args.env, env_kwargs, args.contexts, args.history)
        k = sum(e["is_success"] for e in held_out["episodes"])
        lo, hi = wilson_interval(k, args.contexts)
        decisions = sum(h["decisions"] for h in history)
        print(
            f"seed {seed}: {100 * k / args.contexts:.2f} % [{100 * lo:.1f}, {100 * hi:.1f}] of "
            f"{args.contexts} held-out contexts after {decisions} decisions; failures: "
            + ", ".join(f"{n} {kind}" for kind, n in held_out["failures"].items())
        )
        per_seed.append(
            {
                "seed": seed,
                "rounds": history,
                "decisions": decisions,
                "held_out": {
                    "success_rate": k / args.contexts,
                    "success_ci95": [lo, hi],
                    "failures": held_out["failures"],
                    "mean_reward": held_out["mean_reward"],
                },
                "solved": [bool(e["is_success"]) for e in held_out["episodes"]],
                "seconds": time.perf_counter() - t0,
            }
        )
    report: dict[str, Any] = {
        "env_id": args.env,
        "env_kwargs": env_kwargs,
        "held_out_seed": HELD_OUT_SEED,
        "contexts": args.contexts,
        "history": args.history,
        "seeds": per_seed,
    }
    if len(per_seed) > 1:
        from agents.sweep.statistics import aggregate

        scores = np.array([[s["held_out"]["success_rate"]] for s in per_seed])
        report["aggregate"] = aggregate({"student": scores})["student"]
        print(f"aggregate over seeds {args.seeds}: {report['aggregate']}")
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "distill.json").write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
