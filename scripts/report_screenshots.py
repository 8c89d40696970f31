"""Screenshots of a demo report in headless Chromium, for docs/figures/.

Checks the page first (images decoded, 3-D views drawn, no script error) and refuses to take
pictures of a broken page.

Usage::

    .venv/bin/scl demo --out scl-demo
    .venv/bin/python scripts/report_screenshots.py scl-demo/index.html docs/figures
"""

from __future__ import annotations

import sys
from pathlib import Path

from PIL import Image

from scl.report.browser import check_page, screenshot

#: (file name, page height in px) at 1400 px wide
SHOTS = (("report-top.png", 2200), ("report-full.png", 7000))


def main(page: Path, folder: Path) -> int:
    check = check_page(page)
    print(check)
    if check["broken"] or check["undrawn"] or check["errors"]:
        print(f"{page}: the page does not check itself clean; no screenshots", file=sys.stderr)
        return 1
    for name, height_px in SHOTS:
        raw = screenshot(page, folder / f".{name}", 1400, height_px)
        image = Image.open(raw).convert("RGB")
        image.quantize(colors=256, method=Image.Quantize.MEDIANCUT).save(
            folder / name, optimize=True
        )
        raw.unlink()
        print(f"{folder / name}: {(folder / name).stat().st_size} bytes")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(Path(sys.argv[1]), Path(sys.argv[2])))
