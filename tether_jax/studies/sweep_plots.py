"""Figures of sweeps: an output against one case axis, one line per value of the others (Figs. 22, 26).

Works on the ``xarray.Dataset`` of :func:`tether_jax.sweep`: for a grid the
axis is one of its dimensions; for a list of cases (one ``case`` dimension)
it is a coordinate along ``case`` and the cases are drawn in its order.
"""

from __future__ import annotations

import itertools

import numpy as np

from . import plots

__all__ = ["plot_against", "series"]


def series(ds, name: str, x: str):
    """(x values (X,), values (X, L), labels (L,)): ``ds[name]`` against axis ``x``, one column per line.

    The other dimensions of the variable (the other case axes, ``mode``, ...)
    give one line each, labelled with their values.
    """
    da = ds[name]
    if x in da.dims:
        others = [d for d in da.dims if d != x]
        values = da.transpose(x, *others).values.reshape(da.sizes[x], -1)
        combos = itertools.product(*(ds[d].values.tolist() for d in others))
        labels = [", ".join(f"{d} {_fmt(v)}" for d, v in zip(others, c, strict=True)) for c in combos]
        return ds[x].values, values, labels
    if "case" not in da.dims or x not in ds.coords:
        raise ValueError(f"{name} has no axis {x!r}: its dimensions are {da.dims}")
    order = np.argsort(ds[x].values, kind="stable")
    others = [d for d in da.dims if d != "case"]
    values = da.transpose("case", *others).values.reshape(da.sizes["case"], -1)[order]
    combos = itertools.product(*(ds[d].values.tolist() for d in others))
    labels = [", ".join(f"{d} {_fmt(v)}" for d, v in zip(others, c, strict=True)) for c in combos]
    return ds[x].values[order], values, labels


def _fmt(v) -> str:
    return f"{v:g}" if isinstance(v, (int, float, np.number)) else str(v)


def plot_against(ds, panels, x: str, path, *, title: str | None = None) -> str:
    """One panel per ``(variable, scale, y label)`` of ``panels``, each against axis ``x``; saved to ``path``.

    ``scale`` divides the values (e.g. 1e3 for km). Infeasible cases (NaN)
    leave gaps; a line with a single case is drawn as a marker.
    """
    fig, axes = plots.new_figure(1, len(panels), figsize=(4.2 * len(panels), 3.4), squeeze=False)
    x_units = ds[x].attrs.get("units", "")
    for ax, (name, scale, ylabel) in zip(axes[0], panels, strict=True):
        xs, values, labels = series(ds, name, x)
        many = values.shape[1] > 1
        for col, label in enumerate(labels):
            ax.plot(xs, values[:, col] / scale, "o-", ms=4, label=label or None)
        ax.set(xlabel=f"{ds[x].attrs.get('long_name', x)} ({x_units})", ylabel=ylabel)
        if many and len(labels) <= 12:
            ax.legend()
    if title:
        fig.suptitle(title)
    return plots.save(fig, path)
