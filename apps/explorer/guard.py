"""What the explorer accepts from its websocket: connections from its own page only, and GUI values a browser could
have sent.

viser applies whatever a client sends: any page the user's browser visits can open `ws://127.0.0.1:PORT` (browsers
do not apply the same-origin policy to websockets), and a forged client can put any value into any control, a
dropdown option that does not exist, a NaN into a slider, a property other than the value. Two guards sit between
viser's websocket and its handlers:

* `OriginGuard` refuses a connection whose `Origin` header is not the explorer's own page (or one the user allowed
  with `--allow-origin`): it is closed (1008) and nothing it sent is handled.
* `InputGuard` checks every GUI update before viser applies it: only `value`, of an enabled and visible control,
  and for a slider a finite number in [min, max], for a checkbox a bool, for a dropdown or button group one of its
  options, for a button `true`. Anything else is dropped and reported (`on_refused`), so the page can show it.

viser has no public hook for either, so both attach to its internals (`_websock_server`, `gui._handle_gui_updates`,
`gui._gui_input_handle_from_uuid`); `_internals` fails loudly when a viser version lacks them, so the explorer never
serves unguarded.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any
from urllib.parse import urlsplit

import viser
from viser import _messages

Report = Callable[[str], None]
ANY_ORIGIN = "*"
LOOPBACK_NAMES = frozenset({"127.0.0.1", "localhost", "::1"})
WILDCARD_HOSTS = frozenset({"", "0.0.0.0", "::"})


def _internals(server: viser.ViserServer) -> tuple[Any, Any]:
    """viser's websocket server and GUI API, checked for the internals the guards use."""
    ws, gui = getattr(server, "_websock_server", None), server.gui
    needed = [(ws, "_live_connections"), (ws, "_handle_incoming_message"), (ws, "register_handler"),
              (gui, "_handle_gui_updates"), (gui, "_gui_input_handle_from_uuid")]
    missing = [name for owner, name in needed if not hasattr(owner, name)]
    if missing:
        raise RuntimeError(f"viser {viser.__version__} lacks {missing}: the explorer's websocket checks cannot be "
                           f"installed, and it does not serve without them")
    return ws, gui


# ---------------------------------------------------------------- origins
def page_hostnames(host: str) -> frozenset[str]:
    """The host names under which a browser shows the explorer's own page, for the address it binds."""
    host = host.strip("[]").lower()
    if host in WILDCARD_HOSTS or host in LOOPBACK_NAMES or host.startswith("127."):
        return LOOPBACK_NAMES | ({host} - WILDCARD_HOSTS)
    return frozenset({host})


def origin_allowed(origin: str | None, host: str, port: int, allowed: tuple[str, ...] = ()) -> bool:
    """True for the explorer's own page (http(s)://HOST:PORT, HOST a name of the bound address) or an origin in
    `allowed` (`ANY_ORIGIN` accepts all). A connection without an Origin header is refused: browsers always send
    one, and the check is meaningless for other clients, which can send any header they like."""
    if ANY_ORIGIN in allowed:
        return True
    if origin is None:
        return False
    if origin.rstrip("/").lower() in {a.rstrip("/").lower() for a in allowed}:
        return True
    try:
        parts = urlsplit(origin)
        origin_port = parts.port or {"http": 80, "https": 443}.get(parts.scheme)
    except ValueError:
        return False
    return parts.scheme in ("http", "https") and parts.hostname in page_hostnames(host) and origin_port == port


class OriginGuard:
    """Refuse websocket connections whose Origin `allowed(origin)` rejects; their messages are never handled."""

    def __init__(self, server: viser.ViserServer, allowed: Callable[[str | None], bool], on_refused: Report) -> None:
        self._ws, _ = _internals(server)
        self._allowed, self._on_refused = allowed, on_refused
        self._refused: set[int] = set()
        forward = self._ws._handle_incoming_message

        async def handle_if_accepted(client_id: int, message: Any) -> None:
            if client_id not in self._refused:
                await forward(client_id, message)

        self._ws._handle_incoming_message = handle_if_accepted  # the instance attribute shadows viser's method
        self._ws.on_client_connect(self._check)
        self._ws.on_client_disconnect(lambda conn: self._refused.discard(conn.client_id))
        self._ws.disconnect_all_clients()  # a connection made before the guard reconnects through it

    async def _check(self, conn: Any) -> None:
        connection = self._ws._live_connections.get(conn.client_id)
        request = getattr(connection, "request", None)
        origin = request.headers.get("Origin") if request is not None else None
        if self._allowed(origin):
            return
        self._refused.add(conn.client_id)

        async def drop(client_id: int, message: Any) -> None:
            return None

        conn._handle_incoming_message = drop  # its own handlers (viser's camera handler) too
        self._on_refused(f"refused a websocket connection from origin {origin!r}: not this page "
                         f"(--allow-origin accepts another)")
        if connection is not None:
            await connection.close(1008, "origin not allowed")


# ---------------------------------------------------------------- GUI values
def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def value_problem(handle: Any, value: Any) -> str | None:
    """Why `value` is not one the page could send for `handle`, or None when it is."""
    if handle.disabled or not handle.visible:
        return "the control is disabled"
    if isinstance(handle, viser.GuiButtonHandle):
        ok, expected = value is True, "true (a click)"
    elif isinstance(handle, viser.GuiCheckboxHandle):
        ok, expected = isinstance(value, bool), "true or false"
    elif isinstance(handle, viser.GuiSliderHandle):
        number = isinstance(value, (int, float)) and not isinstance(value, bool)
        ok = number and math.isfinite(value) and handle.min <= value <= handle.max
        expected = f"a finite number in [{handle.min:g}, {handle.max:g}]"
    elif isinstance(handle, (viser.GuiDropdownHandle, viser.GuiButtonGroupHandle)):
        ok, expected = isinstance(value, str) and value in handle.options, "one of its options"
    else:
        return "the control takes no input"
    return None if ok else f"expected {expected}, got {_short(value)}"


def update_problem(handle: Any, updates: Any) -> str | None:
    """Why a GUI update message's `updates` for `handle` is refused: a page sends exactly {"value": ...}."""
    if not isinstance(updates, dict) or list(updates) != ["value"]:
        keys = sorted(map(str, updates)) if isinstance(updates, dict) else _short(updates)
        return f"only its value may be set, got {keys}"
    return value_problem(handle, updates["value"])


class InputGuard:
    """Check every GuiUpdateMessage before viser applies it (see the module docstring); report what it drops."""

    def __init__(self, server: viser.ViserServer, on_refused: Report) -> None:
        self._ws, gui = _internals(server)
        self._handles: dict[str, Any] = gui._gui_input_handle_from_uuid
        self._forward = gui._handle_gui_updates
        self._on_refused = on_refused
        self._ws.unregister_handler(_messages.GuiUpdateMessage, self._forward)
        self._ws.register_handler(_messages.GuiUpdateMessage, self.handle)

    async def handle(self, client_id: int, message: Any) -> None:
        handle = self._handles.get(getattr(message, "uuid", None))
        if handle is None:  # a control that no longer exists (a page from before a rebuild): nothing to do
            return
        problem = update_problem(handle, getattr(message, "updates", None))
        if problem is not None:
            self._on_refused(f"ignored input for {handle.label!r}: {problem}")
            return
        await self._forward(client_id, message)
