"""Starting a viser server: host/port handling, the browser, and the serve loop."""

from __future__ import annotations

import errno
import ipaddress
import os
import socket
import sys
import time
import warnings
import webbrowser
from collections.abc import Callable

from ..errors import InputError

__all__ = ["port_is_free", "free_port", "start_server", "open_browser", "serve_forever"]

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8080


def _bind(s: socket.socket, host: str, port: int) -> None:
    """Bind, turning a bad host into a one-line :class:`InputError`."""
    try:
        s.bind((host, port))
    except socket.gaierror:
        raise InputError(f"--host {host!r} is not a known host name or address") from None
    except OSError as exc:
        if exc.errno in (errno.EADDRNOTAVAIL, errno.EAFNOSUPPORT):
            raise InputError(f"--host {host!r} is not an address of this machine: {exc.strerror}") from None
        raise


def port_is_free(host: str, port: int) -> bool:
    """True if a TCP socket can be bound to ``(host, port)`` now."""
    fam = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(fam, socket.SOCK_STREAM) as s:
        try:
            _bind(s, host, port)
        except InputError:
            raise
        except OSError:
            return False
    return True


def free_port(host: str = DEFAULT_HOST) -> int:
    """A TCP port that is free on ``host`` right now (chosen by the OS)."""
    fam = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(fam, socket.SOCK_STREAM) as s:
        _bind(s, host, 0)
        return int(s.getsockname()[1])


def start_server(host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, *, label: str = "stiffopt",
                 echo: Callable[[str], None] | None = print):
    """Start a :class:`viser.ViserServer` on ``host:port``.

    If ``port`` is in use a free port is picked and ``echo`` says so. ``port=0`` picks any free port.

    Returns:
        ``(server, url)``.
    """
    import viser

    if not (0 <= int(port) <= 65535):
        raise InputError(f"--port {port}; must be 0..65535")
    if not str(host).strip():
        raise InputError("--host '' would listen on every network interface; give an address "
                         "(127.0.0.1 for this machine only, 0.0.0.0 for every interface)")
    port = int(port)
    if port != 0 and not port_is_free(host, port):
        new = free_port(host)
        if echo:
            echo(f"port {port} on {host} is in use; using free port {new} instead")
        port = new
    elif port == 0:
        port = free_port(host)
    server = viser.ViserServer(host=host, port=port, label=label, verbose=False)
    actual = server.get_port()
    if actual != port and echo:
        echo(f"port {port} on {host} was taken meanwhile; using port {actual} instead")
    if not is_loopback(host):
        warnings.warn(f"the viewer listens on {host} port {actual} and has no authentication: "
                      f"everything it shows (robot, results, file names) is readable by anyone who "
                      f"can reach that port; use --host 127.0.0.1 (the default) unless the network "
                      f"is trusted", UserWarning, stacklevel=2)
    return server, f"http://{url_host(host)}:{actual}"


def is_loopback(host: str) -> bool:
    """True when ``host`` is a loopback address (127.0.0.0/8, ::1) or a name that resolves only
    to loopback addresses (``localhost``); False for the wildcards and every other address."""
    h = str(host).strip().strip("[]")
    try:
        return ipaddress.ip_address(h).is_loopback
    except ValueError:
        pass
    try:
        addrs = {ai[4][0] for ai in socket.getaddrinfo(h, None)}
    except (OSError, UnicodeError):
        return False
    try:
        return bool(addrs) and all(ipaddress.ip_address(a.split("%")[0]).is_loopback for a in addrs)
    except ValueError:
        return False


def url_host(host: str) -> str:
    """The host part of the URL for a bound address: the address itself (the server listens on
    ``127.0.0.1``, not on whatever ``localhost`` resolves to), ``127.0.0.1`` for the wildcard
    ``0.0.0.0``, brackets for IPv6."""
    if host in ("0.0.0.0", ""):
        return "127.0.0.1"
    if host == "::":
        return "[::1]"
    return f"[{host}]" if ":" in host else host


def _headless() -> bool:
    if sys.platform.startswith("linux"):
        return not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return False


def open_browser(url: str, echo: Callable[[str], None] = print) -> bool:
    """Open ``url`` in the default browser; on a headless machine print the URL instead.

    Returns:
        True if a browser was started.
    """
    if _headless():
        echo(f"no display (headless machine): open {url} in a browser")
        return False
    try:
        ok = webbrowser.open(url)
    except webbrowser.Error:
        ok = False
    if not ok:
        echo(f"no browser found: open {url} in a browser")
    return ok


def serve_forever(server, echo: Callable[[str], None] = print) -> None:
    """Block until Ctrl-C, then stop the server."""
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        echo("stopping the viewer")
    finally:
        server.stop()
