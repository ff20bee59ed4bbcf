"""Headless Chromium driven through the DevTools protocol over a pipe (``--remote-debugging-pipe``:
no port, no websocket library): open a page, run JavaScript in it, click, move a slider, take a
screenshot, catch a download. The browser tests of the site, the viewer and the study use it.

Chromium is Debian's ``chromium`` package (``.ci/run`` installs it). Without it the tests skip,
except under CI (``CI=true``), where a missing browser fails them: a green CI must mean the
pages were looked at.
"""

from __future__ import annotations

import json
import os
import queue
import shutil
import subprocess
import threading
import time
from pathlib import Path
from typing import Any

import pytest

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
#: How the tests run Chromium: headless, no sandbox (root in CI), no GPU (SwiftShader draws WebGL), no network.
FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-extensions",
    "--disable-default-apps",
    "--disable-sync",
    "--no-first-run",
    "--mute-audio",
    "--hide-scrollbars",
)


def need_chromium() -> str:
    """The Chromium binary; skips the test without one, fails it under CI."""
    if CHROMIUM is None:
        msg = "Chromium is not installed (apt-get install -y chromium; .ci/run installs it as root)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI=true: {msg}", pytrace=False)
        pytest.skip(msg)
    return CHROMIUM


class Browser:
    """One headless Chromium; ``page(url)`` opens a tab. Use as a context manager."""

    def __init__(self, width: int = 1280, height: int = 900, downloads: Path | None = None):
        binary = need_chromium()
        to_child_r, self._to_child = os.pipe()
        self._from_child, from_child_w = os.pipe()
        cmd = " ".join(
            [
                binary,
                *FLAGS,
                f"--window-size={width},{height}",
                "--remote-debugging-pipe",
                f"--user-data-dir={Path(downloads or '/tmp') / '.chromium-profile'}",
                "about:blank",
            ]
        )
        self.proc = subprocess.Popen(
            ["bash", "-c", f"exec {cmd} 3<&{to_child_r} 4>&{from_child_w}"],
            pass_fds=(to_child_r, from_child_w),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        os.close(to_child_r)
        os.close(from_child_w)
        self._id = 0
        self._replies: dict[int, dict[str, Any]] = {}
        self.events: queue.Queue[dict[str, Any]] = queue.Queue()
        self._cond = threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()
        self.console: list[str] = []
        if downloads is not None:
            downloads.mkdir(parents=True, exist_ok=True)
            self.send("Browser.setDownloadBehavior", {"behavior": "allow", "downloadPath": str(downloads)})

    def _read(self) -> None:
        buf = b""
        while True:
            try:
                chunk = os.read(self._from_child, 1 << 16)
            except OSError:
                return
            if not chunk:
                return
            buf += chunk
            while b"\0" in buf:
                raw, buf = buf.split(b"\0", 1)
                msg = json.loads(raw)
                if "id" in msg:
                    with self._cond:
                        self._replies[msg["id"]] = msg
                        self._cond.notify_all()
                else:
                    if msg.get("method") == "Runtime.consoleAPICalled":
                        self.console.append(
                            " ".join(
                                str(a.get("value", a.get("description", ""))) for a in msg["params"].get("args", [])
                            )
                        )
                    elif msg.get("method") == "Runtime.exceptionThrown":
                        self.console.append("exception: " + json.dumps(msg["params"]["exceptionDetails"])[:500])
                    self.events.put(msg)

    def send(
        self, method: str, params: dict[str, Any] | None = None, session: str | None = None, timeout: float = 60.0
    ) -> dict[str, Any]:
        self._id += 1
        msg: dict[str, Any] = {"id": self._id, "method": method, "params": params or {}}
        if session:
            msg["sessionId"] = session
        os.write(self._to_child, json.dumps(msg).encode() + b"\0")
        end = time.monotonic() + timeout
        with self._cond:
            while self._id not in self._replies:
                left = end - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"Chromium did not answer {method} within {timeout} s")
                self._cond.wait(left)
            reply = self._replies.pop(self._id)
        if "error" in reply:
            raise RuntimeError(f"{method}: {reply['error']}")
        return reply.get("result", {})

    def page(self, url: str, width: int = 1280, height: int = 900) -> "Page":
        target = self.send("Target.createTarget", {"url": "about:blank"})["targetId"]
        session = self.send("Target.attachToTarget", {"targetId": target, "flatten": True})["sessionId"]
        page = Page(self, session)
        page.call("Page.enable")
        page.call("Runtime.enable")
        page.call(
            "Emulation.setDeviceMetricsOverride",
            {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": False},
        )
        page.goto(url)
        return page

    def close(self) -> None:
        try:
            self.send("Browser.close", timeout=10)
        except Exception:
            pass
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
        for fd in (self._to_child, self._from_child):
            try:
                os.close(fd)
            except OSError:
                pass

    def __enter__(self) -> "Browser":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Page:
    def __init__(self, browser: Browser, session: str):
        self.browser, self.session = browser, session

    def call(self, method: str, params: dict[str, Any] | None = None, timeout: float = 60.0) -> dict[str, Any]:
        return self.browser.send(method, params, self.session, timeout)

    def goto(self, url: str, timeout: float = 60.0) -> None:
        self.call("Page.navigate", {"url": url})
        self.wait("document.readyState === 'complete'", timeout)

    def js(self, expression: str, timeout: float = 60.0) -> Any:
        """The value of ``expression`` in the page (promises awaited); raises on a JavaScript error."""
        r = self.call(
            "Runtime.evaluate", {"expression": expression, "returnByValue": True, "awaitPromise": True}, timeout
        )
        if "exceptionDetails" in r:
            raise RuntimeError(f"JavaScript error in {expression[:80]!r}: {r['exceptionDetails']}")
        return r.get("result", {}).get("value")

    def wait(self, expression: str, timeout: float = 60.0) -> Any:
        end = time.monotonic() + timeout
        while True:
            try:
                v = self.js(expression)
            except RuntimeError:
                v = None
            if v:
                return v
            if time.monotonic() > end:
                raise TimeoutError(f"{expression!r} still false after {timeout} s")
            time.sleep(0.1)

    def screenshot(self, path: Path) -> Path:
        import base64

        data = self.call("Page.captureScreenshot", {"format": "png", "captureBeyondViewport": False})["data"]
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(base64.b64decode(data))
        return path

    def element_png(self, selector: str, path: Path) -> Path:
        """A screenshot of one element (by CSS selector), e.g. a canvas."""
        import base64

        box = self.js(
            f"(() => {{ const r = document.querySelector({json.dumps(selector)}).getBoundingClientRect();"
            " return [r.x + window.scrollX, r.y + window.scrollY, r.width, r.height]; })()"
        )
        data = self.call(
            "Page.captureScreenshot",
            {
                "format": "png",
                "captureBeyondViewport": True,
                "clip": {"x": box[0], "y": box[1], "width": box[2], "height": box[3], "scale": 1},
            },
        )["data"]
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(base64.b64decode(data))
        return path


def artefacts_dir() -> Path:
    """Where browser tests leave their screenshots ($TEXMORPH_TEST_ARTIFACTS, default .pytest_artifacts/)."""
    root = Path(__file__).resolve().parents[1]
    out = Path(os.environ.get("TEXMORPH_TEST_ARTIFACTS", root / ".pytest_artifacts"))
    out.mkdir(parents=True, exist_ok=True)
    return out
