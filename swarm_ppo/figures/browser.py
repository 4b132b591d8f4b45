"""The viewer in a real browser: a headless Chromium driven by Playwright (the `dev` extra), as the browser test
(tests/test_viewer.py) and `python -m swarm_ppo.bench viewer` open it. WebGL renders in software (SwiftShader), so
it runs with no GPU, as root, and makes no connection: every request but the file's own is refused."""

from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

# the compositor draws in software too, which halves the GPU process's work at load
CHROMIUM_ARGS = ["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--disable-gpu-compositing"]


def find_chromium() -> str | None:
    """$SWARM_CHROMIUM, else the Debian package's `chromium` (`apt-get install chromium`; .ci/run installs it)."""
    return os.environ.get("SWARM_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")


def launch(playwright, chromium: str):
    """A headless Chromium in a fresh temporary profile."""
    return playwright.chromium.launch(executable_path=chromium, headless=True, args=CHROMIUM_ARGS)


def open_viewer(browser, path: Path, timeout_ms: int = 60_000, scale: float = 1):
    """Load the viewer file from disk with every other request refused, on a screen of `scale` device pixels per
    CSS pixel. Returns the page, the requests made, the requests refused, the page's errors and the seconds from
    navigation until the viewer says it is ready (meshes built, step 0 drawn)."""
    page = browser.new_page(viewport={"width": 1400, "height": 800}, device_scale_factor=scale)
    requests, refused, errors = [], [], []

    def offline(route):
        if route.request.url.startswith("file:"):
            return route.continue_()
        refused.append(route.request.url)
        return route.abort()

    page.route("**/*", offline)
    page.on("request", lambda request: requests.append(request.url))
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    start = time.perf_counter()
    page.goto(Path(path).resolve().as_uri())
    page.wait_for_function("window.swarmViewer && swarmViewer.ready", timeout=timeout_ms)
    return page, requests, refused, errors, time.perf_counter() - start
