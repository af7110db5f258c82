"""Headless Chromium over the DevTools protocol, with the network off, using only the stdlib.

The report's browser test (``tests/test_report_browser.py``) opens a page over ``file://``,
waits for it to load, runs a script in it, collects console errors and every requested URL,
and takes a full-page screenshot. Chromium is started with every background service off and
its network pointed at a closed port (``--proxy-server=127.0.0.1:9``, all host names
unresolvable), and is driven through a minimal RFC 6455 websocket client (text frames, client
masking, fragmentation, ping/pong): no download, no extra dependency.

Also a tool: ``python tests/chromium.py report/index.html report/screenshot.png``.
"""

from __future__ import annotations

import base64
import contextlib
import http.client
import json
import os
import shutil
import socket
import struct
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

CHROMIUM_CANDIDATES = ("chromium", "chromium-browser", "google-chrome", "/usr/bin/chromium")
WINDOW = (1300, 900)
NETWORK_OFF_FLAGS = (
    "--proxy-server=127.0.0.1:9",
    "--proxy-bypass-list=<-loopback>",
    "--host-resolver-rules=MAP * ~NOTFOUND",
)
QUIET_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--no-default-browser-check",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-extensions",
    "--disable-default-apps",
    "--disable-domain-reliability",
    "--disable-client-side-phishing-detection",
    "--disable-breakpad",
    "--disable-dev-shm-usage",
    "--metrics-recording-only",
    "--mute-audio",
    "--hide-scrollbars",
)


def find_chromium() -> str | None:
    """``RAFNN_TEST_CHROMIUM``, else the first Chromium on the PATH."""
    configured = os.environ.get("RAFNN_TEST_CHROMIUM")
    if configured:
        return configured if Path(configured).is_file() else None
    for name in CHROMIUM_CANDIDATES:
        found = shutil.which(name)
        if found:
            return found
    return None


# --------------------------------------------------------------------------------------------- websocket


class WebSocket:
    """A blocking websocket client: just what the DevTools protocol needs."""

    def __init__(self, host: str, port: int, path: str, timeout: float = 30.0) -> None:
        self.sock = socket.create_connection((host, port), timeout=timeout)
        key = base64.b64encode(os.urandom(16)).decode()
        request = (
            f"GET {path} HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n"
        )
        self.sock.sendall(request.encode())
        response = b""
        while b"\r\n\r\n" not in response:
            chunk = self.sock.recv(4096)
            if not chunk:
                raise ConnectionError("websocket handshake: connection closed")
            response += chunk
        head, _, self.buffer = response.partition(b"\r\n\r\n")
        if not head.startswith(b"HTTP/1.1 101"):
            raise ConnectionError(f"websocket handshake refused: {head.splitlines()[0]!r}")

    def _read(self, count: int) -> bytes:
        while len(self.buffer) < count:
            chunk = self.sock.recv(max(65536, count - len(self.buffer)))
            if not chunk:
                raise ConnectionError("websocket closed")
            self.buffer += chunk
        data, self.buffer = self.buffer[:count], self.buffer[count:]
        return data

    def _send_frame(self, opcode: int, payload: bytes) -> None:
        header = bytes([0x80 | opcode])
        length = len(payload)
        if length < 126:
            header += bytes([0x80 | length])
        elif length < 1 << 16:
            header += bytes([0x80 | 126]) + struct.pack("!H", length)
        else:
            header += bytes([0x80 | 127]) + struct.pack("!Q", length)
        mask = os.urandom(4)
        masked = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
        self.sock.sendall(header + mask + masked)

    def send(self, text: str) -> None:
        self._send_frame(0x1, text.encode())

    def receive(self) -> str:
        parts: list[bytes] = []
        while True:
            first, second = self._read(2)
            opcode, length = first & 0x0F, second & 0x7F
            if length == 126:
                (length,) = struct.unpack("!H", self._read(2))
            elif length == 127:
                (length,) = struct.unpack("!Q", self._read(8))
            mask = self._read(4) if second & 0x80 else None
            payload = self._read(length)
            if mask:
                payload = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
            if opcode == 0x9:  # ping
                self._send_frame(0xA, payload)
                continue
            if opcode == 0x8:
                raise ConnectionError("websocket closed by the browser")
            if opcode in (0x0, 0x1, 0x2):
                parts.append(payload)
                if first & 0x80:
                    return b"".join(parts).decode()

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._send_frame(0x8, b"")
        self.sock.close()


# --------------------------------------------------------------------------------------------- browser


@dataclass
class PageVisit:
    """What a visit saw: the script's result, console errors, every requested URL."""

    result: Any = None
    console_errors: list[str] = field(default_factory=list)
    requested: list[str] = field(default_factory=list)
    screenshot: bytes = b""


