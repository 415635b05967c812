"""Headless Chromium for tests, benchmarks and screenshots (Playwright, the system's browser).

Playwright never downloads a browser here: :func:`find_chromium` looks for the system's
Chromium (Debian's ``chromium`` package, ``$HUMIM_CHROMIUM`` to override) and :data:`CHROMIUM_ARGS`
are the flags that give WebGL 2 on software rendering (SwiftShader) without a GPU or display.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Any

#: Flags giving working WebGL on software rendering; Playwright adds its own temporary profile.
CHROMIUM_ARGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
)


def find_chromium() -> str | None:
    """Path of a system Chromium (``$HUMIM_CHROMIUM``, /usr/bin/chromium, chromium-browser), or None."""
    env = os.environ.get("HUMIM_CHROMIUM")
    if env and Path(env).is_file():
        return env
    for name in ("/usr/bin/chromium", "chromium", "chromium-browser", "google-chrome"):
        p = shutil.which(name) if not name.startswith("/") else (name if Path(name).is_file() else None)
        if p:
            return p
    return None


def launch(playwright: Any, executable: str | None = None) -> Any:
    """Launch the system Chromium headless through a Playwright instance (``sync_playwright().start()``)."""
    exe = executable or find_chromium()
    if exe is None:
        raise RuntimeError("no Chromium found (apt-get install chromium, or set HUMIM_CHROMIUM)")
    return playwright.chromium.launch(executable_path=exe, args=list(CHROMIUM_ARGS), headless=True)


def wait_displayed(page: Any, n: int = 1, timeout_ms: float = 15000, what: str = "the scene") -> None:
    """Wait until the humim page has shown at least ``n`` updates (clear message on timeout)."""
    try:
        page.wait_for_function(f"window.humim && window.humim.displayed >= {int(n)}", timeout=timeout_ms)
    except Exception as e:  # playwright's TimeoutError
        state = page.evaluate(
            "window.humim ? JSON.stringify({connected: humim.connected, displayed: "
            "humim.displayed, messages: humim.messages}) : 'no humim object'"
        )
        raise TimeoutError(f"{what} not displayed within {timeout_ms / 1000:.0f} s (page state: {state})") from e
