"""One figure style for everything (matplotlib, Agg-safe)."""

from __future__ import annotations

import matplotlib

matplotlib.use(matplotlib.get_backend() if matplotlib.get_backend() else "Agg")

import matplotlib.pyplot as plt  # noqa: E402

PAPER_COLOR = "tab:red"
OURS_COLOR = "tab:blue"


def style() -> None:
    plt.rcParams.update(
        {
            "figure.dpi": 110,
            "savefig.dpi": 130,
            "axes.grid": True,
            "grid.alpha": 0.3,
            "font.size": 9,
            "axes.titlesize": 10,
            "legend.fontsize": 8,
        }
    )


def new_figure(*args, **kwargs):
    style()
    return plt.subplots(*args, constrained_layout=True, **kwargs)


def save(fig, path) -> str:
    fig.savefig(path)
    plt.close(fig)
    return str(path)
