"""The classic fixed-step Runge-Kutta method of order 4."""

from __future__ import annotations

from .erk import erk, table

# fsal: f(t + h, y_new) is evaluated (and reused as the next first stage, so
# it costs nothing), so a step that ends past a physical limit is rejected
# and halved instead of accepted.
RK4 = erk("rk4", 4, table(
    A=[[0, 0, 0, 0], [0.5, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, 1, 0]],
    B=[1 / 6, 1 / 3, 1 / 3, 1 / 6], C=[0, 0.5, 0.5, 1], fsal=True),
    summary="classic fixed-step Runge-Kutta, order 4")

