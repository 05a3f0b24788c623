"""The report of a fit: the text report and the plot of measured against
simulated readings."""

from __future__ import annotations

from pathlib import Path

from .measurements import Measurements
from .peaks import SWEEP_FROM_HZ, SWEEP_RATE, SWEEP_TO_HZ
from .result import FitError, FitResult
from .time_series import series


def format_report(result: FitResult) -> str:
    """The text report of a fit."""
    x = result.extra
    lines = []
    if "recording" in x:
        skipped = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in x["skipped"].items() if v)
        lines.append(f"{x['recording']}: {x['source']} recording, scene {x['scene']}, "
                     f"{x['readings']} readings ({x['time_base']}), {x['commands']} commands"
                     + (f"; skipped {skipped}" if skipped else ""))
    else:
        lines.append(f"scene {x['scene']}: sweep peaks {SWEEP_FROM_HZ:g} -> {SWEEP_TO_HZ:g} Hz "
                     f"at {SWEEP_RATE:g} Hz/s against " + ", ".join(f"{t:g}" for t in x["target_peaks_hz"])
                     + " Hz")
    lines.append(f"{'parameter':28s} {'start':>12s} {'fitted':>12s} {'std error':>11s} {'change':>8s}")
    for k, s, f, e in zip(result.keys, result.start, result.fitted, result.stderr):
        lines.append(f"{k:28s} {s:12.6g} {f:12.6g} {e:11.3g} {100 * (f / s - 1):+7.2f}%")
    if len(result.keys) > 1:
        lines.append("correlation: " + "; ".join(
            f"{result.keys[i]} / {result.keys[j]} {result.correlation[i, j]:+.3f}"
            for i in range(len(result.keys)) for j in range(i + 1, len(result.keys))))
    unit = " m" if x.get("rms_unit") == "m" else " (relative)"
    lines.append(f"residual RMS {result.rms_before:.4g}{unit} before, {result.rms_after:.4g}{unit} "
                 f"after; {result.n_residuals} residuals, {result.runs} runs in "
                 f"{result.evaluations} evaluations")
    allowed = x.get("rms_allowed")
    verdict = "fitted" if result.fitted_ok else "NOT FITTED (warnings on stderr)"
    lines.append(f"{verdict}: optimizer {'converged' if result.converged else 'did not converge'} "
                 f"({result.message})" + (f"; residual allowed {allowed:.4g}{unit}"
                                          if allowed is not None else ""))
    if "peaks_after_hz" in x:
        for label, key, worst in (("before", "peaks_before_hz", "max_relative_error_before"),
                                  ("after", "peaks_after_hz", "max_relative_error_after")):
            text = "  ".join("missing" if p is None else f"{p:6.2f}" for p in x[key])
            lines.append(f"peaks {label:6s} {text} Hz, largest error {100 * x[worst]:.2f} %")
    return "\n".join(lines)


def plot_time_series(data: Measurements, result: FitResult, path: str | Path) -> None:
    """Measured against simulated readings before and after the fit, written
    to ``path`` via a temporary file (nothing half-written)."""
    import os

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    before, after = series(data, result.keys, [result.start, result.fitted])
    sides = [k for k, (t, _) in enumerate(data.readings) if len(t)]
    fig, axes = plt.subplots(len(sides), 1, figsize=(9, 3.2 * len(sides)), squeeze=False,
                             sharex=True)
    for ax, side in zip(axes[:, 0], sides):
        t, measured = data.readings[side]
        ax.plot(t, measured * 1e3, ".", ms=2, color="0.4", label="measured")
        ax.plot(t, before[side] * 1e3, "-", lw=0.8, color="tab:orange", label="start")
        ax.plot(t, after[side] * 1e3, "-", lw=0.8, color="tab:blue", label="fitted")
        ax.set_ylabel(f"laser {('I', 'II')[side]} range, mm")
        ax.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time, s")
    fitted = ", ".join(f"{k} = {v:.5g}" for k, v in zip(result.keys, result.fitted))
    axes[0, 0].set_title(f"{data.path.name}: {fitted}", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{path.suffix}")
    try:
        fig.savefig(tmp)
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        tmp.unlink(missing_ok=True)


PLOT_SUFFIXES = (".png", ".pdf", ".svg")


def check_plot_path(path: str | None) -> None:
    if path is None:
        return
    p = Path(path)
    if p.suffix not in PLOT_SUFFIXES:
        raise FitError(f"--plot {path}: allowed suffixes are {', '.join(PLOT_SUFFIXES)}")
    if not p.parent.exists() or not p.parent.is_dir():
        raise FitError(f"--plot {path}: directory {p.parent} does not exist")
