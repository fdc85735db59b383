"""Tornado, scatter and Sobol plots of a study (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

import io
from collections.abc import Mapping
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from pcnl_rig.analysis.sensitivity.measures import measure_matrix

if TYPE_CHECKING:
    from matplotlib.figure import Figure

_MEASURE_LABEL = {"pearson": "Pearson", "spearman": "Spearman (rank)", "kendall": "Kendall", "src": "SRC",
                  "rsrc": "rank SRC", "pcc": "partial", "prcc": "rank partial"}


def _figure(width: float, height: float) -> Figure:
    # The object-oriented API with no pyplot: no global state, safe in threads and without a display.
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=110, layout="constrained")


def to_png(fig: Figure) -> bytes:
    """Render a figure to PNG bytes."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def tornado(measures: pd.DataFrame, output: str, labels: Mapping[str, str], title: str = "") -> Figure:
    """One output's seven measures for every parameter, as horizontal bars sorted by the largest |PRCC| on top."""
    wide = measure_matrix(measures, output)
    order = wide["prcc"].abs().fillna(0.0).sort_values().index if "prcc" in wide else wide.index
    wide = wide.loc[order]
    k, m = len(wide), len(wide.columns)
    fig = _figure(7.5, 1.2 + 0.9 * k)
    ax = fig.add_subplot()
    height = 0.8 / m
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    for j, meas in enumerate(wide.columns):
        y = np.arange(k) + 0.4 - height * (j + 0.5)  # Pearson on top of each group, as in the legend
        ax.barh(y, wide[meas].fillna(0.0).to_numpy(), height=height, color=cmap(j), label=_MEASURE_LABEL[meas])
    ax.set_yticks(np.arange(k), [labels.get(p, p) for p in wide.index])
    ax.axvline(0.0, color="black", linewidth=0.8)
    ax.set_xlim(-1.05, 1.05)
    ax.set_xlabel("sensitivity measure")
    ax.set_title(title or output)
    ax.grid(axis="x", alpha=0.3)
    ax.legend(fontsize="small", loc="center left", bbox_to_anchor=(1.01, 0.5))
    return fig


def scatter_grid(samples: pd.DataFrame, outputs: pd.DataFrame, parameters: list[str],
                 labels: Mapping[str, str]) -> Figure:
    """Every output (rows) against every varied parameter (columns)."""
    n_out, n_par = len(outputs.columns), len(parameters)
    fig = _figure(2.8 * n_par + 0.6, 2.3 * n_out + 0.4)
    axes = fig.subplots(n_out, n_par, squeeze=False)
    size = 6.0 if len(samples) <= 2000 else 1.5
    for r, out_name in enumerate(outputs.columns):
        for c, par in enumerate(parameters):
            ax = axes[r][c]
            ax.scatter(samples[par], outputs[out_name], s=size, alpha=0.6, linewidths=0)
            if r == n_out - 1:
                ax.set_xlabel(labels.get(par, par))
            if c == 0:
                ax.set_ylabel(str(out_name))
            ax.grid(alpha=0.3)
    return fig


def sobol_bars(sobol: pd.DataFrame, output: str, labels: Mapping[str, str]) -> Figure:
    """First- and total-order Sobol' indices of one output, with their confidence intervals."""
    sub = sobol[sobol["output"] == output]
    k = len(sub)
    fig = _figure(6.0, 1.2 + 0.7 * k)
    ax = fig.add_subplot()
    y = np.arange(k)
    ax.barh(y - 0.2, sub["S1"].fillna(0.0), height=0.4, xerr=sub["S1_conf"].fillna(0.0), label="first order S1")
    ax.barh(y + 0.2, sub["ST"].fillna(0.0), height=0.4, xerr=sub["ST_conf"].fillna(0.0), label="total order ST")
    ax.set_yticks(y, [labels.get(p, p) for p in sub["parameter"]])
    ax.set_xlabel("Sobol' index")
    ax.set_title(f"{output}: variance-based indices")
    ax.grid(axis="x", alpha=0.3)
    ax.legend(fontsize="small")
    return fig

