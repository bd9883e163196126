"""A picture of a served page from headless Chromium, offline: every host but the page's own resolves to nothing, so
what renders needs no network. Chromium is driven through its DevTools protocol (the ``websockets`` client that
viser depends on): the page loads, the picture is taken once two captures in a row agree (the scene has arrived
and stopped changing), and the URLs the page requested are recorded."""

from __future__ import annotations

import base64
import json
import os
import shutil
import signal
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlparse

#: Chromium executables looked for on ``PATH``, in order
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
#: flags of a quiet, offline, software-rendered (SwiftShader WebGL) headless run
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--hide-scrollbars",
                  "--remote-debugging-port=0")

#: JavaScript that closes the notices of a viser page (Mantine notifications)
DISMISS_NOTIFICATIONS = ("document.querySelectorAll('.mantine-Notification-closeButton, "
                         "[class*=Notification] button').forEach(b => b.click())")


class BrowserError(RuntimeError):
    """Chromium is missing, failed, or gave no picture in time."""


@dataclass
class Screenshot:
    """What :func:`screenshot` produced.

    Attributes:
        path: the PNG file.
        page_requests: every URL the page requested (the document, scripts, fonts, images, websockets), in order;
            ``data:`` URLs (content inside the page) left out.
        seconds: wall time from Chromium's start to the picture [s].
    """

    path: Path
    page_requests: list
    seconds: float


def find_chromium() -> str | None:
    """The path of a Chromium (or Chrome) executable on ``PATH``, or None."""
    for name in CHROMIUM_NAMES:
        found = shutil.which(name)
        if found:
            return found
    return None


class _DevTools:
    """A minimal DevTools-protocol connection to one page: commands, and the events seen while waiting."""

    def __init__(self, ws_url: str):
        from websockets.sync.client import connect

        self.ws = connect(ws_url, max_size=None, open_timeout=30)
        self.next_id = 0
        self.events: list[dict] = []

    def call(self, method: str, timeout: float = 60.0, **params) -> dict:
        self.next_id += 1
        self.ws.send(json.dumps({"id": self.next_id, "method": method, "params": params}))
        end = time.monotonic() + timeout
        while True:
            msg = json.loads(self.ws.recv(timeout=max(0.01, end - time.monotonic())))
            if msg.get("id") == self.next_id:
                if "error" in msg:
                    raise BrowserError(f"DevTools {method}: {msg['error'].get('message')}")
                return msg.get("result", {})
            self.events.append(msg)

    def close(self) -> None:
        self.ws.close()


def _page_ws(profile: Path, proc: subprocess.Popen, timeout: float) -> str:
    """The DevTools websocket of the first page of the Chromium using ``profile``."""
    from urllib.request import urlopen

    port_file, end = profile / "DevToolsActivePort", time.monotonic() + timeout
    while not port_file.is_file() or len(port_file.read_text().split()) < 2:
        if proc.poll() is not None:
            raise BrowserError(f"Chromium exited at start (status {proc.returncode}): "
                               f"{(proc.stderr.read() if proc.stderr else '')[-500:]}")
        if time.monotonic() > end:
            raise BrowserError("Chromium did not start its DevTools endpoint")
        time.sleep(0.05)
    port = int(port_file.read_text().split()[0])
    while True:
        try:
            with urlopen(f"http://127.0.0.1:{port}/json/list", timeout=5) as r:
                pages = [t for t in json.load(r) if t.get("type") == "page"]
            if pages:
                return pages[0]["webSocketDebuggerUrl"]
        except OSError:
            pass
        if time.monotonic() > end:
            raise BrowserError("Chromium opened no page")
        time.sleep(0.1)


def screenshot(url: str, path, *, size: tuple[int, int] = (1024, 700), settle_s: float = 1.5,
               timeout_s: float = 90.0, chromium: str | None = None, script: str | None = None) -> Screenshot:
    """Load ``url`` in headless Chromium (WebGL through SwiftShader, no GPU) at ``size`` (width, height) and write
    a PNG to ``path`` once two captures ``settle_s`` apart are identical (viser's client redraws an idle scene
    once a second, so ``settle_s`` stays above 1 s). Only the page's host resolves: a page that
    needs a CDN renders without it, or not at all. Raises :class:`BrowserError` without Chromium, when it fails or
    when the page does not settle within ``timeout_s``. ``script``: JavaScript run in the page before each capture
    (:data:`DISMISS_NOTIFICATIONS` closes viser's notices, such as the one on software WebGL)."""
    exe = chromium or find_chromium()
    if exe is None:
        raise BrowserError(f"no Chromium on PATH (looked for {', '.join(CHROMIUM_NAMES)})")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    host = urlparse(url).hostname or "127.0.0.1"
    t0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="ifg-warp-chromium-") as profile:
        cmd = [exe, *CHROMIUM_FLAGS, f"--user-data-dir={profile}", f"--window-size={int(size[0])},{int(size[1])}",
               f"--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE {host}", "about:blank"]
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                start_new_session=True)
        try:
            dt = _DevTools(_page_ws(Path(profile), proc, timeout_s))
            try:
                dt.call("Network.enable")
                dt.call("Page.enable")
                dt.call("Emulation.setDeviceMetricsOverride", width=int(size[0]), height=int(size[1]),
                        deviceScaleFactor=1, mobile=False)
                dt.call("Page.navigate", url=url)
                last = None
                while True:
                    time.sleep(settle_s)
                    if script:
                        dt.call("Runtime.evaluate", expression=script)
                    png = base64.b64decode(dt.call("Page.captureScreenshot", format="png")["data"])
                    if png == last:
                        break
                    last = png
                    if time.monotonic() - t0 > timeout_s:
                        raise BrowserError(f"the page {url} did not settle within {timeout_s:g} s")
                requests = []
                for e in dt.events:
                    p = e.get("params", {})
                    u = (p.get("request") or {}).get("url") if e.get("method") == "Network.requestWillBeSent" \
                        else p.get("url") if e.get("method") == "Network.webSocketCreated" else None
                    if u and not u.startswith("data:") and u not in requests:
                        requests.append(u)
            finally:
                dt.close()
        except (OSError, TimeoutError) as e:
            raise BrowserError(f"Chromium on {url}: {e}") from e
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    tmp = path.with_name(path.stem + ".tmp" + path.suffix)
    tmp.write_bytes(png)
    os.replace(tmp, path)
    return Screenshot(path, requests, time.monotonic() - t0)
