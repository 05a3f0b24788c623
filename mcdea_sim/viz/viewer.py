"""Rerun viewer addresses, checked without importing Rerun (the device
node validates ``rerun_url`` at start; the logging happens elsewhere)."""

from __future__ import annotations

from ..params import ConfigError


def viewer_target(url: str, field: str = "rerun_url") -> tuple[str, str | int]:
    """Check a viewer address: ``("connect", url)`` for
    ``rerun+http://HOST:PORT/proxy`` (or ``rerun://``, ``rerun+https://``),
    a running viewer to push to; ``("serve", port)`` for ``serve`` or
    ``serve:PORT``, a server on 127.0.0.1 that viewers connect to."""
    url = url.strip()
    if url == "serve" or url.startswith("serve:"):
        port_text = url.partition(":")[2] or "9876"
        try:
            port = int(port_text)
        except ValueError:
            port = -1
        if not 1 <= port <= 65535:
            raise ConfigError(f"{field} = {url!r}: port must be an integer 1..65535 (serve:PORT)")
        return "serve", port
    if not url.startswith(("rerun://", "rerun+http://", "rerun+https://")) or not url.endswith("/proxy"):
        raise ConfigError(f"{field} = {url!r}: allowed are rerun+http://HOST:PORT/proxy "
                          f"(also rerun://, rerun+https://), serve or serve:PORT")
    return "connect", url


def viewer_uri(url: str) -> str:
    """The address a viewer opens (``rerun URI``) for the ``url`` of :func:`viewer_target`."""
    kind, where = viewer_target(url)
    return f"rerun+http://127.0.0.1:{where}/proxy" if kind == "serve" else str(where)
