"""Plot like the paper's Fig. 6(e): 2-D tip paths during loading, measured and modelled."""

from __future__ import annotations

from pathlib import Path

import numpy as np

DEFAULT_FIG6E = ("IO-L", "OS-IF-R", "OB-IH-L", "OB-IF-R")


def plot_tip_paths(steps, path: str | Path, configs=DEFAULT_FIG6E,
                   title: str = "Tip position during tendon loading") -> Path:
    """Write a PNG of the x-z tip paths (mm, base frame) of ``configs``.

    steps : StepRecord sequence; loading poses (and the start pose) are drawn in order,
    measured (tracker) as markers and the model as a line. Configurations absent from
    ``steps`` are skipped. Written atomically.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tacter_ctrl.experiments.records import write_atomic

    fig, ax = plt.subplots(figsize=(6.5, 6))
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    drawn = 0
    for k, name in enumerate(configs):
        poses = [s for s in steps if s.config == name and (s.loading or s.phase == "start")]
        if not poses:
            continue
        c = colors[k % len(colors)]
        meas = np.array([s.tip for s in poses]) * 1e3
        mod = np.array([s.model_tip for s in poses]) * 1e3
        ax.plot(mod[:, 0], mod[:, 2], "-", color=c, lw=1.5, label=f"{name} model")
        ax.plot(meas[:, 0], meas[:, 2], "o", color=c, ms=4, mfc="none",
                label=f"{name} measured")
        drawn += 1
    ax.set_xlabel("x (mm, toward the outer tendon)")
    ax.set_ylabel("z (mm, along the shaft)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.set_title(title)
    if drawn:
        ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return write_atomic(path, buf.getvalue())
