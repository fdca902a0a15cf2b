"""Optional debug plots (matplotlib; off by default, Known error F8). Review normally goes through Rerun.

Both functions write a PNG only when asked (``out_path``) and use the real time axis from ``dt``.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np

from gbc_mj.errors import ConfigError
from gbc_mj.transforms import quat_to_mat

log = logging.getLogger(__name__)


def _plt() -> Any:
    try:
        import matplotlib  # noqa: PLC0415 (optional: only for debug plots)

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # noqa: PLC0415 (optional, after the backend is set)
    except ImportError:
        raise ConfigError("debug plots need matplotlib (pip install 'gbc-mj[dev]')") from None
    return plt


def plot_trajectory(root_pos_w: np.ndarray, root_quat_w: np.ndarray, out_path: str | Path, *, title: str = "",
                    axis_length_m: float = 0.1, max_frames: int = 20) -> Path:
    """3-D root trajectory (T, 3) [m] with body axes (red x, green y, blue z) at ~``max_frames`` frames."""
    plt = _plt()
    p = np.asarray(root_pos_w, dtype=np.float64)
    r = quat_to_mat(root_quat_w)
    fig = plt.figure(figsize=(8, 6))
    ax = fig.add_subplot(111, projection="3d")
    ax.plot(p[:, 0], p[:, 1], p[:, 2], "k-", lw=1.5, label="root")
    step = max(1, len(p) // max_frames)
    for i in range(0, len(p), step):
        for axis, color in enumerate("rgb"):
            d = r[i, :, axis] * axis_length_m
            ax.quiver(*p[i], *d, color=color, arrow_length_ratio=0.1)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(f"{title} root trajectory")
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out


def plot_filter_response(original: np.ndarray, filtered: np.ndarray, dt: float, out_path: str | Path, *,
                         title: str = "", cyclic_subseq: tuple[int, int] | None = None,
                         columns: list[int] | None = None, names: list[str] | None = None,
                         max_duration_s: float = 25.0) -> Path:
    """Original vs filtered (T, D) signals on a real time axis (t = k·dt [s]), the cyclic span shaded.

    Only ``columns`` (default: the first 6) are drawn, to keep the figure small.
    """
    plt = _plt()
    a = np.asarray(original, dtype=np.float64)
    b = np.asarray(filtered, dtype=np.float64)
    cols = list(range(min(6, a.shape[1]))) if columns is None else list(columns)
    n = min(a.shape[0], int(max_duration_s / dt) + 1)
    t = np.arange(n) * dt
    fig, axes = plt.subplots(len(cols), 1, figsize=(12, 2.2 * len(cols)), sharex=True, squeeze=False)
    for ax, c in zip(axes[:, 0], cols, strict=True):
        ax.plot(t, a[:n, c], "b-", alpha=0.6, lw=1, label="original")
        ax.plot(t, b[:n, c], "r-", lw=1.5, label="filtered")
        if cyclic_subseq is not None:
            ax.axvspan(cyclic_subseq[0] * dt, cyclic_subseq[1] * dt, color="g", alpha=0.15, label="cyclic span")
        ax.set_ylabel(names[c] if names else f"dim {c}")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(loc="upper right")
    axes[-1, 0].set_xlabel("time [s]")
    fig.suptitle(f"{title} filter response")
    fig.tight_layout()
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
