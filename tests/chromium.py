"""Headless Chromium driven over its DevTools protocol, for the tests of the replay page.

Debian's ``chromium`` is started with a fresh profile, no network services
and ``--remote-debugging-port=0``; the port it picks is read from the
profile's ``DevToolsActivePort`` file.  One page is attached through the
browser's endpoint (``Target.attachToTarget`` with a flat session), so the
console, exceptions, log entries and network requests are recorded from
before the page starts loading.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import websocket

CHROMIUM = "/usr/bin/chromium"
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--remote-debugging-address=127.0.0.1",
    "--remote-debugging-port=0",
)


def chromium_path() -> str | None:
    """Debian's chromium, or the one on PATH, or None."""
    if os.access(CHROMIUM, os.X_OK):
        return CHROMIUM
    return shutil.which("chromium")


class Browser:
    """One headless Chromium with one attached page; use as a context manager."""

    def __init__(self, executable: str, width: int = 1300, height: int = 900, timeout: float = 30.0) -> None:
        self.timeout = timeout
        self.folder = Path(tempfile.mkdtemp(prefix="biped_slide_chromium_"))
        profile = self.folder / "profile"
        self._stderr = open(self.folder / "stderr.log", "wb")  # closed in close()
        self.process = subprocess.Popen(
            [executable, *FLAGS, f"--user-data-dir={profile}", f"--window-size={width},{height}", "about:blank"],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=self._stderr,
            start_new_session=True,  # its own process group, so close() can end every process it started
        )
        self.events: list[dict] = []
        self._id = 0
        self.ws: websocket.WebSocket | None = None
        try:
            port, path = self._endpoint(profile / "DevToolsActivePort")
            self.ws = websocket.create_connection(
                f"ws://127.0.0.1:{port}{path}", timeout=timeout, suppress_origin=True, http_no_proxy=["127.0.0.1"]
            )
            target = self.call("Target.createTarget", url="about:blank")["targetId"]
            self.session = self.call("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
            metrics = {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False}
            self.page("Emulation.setDeviceMetricsOverride", **metrics)
            for domain in ("Runtime", "Log", "Page", "Network"):
                self.page(f"{domain}.enable")
        except BaseException:
            self.close()
            raise

    def _endpoint(self, port_file: Path) -> tuple[int, str]:
        end = time.monotonic() + self.timeout
        while time.monotonic() < end:
            if self.process.poll() is not None:
                status = self.process.returncode
                raise RuntimeError(f"chromium exited with status {status}: {self.stderr_text()[-2000:]}")
            if port_file.is_file():
                lines = port_file.read_text().split()
                if len(lines) >= 2:
                    return int(lines[0]), lines[1]
            time.sleep(0.05)
        raise TimeoutError(f"chromium wrote no {port_file.name} within {self.timeout} s")

    def stderr_text(self) -> str:
        self._stderr.flush()
        return (self.folder / "stderr.log").read_text(errors="replace")

    # ------------------------------------------------------------- protocol
    def _receive(self) -> dict:
        message = json.loads(self.ws.recv())
        if "id" not in message:
            self.events.append(message)
        return message

    def call(self, method: str, session: str | None = None, **params: Any) -> dict:
        """Send a command (to the browser, or to a session) and return its result."""
        self._id += 1
        request: dict[str, Any] = {"id": self._id, "method": method, "params": params}
        if session is not None:
            request["sessionId"] = session
        self.ws.send(json.dumps(request))
        end = time.monotonic() + self.timeout
        while time.monotonic() < end:
            message = self._receive()
            if message.get("id") == self._id:
                if "error" in message:
                    raise RuntimeError(f"{method}: {message['error']}")
                return message.get("result", {})
        raise TimeoutError(f"{method}: no reply within {self.timeout} s")

    def page(self, method: str, **params: Any) -> dict:
        """A command to the attached page."""
        return self.call(method, session=self.session, **params)

    def wait_for(self, method: str) -> dict:
        """The first event ``method`` (already received or still to come)."""
        end = time.monotonic() + self.timeout
        while True:
            for event in self.events:
                if event.get("method") == method:
                    return event
            if time.monotonic() > end:
                raise TimeoutError(f"no {method} within {self.timeout} s")
            self._receive()

    def evaluate(self, expression: str) -> Any:
        """The value of a JavaScript expression in the page (an exception raises)."""
        result = self.page("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in result:
            raise RuntimeError(f"{expression}: {result['exceptionDetails']}")
        return result["result"].get("value")

    def open(self, url: str) -> None:
        """Navigate the page to ``url`` and wait for its load event."""
        self.page("Page.navigate", url=url)
        self.wait_for("Page.loadEventFired")

    def screenshot(self, path: Path) -> Path:
        """The page's viewport as a PNG file."""
        data = self.page("Page.captureScreenshot", format="png")["data"]
        path.write_bytes(base64.b64decode(data))
        return path

    # ------------------------------------------------------------- findings
    def errors(self) -> list[str]:
        """Console errors and assertions, uncaught exceptions and error log entries, as text."""
        found = []
        for event in self.events:
            method, params = event.get("method"), event.get("params", {})
            if method == "Runtime.consoleAPICalled" and params.get("type") in ("error", "assert"):
                found.append("console: " + " ".join(str(a.get("value", a.get("description"))) for a in params["args"]))
            elif method == "Runtime.exceptionThrown":
                details = params.get("exceptionDetails", {})
                found.append("exception: " + str(details.get("exception", {}).get("description", details.get("text"))))
            elif method == "Log.entryAdded" and params.get("entry", {}).get("level") == "error":
                found.append("log: " + params["entry"].get("text", ""))
        return found

    def requests(self) -> list[str]:
        """URLs the page requested."""
        return [e["params"]["request"]["url"] for e in self.events if e.get("method") == "Network.requestWillBeSent"]

    def close(self) -> None:
        if self.ws is not None:
            try:
                self.call("Browser.close")
            except Exception:  # the browser may close the socket before replying
                pass
            self.ws.close()
            self.ws = None
        if self.process.poll() is None:
            self.process.terminate()
        try:
            self.process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(self.process.pid, signal.SIGKILL)
            self.process.wait()
        self._stderr.close()
        shutil.rmtree(self.folder, ignore_errors=True)

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
