"""Multi-seed studies on Ray Tune with honest statistics (rliable).

    python -m agents.sweep [--algos sac ppo] [--seeds 5] [--n-timesteps N]
                           [--env-kwargs '{"n_via": [1, 2]}'] [--eval-episodes 100]
                           [--hyperparams '{"gradient_steps": [4, 8]}']
                           [--cpus-per-trial 2] [--n-envs 2] [--address HOST:PORT]
                           [--out runs/sweep] [--name study]

A study is a grid of configurations (algorithm × env id × env kwargs × hyperparameter
overrides of the YAML entries × training budget) × seeds. Each trial is one ``agents.train``
run followed by ``agents.evaluate`` of its final model on the same held-out contexts
(``HELD_OUT_SEED``) for every trial. Ray Tune runs the trials: in-process local Ray by
default (nothing to set up), or an existing cluster with ``--address`` (``ray start --head``
on the head node, ``ray start --address=HEAD:6379`` on each worker; every worker needs the
project installed, e.g. ``bash scripts/setup.sh`` in a checkout at the same path, and
nothing else).

Results travel through Ray: each trial reports its evaluation (held-out success, each
context's outcome, its learning curve, the node it ran on, its wall time) with
``tune.report`` and its checkpoints through Tune's storage (``--storage``; default
``OUT/NAME/ray`` for local runs). The report is assembled from Tune's ``ResultGrid``, never
from trial folders, so trials of other nodes count like local ones. A multi-node run needs
storage that every node writes and the driver reads: a URI such as
``file:///mnt/nfs/kmpgym`` (a folder mounted on every node) or ``s3://bucket/prefix``.

Restartable: a study whose driver was stopped continues with the same command
(``Tuner.restore``): finished trials are kept, unfinished ones resume from their last
checkpoint (on any node), errored ones are rerun with ``--retry-failed``. A trial that
crashes is reported as failed with the last lines of its log; the others go on.

Aggregation (rliable, Agarwal et al. 2021): per configuration the mean, IQM and median
success rate with 95 % stratified-bootstrap intervals, the probability of improvement
between configurations, and learning curves (IQM success vs env steps with its interval as a
band). Writes ``sweep.json``, ``sweep.md`` and ``learning_curves.png``.

Layout: :mod:`~agents.sweep.grid` (the configurations), :mod:`~agents.sweep.trial` (one trial in
a Ray worker), :mod:`~agents.sweep.cluster` (Ray, Tune's storage, the study's run and results),
:mod:`~agents.sweep.statistics` (rliable), :mod:`~agents.sweep.report` (curves, JSON, markdown),
:mod:`~agents.sweep.cli` (the command).
"""

from agents.sweep.cli import main
from agents.sweep.cluster import (
    check_address,
    check_resources,
    check_same_grid,
    check_storage,
    experiment_name,
    experiment_path,
    probe_cluster,
    resolve_storage,
    results_of,
    run_study,
    start_ray,
    study_identity,
)
from agents.sweep.grid import config_name, expand_grid
from agents.sweep.report import learning_curves, markdown, report
from agents.sweep.statistics import BOOTSTRAP_REPS, aggregate, probability_of_improvement
from agents.sweep.trial import CHECKPOINT_FILES, ROOT, run_trial

__all__ = [
    "BOOTSTRAP_REPS",
    "CHECKPOINT_FILES",
    "ROOT",
    "aggregate",
    "check_address",
    "check_resources",
    "check_same_grid",
    "check_storage",
    "config_name",
    "expand_grid",
    "experiment_name",
    "experiment_path",
    "learning_curves",
    "main",
    "markdown",
    "probability_of_improvement",
    "probe_cluster",
    "report",
    "resolve_storage",
    "results_of",
    "run_study",
    "run_trial",
    "start_ray",
    "study_identity",
]
