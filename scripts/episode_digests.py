"""Digests of seeded episodes of every registered id, to check a refactor bitwise.

    python scripts/episode_digests.py OUT.json [--episodes 4] [--compare OTHER.json]

Each episode (reset with seeds 0, 1, ...; actions from ``default_rng(7)``) is hashed exactly:
the observations' bytes, every reward and every ``info`` value (floats by their hex form).
Run it on two builds (e.g. a ``git worktree`` of the previous commit with its own extension,
``PYTHONPATH=WORKTREE/envs:WORKTREE``) and ``--compare`` the files: the same machine and the
same numbers give the same digests; any difference names the id and the episode. Across CPUs
floats round differently, which is what ``tests/test_actions.py`` allows for.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np


def canonical(x: Any) -> Any:
    """``x`` as JSON whose equality is bitwise equality of its numbers."""
    if isinstance(x, dict):
        return {str(k): canonical(v) for k, v in sorted(x.items())}
    if isinstance(x, (list, tuple)):
        return [canonical(v) for v in x]
    if isinstance(x, np.ndarray):
        return [x.dtype.str, list(x.shape), x.tobytes().hex()]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return float(x).hex()
    return repr(x)


def digests(episodes: int) -> dict[str, list[str]]:
    import kmpgym

    out: dict[str, list[str]] = {}
    for env_id in kmpgym.ENV_IDS:
        env = gym.make(env_id)
        rng = np.random.default_rng(7)
        out[env_id] = []
        for seed in range(episodes):
            obs, info = env.reset(seed=seed)
            record: list[Any] = [canonical(obs), canonical(info)]
            done = False
            while not done:
                action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
                obs, reward, terminated, truncated, info = env.step(action)
                record.append([canonical(obs), canonical(reward), canonical(info)])
                done = terminated or truncated
            text = json.dumps(record).encode()
            out[env_id].append(hashlib.sha256(text).hexdigest())
        env.close()
    return out


def differing(a: list[str], b: list[str]) -> list[int]:
    """The episodes whose digests differ (or that one side lacks)."""
    return [i for i in range(max(len(a), len(b))) if i >= len(a) or i >= len(b) or a[i] != b[i]]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--episodes", type=int, default=4)
    parser.add_argument("--compare", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.episodes < 1:
        raise SystemExit("--episodes must be >= 1")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the -v0 ids' "out of date" notices
        got = digests(args.episodes)
    args.out.write_text(json.dumps(got, indent=1))
    if args.compare is None:
        return
    other = json.loads(args.compare.read_text())
    differ = {env_id: differing(got[env_id], other.get(env_id, [])) for env_id in got}
    for env_id, episodes in differ.items():
        same = "bitwise the same" if not episodes else f"episodes {episodes} differ"
        print(f"{env_id}: {same}")
    if any(differ.values()) or set(got) != set(other):
        sys.exit(1)


if __name__ == "__main__":
    main()
