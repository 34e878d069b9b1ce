"""Figures (needs the ``plot`` extra, matplotlib): the push-button task in the style of the
paper's Figs. 9–10, the RL learning curve, and the shared ellipse helpers of the paper's other
figures. Every figure has a title, axis labels with units, a legend, and ellipses drawn to a
stated scale."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from kmpgym.task.attempts import Attempt

F64 = NDArray[np.float64]

STIFFNESS_SCALE = 0.01 / 500.0
"""m per N/m of the push-button stiffness ellipses: 1 cm = 500 N/m (semi-axes ∝ eigenvalues)."""
COLORS = {"reproduction": "tab:gray", "baseline": "tab:orange", "agent": "tab:blue"}


def have_matplotlib() -> bool:
    """Whether the ``plot`` extra is installed (figures are skipped without it)."""
    import importlib.util

    return importlib.util.find_spec("matplotlib") is not None


def pyplot() -> Any:
    """matplotlib.pyplot on the headless Agg backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def ellipse_points(center: Sequence[float] | F64, matrix: F64, scale: float, sqrt: bool) -> F64:
    """Points [2, 50] of the ellipse of a 2×2 SPD ``matrix`` around ``center``: semi-axes
    ``scale · λ_i`` (a stiffness: its size is the stiffness) or ``scale · √λ_i`` (a shape
    matrix such as a manipulability J Jᵀ), along the eigenvectors."""
    w, v = np.linalg.eigh(np.asarray(matrix, float))
    w = np.maximum(w, 0.0)
    radii = np.sqrt(w) if sqrt else w
    t = np.linspace(0, 2 * np.pi, 50)
    pts = v @ (radii[:, None] * np.stack([np.cos(t), np.sin(t)])) * scale
    return np.asarray(center, float)[:, None] + pts


def draw_ellipse(
    ax: Any, center: Sequence[float] | F64, matrix: F64, scale: float, sqrt: bool = True, **kw: Any
) -> Any:
    """Draws :func:`ellipse_points` on ``ax``; returns the line (for legends)."""
    pts = ellipse_points(center, matrix, scale, sqrt)
    return ax.plot(pts[0], pts[1], **kw)[0]


def add_scale_bar(ax: Any, length: float, label: str, loc: str = "lower right") -> None:
    """A horizontal bar of ``length`` data units labelled ``label`` (e.g. "500 N/m")."""
    from mpl_toolkits.axes_grid1.anchored_artists import AnchoredSizeBar

    bar = AnchoredSizeBar(ax.transData, length, label, loc, pad=0.4, frameon=False, size_vertical=0)
    ax.add_artist(bar)