class Browser:
    """One headless Chromium with a throw-away profile; use as a context manager."""

    def __init__(self, executable: str, window: tuple[int, int] = WINDOW) -> None:
        self.profile = tempfile.mkdtemp(prefix="rafnn-chromium-")
        command = [
            executable,
            *QUIET_FLAGS,
            *NETWORK_OFF_FLAGS,
            f"--user-data-dir={self.profile}",
            "--remote-debugging-port=0",
            f"--window-size={window[0]},{window[1]}",
            "about:blank",
        ]
        self.process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        self.port = self._wait_for_port()
        self.socket = self._connect_page()
        self.next_id = 0
        self.events: list[dict[str, Any]] = []

    def _wait_for_port(self, timeout: float = 30.0) -> int:
        marker = Path(self.profile) / "DevToolsActivePort"
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"chromium exited with code {self.process.returncode}")
            if marker.is_file():
                lines = marker.read_text().split()
                if lines:
                    return int(lines[0])
            time.sleep(0.05)
        raise TimeoutError("chromium did not open its DevTools port")

    def _connect_page(self) -> WebSocket:
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline:
            connection = http.client.HTTPConnection("127.0.0.1", self.port, timeout=5)
            connection.request("GET", "/json/list")
            targets = json.loads(connection.getresponse().read())
            connection.close()
            pages = [t for t in targets if t.get("type") == "page"]
            if pages:
                url = pages[0]["webSocketDebuggerUrl"]
                return WebSocket("127.0.0.1", self.port, url.split(str(self.port), 1)[1])
            time.sleep(0.1)
        raise TimeoutError("no page target in chromium")

    def call(self, method: str, timeout: float = 60.0, **params: Any) -> dict[str, Any]:
        self.next_id += 1
        message_id = self.next_id
        self.socket.send(json.dumps({"id": message_id, "method": method, "params": params}))
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            message = json.loads(self.socket.receive())
            if message.get("id") == message_id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message.get("result", {})
            self.events.append(message)
        raise TimeoutError(method)

    def wait_for_event(self, method: str, timeout: float = 60.0) -> dict[str, Any]:
        for event in self.events:
            if event.get("method") == method:
                return event
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            message = json.loads(self.socket.receive())
            self.events.append(message)
            if message.get("method") == method:
                return message
        raise TimeoutError(method)

    def visit(self, url: str, script: str, full_page: bool = True) -> PageVisit:
        """Open ``url``, wait for ``load``, evaluate ``script`` (its JSON value), screenshot."""
        for domain in ("Page", "Runtime", "Log", "Network"):
            self.call(f"{domain}.enable")
        self.call("Page.navigate", url=url)
        self.wait_for_event("Page.loadEventFired")
        value = self.call("Runtime.evaluate", expression=script, returnByValue=True, awaitPromise=True)
        visit = PageVisit(result=value.get("result", {}).get("value"))
        if "exceptionDetails" in value:
            visit.console_errors.append(f"script: {value['exceptionDetails'].get('text')}")
        params: dict[str, Any] = {"format": "png"}
        if full_page:
            metrics = self.call("Page.getLayoutMetrics")
            size = metrics.get("cssContentSize") or metrics["contentSize"]
            params.update(
                captureBeyondViewport=True,
                clip={"x": 0, "y": 0, "width": size["width"], "height": size["height"], "scale": 1},
            )
        visit.screenshot = base64.b64decode(self.call("Page.captureScreenshot", **params)["data"])
        for event in self.events:
            method, data = event.get("method"), event.get("params", {})
            if method == "Network.requestWillBeSent":
                visit.requested.append(data["request"]["url"])
            elif method == "Runtime.exceptionThrown":
                visit.console_errors.append(str(data.get("exceptionDetails", {}).get("text")))
            elif method == "Runtime.consoleAPICalled" and data.get("type") in ("error", "assert"):
                visit.console_errors.append(" ".join(str(a.get("value", a.get("description"))) for a in data["args"]))
            elif method == "Log.entryAdded" and data.get("entry", {}).get("level") == "error":
                visit.console_errors.append(f"{data['entry'].get('text')} ({data['entry'].get('url', '')})")
        return visit

    def close(self) -> None:
        try:
            self.socket.close()
        finally:
            self.process.terminate()
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
            shutil.rmtree(self.profile, ignore_errors=True)

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


FIGURE_CHECK = """(() => {
  const figures = [...document.querySelectorAll('figure svg')].map(svg => {
    const box = svg.getBoundingClientRect();
    const drawn = [...svg.querySelectorAll('path, line, polyline, rect, circle')].filter(el => {
      try { const b = el.getBBox(); return (b.width > 0 || b.height > 0); } catch (e) { return false; }
    });
    return {id: svg.dataset.figure || '', width: box.width, height: box.height, drawn: drawn.length,
            paths: svg.querySelectorAll('path').length};
  });
  const resources = performance.getEntriesByType('resource').map(e => e.name);
  return {figures, resources, width: document.documentElement.scrollWidth, title: document.title};
})()"""


def main(arguments: list[str]) -> int:
    if len(arguments) != 2:
        print("usage: python tests/chromium.py PAGE.html SCREENSHOT.png", file=sys.stderr)
        return 2
    executable = find_chromium()
    if executable is None:
        print("no chromium found (set RAFNN_TEST_CHROMIUM)", file=sys.stderr)
        return 2
    with Browser(executable) as browser:
        visit = browser.visit(Path(arguments[0]).resolve().as_uri(), FIGURE_CHECK)
    Path(arguments[1]).write_bytes(visit.screenshot)
    print(
        json.dumps(
            {"figures": len(visit.result["figures"]), "errors": visit.console_errors, "requested": visit.requested},
            indent=1,
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
