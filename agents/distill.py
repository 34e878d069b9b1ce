"""Teacher-student distillation: a closed-loop full-SPD policy that imitates the sensed-spring
controller told the truth, from what the robot senses.

    python -m agents.distill [--env kmpgym/PushButtonTiltedReplanSPD-v4] [--env-kwargs JSON]
                             [--seeds 0] [--rounds 8] [--episodes 600] [--history 3]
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

The defaults (8 rounds of 600 episodes: 52 800 labelled decisions, the last 3 observations)
are the configuration the README reports: seed 0 presses 93.0 % [90.1, 95.1] of the 400
held-out contexts, against 86.8 % for v4's own controller and 90.5 % for a student of one
observation (measured 2026-12-18, AMD EPYC VM).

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
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.common import HELD_OUT_SEED, env_kwargs_json, evaluation_contexts, wilson_interval
from agents.evaluate import failure_counts, run_method
from agents.feedback_rule import action_towards, require_spring_anchor

DEFAULT_ENV = "kmpgym/PushButtonTiltedReplanSPD-v4"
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

    def fit(self, obs: np.ndarray, labels: np.ndarray, epochs: int, seed: int) -> float:
        """Refits on the whole dataset (Adam, mini-batches of :data:`BATCH`); the last
        epoch's mean loss."""
        import torch

        x = torch.as_tensor(np.asarray(obs, np.float32))
        y = torch.as_tensor(np.asarray(labels, np.float32))
        optimiser = torch.optim.Adam(self.net.parameters(), lr=LEARNING_RATE)
        generator = torch.Generator().manual_seed(seed)
        loss_sum = 0.0
        for _ in range(epochs):
            order = torch.randperm(len(x), generator=generator)
            loss_sum, batches = 0.0, 0
            for start in range(0, len(x), BATCH):
                idx = order[start : start + BATCH]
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
    teacher = ToldTeacher(env)
    obs_dim = env.observation_space.shape[0] * history
    act_dim = env.action_space.shape[0]
    meta = {"env_id": env_id, "env_kwargs": env_kwargs, "seed": seed, "history": history}
    meta |= {"obs_dim": obs_dim, "act_dim": act_dim}
    student: Student | None = None
    log: list[dict[str, Any]] = []
    data_obs, data_labels = [], []
    for k in range(rounds):
        data_path, model_path = out / f"round_{k}.npz", out / f"student_{k}.pt"
        log_path = out / f"round_{k}.json"
        if data_path.exists() and model_path.exists() and log_path.exists():  # resume
            with np.load(data_path) as saved:
                data_obs.append(saved["obs"])
                data_labels.append(saved["labels"])
            student, _ = Student.load(model_path)
            log.append(json.loads(log_path.read_text()))
            continue
        rng = np.random.default_rng([seed, k])
        contexts = [env.unwrapped.contexts.sample(rng) for _ in range(episodes)]
        reset_seeds = [int(s) for s in rng.integers(0, 2**31 - 1, episodes)]
        beta = 0.5**k
        t0 = time.perf_counter()
        obs, labels, rate = collect(
            env, teacher, student, beta, contexts, reset_seeds, rng, history
        )
        data_obs.append(obs)
        data_labels.append(labels)
        student = Student(obs_dim, act_dim, seed)
        loss = student.fit(np.concatenate(data_obs), np.concatenate(data_labels), EPOCHS, seed)
        entry = {
            "round": k,
            "beta": beta,
            "episodes": episodes,
            "decisions": len(obs),
            "dataset": int(sum(len(o) for o in data_obs)),
            "rollout_success": rate,
            "loss": loss,
            "seconds": time.perf_counter() - t0,
        }
        np.savez_compressed(data_path, obs=obs, labels=labels)
        student.save(model_path, meta)
        log_path.write_text(json.dumps(entry, indent=2))  # last: the round is complete
        log.append(entry)
        print(
            f"seed {seed} round {k}: β {beta:.3f}, rollouts {100 * rate:.1f} %, "
            f"{entry['dataset']} labelled decisions, loss {loss:.4f} ({entry['seconds']:.0f} s)"
        )
    env.close()
    assert student is not None
    return student, log


def evaluate_student(
    student: Student, env_id: str, env_kwargs: dict[str, Any], n: int, history: int = 1
) -> dict[str, Any]:
    """The student on ``n`` held-out contexts (deterministic), with the failure kinds."""
    env: Any = gym.make(env_id, **env_kwargs)
    contexts = evaluation_contexts(n, HELD_OUT_SEED, env.unwrapped.contexts)
    stack = History(history, env.observation_space.shape[0])

    def act(e: Any, obs: np.ndarray) -> Any:
        first = e.unwrapped.time <= e.unwrapped.first_decision + 1e-9  # just reset
        return e.step(student.act(stack.start(obs) if first else stack.push(obs)))

    result = run_method(env, contexts, act, HELD_OUT_SEED)
    result["failures"] = failure_counts(result["episodes"], env.unwrapped.task)
    env.close()
    return result


def main(argv: list[str] | None = None) -> None:
    from agents.common import require_env_kwargs, require_kmpgym_env

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default=DEFAULT_ENV)
    parser.add_argument("--env-kwargs", type=env_kwargs_json, default={})
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--rounds", type=int, default=8)
    parser.add_argument("--episodes", type=int, default=600, help="rollouts per round")
    parser.add_argument("--contexts", type=int, default=400, help="held-out contexts")
    parser.add_argument(
        "--history", type=int, default=3, help="observations the student sees (newest last)"
    )
    parser.add_argument("--out", type=Path, default=Path("runs/distill"))
    args = parser.parse_args(argv)
    require_kmpgym_env(args.env)
    if "Replan" not in args.env:
        raise SystemExit(f"{args.env} is a one-shot id: the teacher is a closed-loop controller")
    if min(args.rounds, args.episodes, args.contexts, args.history) < 1:
        raise SystemExit("--rounds, --episodes, --contexts and --history must be >= 1")
    require_env_kwargs(args.env, args.env_kwargs)
    require_spring_anchor(args.env, args.env_kwargs, "the teacher is it, told the truth")
    env_kwargs = student_env_kwargs(args.env, args.env_kwargs)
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