def plot_push_button(
    attempts: Mapping[str, Attempt],
    path: str | Path,
    title: str = "",
    via_points: Mapping[str, Sequence[Any]] | None = None,
    required_force: float | None = None,
    force_limit: float | None = 40.0,
    threshold: float | None = 0.008,
    dpi: int = 80,
) -> Path:
    """Figs. 9–10 style, one column per method (e.g. reproduction / baseline / agent):
    stiffness ellipsoids along the path (x–z plane, 1 cm = 500 N/m) with the via-points marked
    and labelled with their phase; the contact force against the force the button needs and
    the force limit; the stiffness and the button travel over time. Attempts need traces
    (``record=True``); ``via_points`` maps a method to its :class:`ViaPoint` list."""
    plt = pyplot()
    names = list(attempts)
    via_points = via_points or {}
    fig, axes = plt.subplots(
        3,
        len(names),
        figsize=(4.3 * len(names), 10.5),
        squeeze=False,
        gridspec_kw={"height_ratios": [1.7, 1, 1]},
    )
    for col, name in enumerate(names):
        o = attempts[name]
        tr = o.traces
        if tr is None:
            raise ValueError(f"attempt {name!r} has no traces: run it with record=True")
        color = COLORS.get(name, "tab:blue")
        duration = float(tr.t[-1])
        status = "pressed" if o.state.pressed else "not pressed"
        # Row 1: the path and the stiffness ellipses to scale.
        ax = axes[0, col]
        ax.plot(tr.p_d[:, 0], tr.p_d[:, 2], color="0.65", lw=1, label="desired path p_d")
        ax.plot(tr.p[:, 0], tr.p[:, 2], color="k", lw=0.8, label="tcp")
        for i in np.linspace(0, len(tr.t) - 1, 14).astype(int):
            k2 = tr.stiffness[i][np.ix_([0, 2], [0, 2])]
            line = draw_ellipse(
                ax, tr.p_d[i, [0, 2]], k2, STIFFNESS_SCALE, sqrt=False, color=color, lw=0.9
            )
        line.set_label("stiffness K(t), x–z")
        for v in via_points.get(name, ()):
            i = round(v.phase * (len(tr.t) - 1))
            c = tr.p_d[i, [0, 2]]
            k2 = np.asarray(v.stiffness)[np.ix_([0, 2], [0, 2])]
            draw_ellipse(ax, c, k2, STIFFNESS_SCALE, sqrt=False, color="tab:red", lw=1.6)
            ax.plot(*c, "*", color="tab:red", ms=10)
            ax.annotate(
                f"φ={v.phase:.2f} ({v.phase * duration:.1f} s)",
                c,
                xytext=(6, 6),
                textcoords="offset points",
                fontsize=8,
                color="tab:red",
            )
        if via_points.get(name):
            ax.plot([], [], "*-", color="tab:red", label="via-points (phase)")
        ax.set(
            xlabel="x (m)",
            ylabel="z (m)",
            aspect="equal",
            title=f"{name}: {status}, held {o.state.hold_time:.2f} s",
        )
        add_scale_bar(ax, 500 * STIFFNESS_SCALE, "500 N/m")
        ax.legend(fontsize=7, loc="upper right")
        # Row 2: contact force against what the button needs and the limit.
        ax = axes[1, col]
        ax.plot(
            tr.t,
            np.linalg.norm(tr.contact_force, axis=1),
            color=color,
            label="contact force on the cap",
        )
        if required_force is not None:
            ax.axhline(
                required_force,
                color="tab:green",
                ls="--",
                lw=1,
                label=f"needed to hold the threshold ({required_force:.0f} N)",
            )
        if force_limit is not None:
            ax.axhline(
                force_limit,
                color="tab:red",
                ls=":",
                lw=1,
                label=f"force limit ({force_limit:.0f} N)",
            )
        ax.set(
            xlabel="t (s)",
            ylabel="force (N)",
            xlim=(0, duration),
            title=f"peak {o.state.peak_force:.1f} N",
        )
        ax.legend(fontsize=7, loc="upper left")
        # Row 3: stiffness entries and the button travel over time.
        ax = axes[2, col]
        for (i, j), lab in {(0, 0): "K_xx", (2, 2): "K_zz", (0, 2): "K_xz"}.items():
            ax.plot(tr.t, tr.stiffness[:, i, j], label=lab)
        for v in via_points.get(name, ()):
            ax.axvline(v.phase * duration, color="tab:red", ls=":", lw=0.8)
        ax.set(xlabel="t (s)", ylabel="stiffness (N/m)", xlim=(0, duration))
        ax2 = ax.twinx()
        ax2.plot(tr.t, 1e3 * tr.travel, color="k", alpha=0.35, label="button travel")
        if threshold is not None:
            ax2.axhline(
                1e3 * threshold,
                color="k",
                ls="--",
                lw=0.7,
                alpha=0.5,
                label=f"press threshold ({1e3 * threshold:.0f} mm)",
            )
        ax2.set_ylabel("travel (mm)")
        lines = ax.get_legend_handles_labels()
        more = ax2.get_legend_handles_labels()
        ax.legend(lines[0] + more[0], lines[1] + more[1], fontsize=7, loc="upper left")
    fig.suptitle(title or "push-button executions (paper, Figs. 9–10)")
    fig.tight_layout()
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def plot_learning_curve(ax: Any, evaluations: str | Path, episodes_per_step: int = 1) -> None:
    """Success rate on the fixed evaluation contexts against training episodes, from an
    ``EvalCallback`` log (``eval/evaluations.npz``), with its 95 % Wilson band."""
    with np.load(evaluations) as f:
        steps = np.asarray(f["timesteps"]) * episodes_per_step
        if "successes" not in f:
            raise ValueError(f"{evaluations} has no successes (not an is_success env)")
        succ = np.asarray(f["successes"], float)
    from kmpgym.stats import wilson_interval

    n = succ.shape[1]
    p = succ.mean(axis=1)
    band = np.array([wilson_interval(round(k * n), n) for k in p])
    ax.fill_between(steps, 100 * band[:, 0], 100 * band[:, 1], alpha=0.25, label="95 % interval")
    ax.plot(steps, 100 * p, "o-", label=f"success on {n} fixed contexts")
    ax.set(
        xlabel="training timesteps (decisions; one per v0 episode)",
        ylabel="success rate (%)",
        ylim=(-2, 102),
        title="learning curve",
    )
    ax.legend(fontsize=8, loc="lower right")
