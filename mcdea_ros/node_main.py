"""The one ``main`` every executable of the package shares: init, build the
node, spin, clean shutdown on Ctrl-C / SIGTERM / external shutdown, and a
clear one-line error with exit code 2 when the configuration is invalid.

Ctrl-C and SIGTERM are handled here, not by rclpy's signal handler:
rclpy's shuts the context down at once, so a node interrupted while it
starts (compiling its kernels) failed on its next publisher with a
traceback, and a node stopped while running logged its closing lines to a
dead rosout ("Failed to publish log message to rosout"). Here an interrupt
while the node is built is a ``KeyboardInterrupt`` (the build stops, the
node closes what it opened); once it spins, the spin loop stops within
``SPIN_WAKE``; either way the node is destroyed while the context is
still valid, then the context is shut down.
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Callable

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from mcdea_sim.params import ConfigError

#: exit code of a node refused at start because a parameter or scene is invalid
EXIT_CONFIG = 2
#: the executor waits at most this long (s) before it looks for Ctrl-C again
SPIN_WAKE = 0.1


class _Interrupts:
    """SIGINT/SIGTERM: while the node is being built, a KeyboardInterrupt
    (to stop a compile); once it spins, a request the spin loop sees within
    SPIN_WAKE (raising inside the executor would leave a callback half-made:
    "coroutine ... was never awaited")."""

    def __init__(self) -> None:
        self.building = True
        self.requested = False

    def __call__(self, signum, frame) -> None:
        self.requested = True
        if self.building:
            raise KeyboardInterrupt(signal.Signals(signum).name)


def run_node(factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Create the node with ``factory`` and spin it until shutdown; returns the exit code.

    A node that fails while it is built cleans up after itself (its
    ``__init__`` closes what it opened); the error is one line on stderr.
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    # also where SIGINT was inherited ignored (a background job of a script),
    # as rclpy's own handler did
    interrupts = _Interrupts()
    previous = (signal.signal(signal.SIGINT, interrupts), signal.signal(signal.SIGTERM, interrupts))
    # an interrupt raised inside a ctypes callback (numba compiling) cannot
    # propagate: Python reports it as "Exception ignored" with a traceback.
    # It is ours and handled below: not reported.
    previous_hook = sys.unraisablehook

    def quiet_interrupts(unraisable) -> None:
        if not isinstance(unraisable.exc_value, KeyboardInterrupt):
            previous_hook(unraisable)

    sys.unraisablehook = quiet_interrupts
    node = None
    code = 0
    try:
        node = factory()
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        interrupts.building = False
        while rclpy.ok() and not interrupts.requested:
            executor.spin_once(timeout_sec=SPIN_WAKE)
    except KeyboardInterrupt:
        if node is None:
            print("interrupted while starting; nothing was left running", file=sys.stderr)
    except ExternalShutdownException:
        pass
    except Exception as exc:
        if interrupts.building and interrupts.requested:
            # the interrupt was raised inside a callback that swallowed it
            # (numba compiles through ctypes callbacks: "Exception ignored on
            # calling ctypes callback function") and the build failed of it
            if node is None:
                print("interrupted while starting; nothing was left running", file=sys.stderr)
        elif isinstance(exc, (ConfigError, ParameterException, ValueError)):
            print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
            code = EXIT_CONFIG
        else:
            raise
    finally:
        # a second Ctrl-C while closing does not cut the closing short
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        try:
            if node is not None:
                node.destroy_node()
            rclpy.try_shutdown()
        finally:
            signal.signal(signal.SIGINT, previous[0])
            signal.signal(signal.SIGTERM, previous[1])
            sys.unraisablehook = previous_hook
    return code
