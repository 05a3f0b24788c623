"""Regenerate the README pictures in docs/figures/ from real simulated runs.

    .venv/bin/python scripts/make_figures.py [--out docs/figures]

- case_a_frequency_response.png: case (a) swept 0 -> 120 Hz and back at
  1 Hz/s, amplitude of d_I with the peaks labelled (harmonic, mode) and the
  peaks of the paper's model ticked;
- case_d_beat.png: case (d), drives at 31 and 32 Hz, the beats;
- case_c_phase_tuning.png: case (c) swept 0 -> 120 Hz at 1 Hz/s for several
  relative phases theta, in-phase and antiphase modal amplitudes;
- case_b_ratio_map.png: case (b), a campaign of sweeps over the AC/DC ratio
  (fixed mean-square voltage): the amplitude of peaks 1-6 against the ratio;
- case_c_theta_map.png: case (c), a campaign of steady points over drive
  frequency x theta (amplitude of d_I as a map) and a campaign of sweeps
  over theta (peaks 1-6 against theta).

``--only case_b_map`` (any of the names above without .png's suffix, or
the function names) makes just those; the campaigns run on a LocalCluster
of one worker per core.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np

from mcdea_sim import scenes
from mcdea_sim.studies import campaign, experiments
from mcdea_sim.viz import derived, figures, sweep_log

#: the resonances of the paper's model for case (a) (Cao et al. 2019, MODEL.md), Hz
PAPER_MODEL_PEAKS_HZ = (31.0, 41.8, 62.3, 87.0)
SWEEP = (0.0, 120.0, 1.0)        # from Hz, to Hz, rate Hz/s (the paper's sweep)
THETAS = (0.0, math.pi / 4, math.pi / 2, 3 * math.pi / 4, math.pi)


def case_a(out: Path) -> None:
    scene = scenes.load("paper_case_a")
    f0, f1, rate = SWEEP
    window = sweep_log.sweep_window_s(rate)
    runs = {"forward": experiments.sweep(scene, f0, f1, rate),
            "backward": experiments.sweep(scene, f1, f0, rate)}
    curves = {d: figures.sweep_curve(r.samples.t, r.samples.column("d_I"), r.drive_hz, window)
              for d, r in runs.items()}
    fig = figures.frequency_response_figure(
        curves, {d: r.peaks for d, r in runs.items()},
        title=f"Case (a): $\\phi_I$ = 1.74 kV + 1.74 kV cos $\\Omega t$, $\\phi_{{II}}$ = 0; "
              f"chirp {f0:g} $\\leftrightarrow$ {f1:g} Hz at {rate:g} Hz/s",
        reference_hz=PAPER_MODEL_PEAKS_HZ, reference_label="peaks of the paper's model")
    fig.savefig(out / "case_a_frequency_response.png", dpi=130)
    for d, r in runs.items():
        print(f"  case a {d}: " + ", ".join(f"{p.drive_hz:.1f} Hz {p.harmonic} {p.mode} "
                                            f"{p.amplitude_m * 1e3:.2f} mm" for p in r.peaks))


def case_d(out: Path) -> None:
    scene = scenes.load("paper_case_d")
    samples = scene.simulator().run(scene.run.duration)
    fig = figures.beat_figure(samples.t, samples.column("d_I"), samples.column("d_II"),
                              (scene.drive[0].freq, scene.drive[1].freq),
                              title="Case (d): both membranes 1.74 kV + 1.74 kV cos, different frequencies")
    fig.savefig(out / "case_d_beat.png", dpi=130)


def case_c(out: Path) -> None:
    f0, f1, rate = SWEEP
    window = sweep_log.sweep_window_s(rate)
    curves, peaks = [], []
    for theta in THETAS:
        scene = scenes.load("paper_case_c", {"drive.II.phase": theta})
        r = experiments.sweep(scene, f0, f1, rate)
        in_phase, antiphase = derived.modal_coordinates(r.samples.column("d_I"), r.samples.column("d_II"))
        freq, amp_in = figures.sweep_curve(r.samples.t, in_phase, r.drive_hz, window)
        _, amp_anti = figures.sweep_curve(r.samples.t, antiphase, r.drive_hz, window)
        curves.append((theta, freq, amp_in, amp_anti))
        peaks.append(r.peaks)
        print(f"  case c theta {theta:.3f}: " + ", ".join(
            f"{p.drive_hz:.1f} Hz {p.harmonic} {p.mode}" for p in r.peaks))
    fig = figures.phase_tuning_figure(
        curves, title="Case (c): both membranes 1.74 kV + 1.74 kV cos, II shifted by $\\theta$; "
                      f"chirp {f0:g} $\\to$ {f1:g} Hz at {rate:g} Hz/s", peaks=peaks)
    fig.savefig(out / "case_c_phase_tuning.png", dpi=130)


#: peak number of each kind of resonance peak (the paper's numbering, MODEL.md)
PEAK_NUMBER = {("super", "in-phase"): 1, ("super", "antiphase"): 2, ("primary", "in-phase"): 3,
               ("primary", "antiphase"): 4, ("sub", "in-phase"): 5, ("sub", "antiphase"): 6}
#: grids of the campaign figures (small enough for a few minutes on 2 cores)
CASE_B_RATIOS = "drive.I.ratio=0.1:1.0:10"
CASE_B_SWEEP = {"from": 0.0, "to": 140.0, "rate": 1.0}
CASE_C_MAP = ("drive.freq=20:140:61", "drive.II.phase=0:6.283185307179586:13")
CASE_C_THETAS = "drive.II.phase=0:6.283185307179586:13"
CASE_C_SWEEP = {"from": 0.0, "to": 180.0, "rate": 1.0}


def _campaign(scene: str, grid, experiment: str, options: dict, work: Path):
    spec = campaign.build(scene, {}, [campaign.parse_grid(g) for g in grid], experiment, options, 1)
    out = work / f"{scene}_{experiment}_{spec.fingerprint()[:12]}.zarr"
    report = campaign.run(spec, out)
    print(f"  {scene} {experiment}: {report.points} points, {report.points_computed} computed "
          f"in {report.wall_s:.1f} s")
    return campaign.open_result(out)


def _peaks_by_number(ds, axis: str) -> dict[int, np.ndarray]:
    """Largest amplitude of each numbered peak at each value of ``axis`` (NaN: absent)."""
    out = {n: np.full(ds.sizes[axis], np.nan) for n in PEAK_NUMBER.values()}
    for i in range(ds.sizes[axis]):
        point = ds.isel({axis: i})
        for k in range(int(min(point.n_peaks, ds.sizes["peak"]))):
            n = PEAK_NUMBER.get((str(point.peak_harmonic.values[k]), str(point.peak_mode.values[k])))
            amplitude = float(point.peak_amplitude.values[k])
            if n is not None and not amplitude <= out[n][i]:
                out[n][i] = amplitude
    return out


def _plot_peaks(ax, x, peaks: dict[int, np.ndarray], xlabel: str) -> None:
    for n, amplitude in peaks.items():
        if np.isfinite(amplitude).any():
            kind = next(k for k, v in PEAK_NUMBER.items() if v == n)
            ax.plot(x, amplitude * 1e3, "o-", label=f"peak {n} ({kind[0]}, {kind[1]})")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("peak amplitude of $d_I$, mm")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)


def case_b_map(out: Path, work: Path) -> None:
    import matplotlib.pyplot as plt
    ds = _campaign("paper_case_b", [CASE_B_RATIOS], "sweep", CASE_B_SWEEP, work)
    axis = "drive.I.ratio"
    fig, ax = plt.subplots(figsize=(7.5, 4.5), layout="constrained")
    _plot_peaks(ax, ds[axis].values, _peaks_by_number(ds, axis), "AC/DC ratio")
    ax.set_title("Case (b): fixed mean-square voltage ($\\sqrt{E_a}$ = 2131 V), chirp "
                 f"{CASE_B_SWEEP['from']:g} $\\to$ {CASE_B_SWEEP['to']:g} Hz at {CASE_B_SWEEP['rate']:g} Hz/s",
                 fontsize=9)
    fig.savefig(out / "case_b_ratio_map.png", dpi=130)


def case_c_map(out: Path, work: Path) -> None:
    import matplotlib.pyplot as plt
    steady = _campaign("paper_case_c", CASE_C_MAP, "steady", {"settle": 2.0, "window": 1.0}, work)
    swept = _campaign("paper_case_c", [CASE_C_THETAS], "sweep", CASE_C_SWEEP, work)
    theta = "drive.II.phase"
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.8), layout="constrained")
    amplitude = steady.amplitude.sel(membrane="I").transpose(theta, "drive.freq").values * 1e3
    mesh = left.pcolormesh(steady["drive.freq"].values, steady[theta].values / np.pi, amplitude,
                           shading="nearest", cmap="viridis")
    fig.colorbar(mesh, ax=left, label="steady amplitude of $d_I$, mm")
    left.set_xlabel("drive frequency, Hz")
    left.set_ylabel("$\\theta / \\pi$")
    left.set_title("steady state (2 s settling, 1 s window)", fontsize=9)
    _plot_peaks(right, swept[theta].values / np.pi, _peaks_by_number(swept, theta), "$\\theta / \\pi$")
    right.set_title(f"sweep peaks, chirp {CASE_C_SWEEP['from']:g} $\\to$ {CASE_C_SWEEP['to']:g} Hz "
                    f"at {CASE_C_SWEEP['rate']:g} Hz/s", fontsize=9)
    fig.suptitle("Case (c): both membranes 1.74 kV + 1.74 kV cos, II shifted by $\\theta$", fontsize=10)
    fig.savefig(out / "case_c_theta_map.png", dpi=130)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "figures", help="output directory")
    parser.add_argument("--only", action="append", help="make only this figure (repeatable)")
    parser.add_argument("--work", type=Path, help="folder of the campaigns' zarr stores "
                                                  "(kept: a second run reuses them; default: temporary)")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    began = time.perf_counter()
    makers = {"case_a": case_a, "case_d": case_d, "case_c": case_c,
              "case_b_map": case_b_map, "case_c_map": case_c_map}
    names = {"case_a_frequency_response": "case_a", "case_d_beat": "case_d",
             "case_c_phase_tuning": "case_c", "case_b_ratio_map": "case_b_map",
             "case_c_theta_map": "case_c_map"}
    chosen = [names.get(n, n) for n in (args.only or makers)]
    unknown = [n for n in chosen if n not in makers]
    if unknown:
        parser.error(f"--only {unknown[0]}: allowed: {', '.join(makers)}")
    import tempfile
    work = args.work or Path(tempfile.mkdtemp(prefix="mcdea_figures_"))
    work.mkdir(parents=True, exist_ok=True)
    for name in chosen:
        make = makers[name]
        start = time.perf_counter()
        if name.endswith("_map"):
            make(args.out, work)
        else:
            make(args.out)
        print(f"{make.__name__}: {time.perf_counter() - start:.1f} s")
    print(f"figures in {args.out} ({time.perf_counter() - began:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
