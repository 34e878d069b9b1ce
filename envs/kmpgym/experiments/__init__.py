"""The paper's other experiments, runnable: ``python -m kmpgym.experiments.msd`` and
``python -m kmpgym.experiments.manipulability`` (plots need the ``plot`` extra)."""
