"""Figures in the style of the paper (needs the ``plot`` extra, matplotlib)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from kmpgym.sim.episode import Outcome


def _ellipse(ax, center, k2, scale, **kw):  # type: ignore[no-untyped-def]
    w, v = np.linalg.eigh(k2)
    angle = np.linspace(0, 2 * np.pi, 60)
    circle = np.stack([np.cos(angle), np.sin(angle)])
    pts = v @ (np.sqrt(w)[:, None] * circle) * scale
    ax.plot(center[0] + pts[0], center[1] + pts[1], **kw)


def plot_push_button(outcomes: Mapping[str, Outcome], path: str | Path, title: str = "") -> Path:
    """Figs. 9–10 style: z tracking error, tip force, stiffness over time and as ellipsoids
    (x–z plane) along the path, one column per method. Outcomes need their traces."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(outcomes)
    fig, axes = plt.subplots(4, len(names), figsize=(5.2 * len(names), 12), squeeze=False)
    for col, name in enumerate(names):
        tr = outcomes[name].traces
        if tr is None:
            raise ValueError(f"outcome {name!r} has no traces: run it with record=True")
        o = outcomes[name]
        ax = axes[0, col]
        ax.plot(tr.t, 1e3 * (tr.p[:, 2] - tr.p_d[:, 2]), color="tab:green")
        ax.set(
            ylabel="z tracking error (mm)",
            title=f"{name}: pressed={o.pressed}, held {o.hold_time:.2f} s",
        )
        ax = axes[1, col]
        ax.plot(tr.t, -tr.contact_force[:, 2], label="contact force on cap (−z)")
        ax.plot(tr.t, -tr.force[:, 2], label="commanded force (−z)", alpha=0.7)
        ax.set(ylabel="force (N)")
        ax.legend(fontsize=8)
        ax = axes[2, col]
        for (i, j), lab in {(0, 0): "K_xx", (2, 2): "K_zz", (0, 2): "K_xz"}.items():
            ax.plot(tr.t, tr.stiffness[:, i, j], label=lab)
        ax2 = ax.twinx()
        ax2.plot(tr.t, 1e3 * tr.travel, color="k", alpha=0.3, label="button travel")
        ax2.set_ylabel("travel (mm)")
        ax.set(ylabel="stiffness (N/m)", xlabel="t (s)")
        ax.legend(fontsize=8, loc="upper left")
        ax = axes[3, col]
        ax.plot(tr.p_d[:, 0], tr.p_d[:, 2], color="0.6", lw=1, label="p_d")
        ax.plot(tr.p[:, 0], tr.p[:, 2], color="tab:blue", lw=1, label="tcp")
        for i in np.linspace(0, len(tr.t) - 1, 25).astype(int):
            k2 = tr.stiffness[i][np.ix_([0, 2], [0, 2])]
            _ellipse(ax, tr.p_d[i, [0, 2]], k2, 6e-4, color="tab:green", lw=0.8)
        ax.set(xlabel="x (m)", ylabel="z (m)", aspect="equal", title="stiffness along the path")
        ax.legend(fontsize=8)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
