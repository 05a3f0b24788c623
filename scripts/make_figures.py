"""Regenerate the README pictures in docs/figures/ from real simulated runs.

    .venv/bin/python scripts/make_figures.py [--out docs/figures]

- case_a_frequency_response.png: case (a) swept 0 -> 120 Hz and back at
  1 Hz/s, amplitude of d_I with the peaks labelled (harmonic, mode) and the
  peaks of the paper's model ticked;
- case_d_beat.png: case (d), drives at 31 and 32 Hz, the beats;
- case_c_phase_tuning.png: case (c) swept 0 -> 120 Hz at 1 Hz/s for several
  relative phases theta, in-phase and antiphase modal amplitudes.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from mcdea_sim import experiments, scenes
from mcdea_sim.viz import derived, figures, rerun_log

#: the resonances of the paper's model for case (a) (Cao et al. 2019, MODEL.md), Hz
PAPER_MODEL_PEAKS_HZ = (31.0, 41.8, 62.3, 87.0)
SWEEP = (0.0, 120.0, 1.0)        # from Hz, to Hz, rate Hz/s (the paper's sweep)
THETAS = (0.0, math.pi / 4, math.pi / 2, 3 * math.pi / 4, math.pi)


def case_a(out: Path) -> None:
    scene = scenes.load("paper_case_a")
    f0, f1, rate = SWEEP
    window = rerun_log.sweep_window_s(rate)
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
    window = rerun_log.sweep_window_s(rate)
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "figures", help="output directory")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    began = time.perf_counter()
    for make in (case_a, case_d, case_c):
        start = time.perf_counter()
        make(args.out)
        print(f"{make.__name__}: {time.perf_counter() - start:.1f} s")
    print(f"figures in {args.out} ({time.perf_counter() - began:.1f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
