"""Headless Chromium for the report: load the page, read its self-check, take a screenshot.

The page checks itself on load (``viewer.js``: images decoded, every 3-D view drawn, no script
error or ``console.error``) and writes the result into ``<pre id="selfcheck">``; here Chromium
renders the page with a virtual-time budget and prints the DOM, from which the result is read.
Chromium runs with the flags that keep it off the network (this project's machines have none).
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

from scl.core.errors import SclError

_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
)
_SELFCHECK = re.compile(r'<pre id="selfcheck">(.*?)</pre>', re.DOTALL)


class BrowserError(SclError):
    """Chromium is missing, failed, or the page did not check itself."""


def chromium() -> str | None:
    """The Chromium executable, or ``None`` when it is not installed."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        found = shutil.which(name)
        if found:
            return found
    return None


def _run(args: list[str], timeout_s: float) -> subprocess.CompletedProcess:
    exe = chromium()
    if exe is None:
        raise BrowserError("chromium is not installed (Debian: apt-get install chromium)")
    with tempfile.TemporaryDirectory() as profile:
        return subprocess.run(
            [exe, *_FLAGS, f"--user-data-dir={profile}", *args],
            capture_output=True,
            text=True,
            timeout=timeout_s,
        )


def check_page(page: Path, budget_ms: int = 8000, timeout_s: float = 120) -> dict:
    """The page's self-check: ``images``, ``broken`` (sources), ``views``, ``undrawn`` (ids)
    and ``errors`` (messages)."""
    done = _run(
        [f"--virtual-time-budget={budget_ms}", "--dump-dom", Path(page).resolve().as_uri()],
        timeout_s,
    )
    found = _SELFCHECK.search(done.stdout)
    if found is None or not found.group(1).strip():
        raise BrowserError(f"{page}: the page did not report its self-check (rc {done.returncode})")
    return json.loads(found.group(1))


def screenshot(
    page: Path, png: Path, width_px: int = 1400, height_px: int = 2400, budget_ms: int = 8000
) -> Path:
    """A PNG of the page as Chromium draws it, ``width_px`` × ``height_px``."""
    png = Path(png).resolve()
    done = _run(
        [
            f"--window-size={width_px},{height_px}",
            f"--virtual-time-budget={budget_ms}",
            f"--screenshot={png}",
            Path(page).resolve().as_uri(),
        ],
        120,
    )
    if not png.exists():
        raise BrowserError(f"{page}: no screenshot written (rc {done.returncode})")
    return png
