"""Deprecated alias of :mod:`kmpgym.task` (its name until 0.x; removed in the next release).

``kmpgym.pushbutton`` and its modules ``task``, ``demos``, ``prior`` and ``baseline`` stay
importable: they are the modules :mod:`kmpgym.task.attempts`, :mod:`~kmpgym.task.demonstrations`,
:mod:`~kmpgym.task.prior` and :mod:`~kmpgym.task.hand_set` under their old names.
"""

from __future__ import annotations

import sys
import warnings

from kmpgym import task as _task
from kmpgym.task import *  # noqa: F403  (the old package's names)
from kmpgym.task import __all__ as __all__
from kmpgym.task import attempts, demonstrations, hand_set, prior

_OLD_MODULES = {"task": attempts, "demos": demonstrations, "prior": prior, "baseline": hand_set}
for _old, _module in _OLD_MODULES.items():
    sys.modules[f"{__name__}.{_old}"] = _module

warnings.warn(
    "kmpgym.pushbutton was renamed kmpgym.task (its modules: task -> attempts, demos -> "
    "demonstrations, baseline -> hand_set); import from there",
    DeprecationWarning,
    stacklevel=2,
)
del _task
