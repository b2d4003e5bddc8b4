"""A small W3C WebDriver client for headless Chromium (Debian's chromium + chromium-driver).

Only what the served-TUI test needs: a session with the flags headless Chromium needs as
root, a script run before the page's own (to keep what the terminal receives), page
scripts, key input and screenshots. No third-party client: chromedriver speaks JSON over
HTTP on loopback.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import socket
import subprocess
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

CHROMIUM = ("chromium", "chromium-browser", "google-chrome")
DRIVER = ("chromedriver",)

#: Keys the WebDriver protocol encodes as private-use characters.
ENTER = "\ue007"
ARROW_DOWN = "\ue015"


def find(names: tuple[str, ...]) -> str | None:
    """The first of ``names`` on PATH (or in /usr/bin), or ``None``."""
    for name in names:
        found = shutil.which(name) or shutil.which(name, path="/usr/bin:/usr/lib/chromium")
        if found:
            return found
    return None


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


class Browser:
    """One headless Chromium session driven through chromedriver.

    Parameters
    ----------
    chromium, driver
        Paths of the browser and of chromedriver.
    profile
        A fresh folder for the browser's profile.
    size
        Window size in CSS pixels ``(width, height)``.
    """

    def __init__(
        self, chromium: str, driver: str, profile: Path, size: tuple[int, int] = (1000, 700)
    ) -> None:
        self.port = free_port()
        self.driver = subprocess.Popen(
            [driver, f"--port={self.port}", "--allowed-ips=127.0.0.1"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        self.base = f"http://127.0.0.1:{self.port}"
        deadline = time.monotonic() + 30
        while True:
            try:
                if self._call("GET", "/status")["ready"]:
                    break
            except (urllib.error.URLError, ConnectionError):
                pass
            if time.monotonic() > deadline:
                self.driver.kill()
                raise RuntimeError("chromedriver did not start")
            time.sleep(0.1)
        arguments = [
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--disable-dev-shm-usage",
            f"--user-data-dir={profile}",
            f"--window-size={size[0]},{size[1]}",
        ]
        capabilities = {
            "browserName": "chrome",
            "goog:chromeOptions": {"binary": chromium, "args": arguments},
        }
        try:
            answer = self._call("POST", "/session", {"capabilities": {"alwaysMatch": capabilities}})
        except Exception:
            self.driver.kill()
            raise
        self.session = f"/session/{answer['sessionId']}"

    def _call(self, method: str, path: str, body: dict[str, Any] | None = None) -> Any:
        data = None if body is None else json.dumps(body).encode()
        request = urllib.request.Request(
            self.base + path, data=data, method=method, headers={"Content-Type": "application/json"}
        )
        try:
            with urllib.request.urlopen(request, timeout=60) as response:
                return json.loads(response.read() or b"{}").get("value")
        except urllib.error.HTTPError as exc:
            detail = json.loads(exc.read() or b"{}").get("value", {})
            raise RuntimeError(f"webdriver {method} {path}: {detail.get('message', exc)}") from None

    def before_page_scripts(self, source: str) -> None:
        """Run ``source`` in every new document before the page's own scripts."""
        self._call(
            "POST",
            f"{self.session}/goog/cdp/execute",
            {"cmd": "Page.addScriptToEvaluateOnNewDocument", "params": {"source": source}},
        )

    def open(self, url: str) -> None:
        """Load ``url``."""
        self._call("POST", f"{self.session}/url", {"url": url})

    def run(self, script: str, *args: Any) -> Any:
        """Run ``script`` (a function body) in the page; return its value."""
        return self._call("POST", f"{self.session}/execute/sync", {"script": script, "args": args})

    def type_into(self, css: str, text: str) -> None:
        """Send ``text`` as key strokes to the element ``css`` matches."""
        found = self._call(
            "POST", f"{self.session}/element", {"using": "css selector", "value": css}
        )
        element = next(iter(found.values()))
        self._call("POST", f"{self.session}/element/{element}/value", {"text": text})

    def screenshot(self, path: Path) -> None:
        """Save the page as a PNG."""
        path.write_bytes(base64.b64decode(self._call("GET", f"{self.session}/screenshot")))

    def close(self) -> None:
        """End the session and chromedriver."""
        try:
            self._call("DELETE", self.session)
        except Exception:  # the browser may already be gone
            pass
        self.driver.terminate()
        try:
            self.driver.wait(10)
        except subprocess.TimeoutExpired:
            self.driver.kill()


#: Keeps, in ``window.pmtTerminal``, the text the terminal in the page receives: the
#: served app's output, escape sequences and all, decoded as the page decodes it.
KEEP_TERMINAL_OUTPUT = """
(() => {
  const Native = window.WebSocket;
  const decoder = new TextDecoder();
  window.pmtTerminal = [];
  function Kept(url, protocols) {
    const socket = protocols === undefined ? new Native(url) : new Native(url, protocols);
    socket.addEventListener("message", (event) => {
      if (typeof event.data !== "string") {
        window.pmtTerminal.push(decoder.decode(new Uint8Array(event.data), {stream: true}));
      }
    });
    return socket;
  }
  Kept.prototype = Native.prototype;
  for (const name of ["CONNECTING", "OPEN", "CLOSING", "CLOSED"]) { Kept[name] = Native[name]; }
  window.WebSocket = Kept;
})();
"""


def chromium_required() -> bool:
    """Whether the test should insist on Chromium (CI sets PMT_LAB_REQUIRE_CHROMIUM=1)."""
    return os.environ.get("PMT_LAB_REQUIRE_CHROMIUM") == "1"
