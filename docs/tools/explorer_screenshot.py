"""Screenshot of the explorer as a browser shows it: ``notebooks/explore.ipynb`` served by
voila (the notebook's outputs, live widgets, no code) and photographed by headless
Chromium through playwright. A maintainer's tool, not a dependency of ipcjax:

    pip install voila playwright && apt-get install chromium   # Debian's, /usr/bin/chromium
    python docs/tools/explorer_screenshot.py [--out docs/figures/explorer.png]

It waits until the notebook has run to its end (the second explorer's figures are there),
then photographs the first application (the first widget area of the page).
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

try:
    from playwright.sync_api import sync_playwright
except ImportError:
    sys.exit("explorer_screenshot: needs playwright and voila: pip install voila playwright")

ROOT = Path(__file__).resolve().parents[2]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python docs/tools/explorer_screenshot.py")
    ap.add_argument("--out", default=str(ROOT / "docs" / "figures" / "explorer.png"))
    ap.add_argument("--chromium", default="/usr/bin/chromium")
    ap.add_argument("--timeout", type=float, default=300.0, help="s to wait for the page")
    ap.add_argument(
        "--write", action="store_true", help="put the browser timing into benchmarks/RESULTS.md"
    )
    args = ap.parse_args(argv)
    if not Path(args.chromium).exists():
        ap.error(f"--chromium {args.chromium}: no such browser (apt-get install chromium)")
    if not Path(args.out).parent.is_dir():
        ap.error(f"--out {args.out}: no such folder")
    port = free_port()
    server = subprocess.Popen(
        [
            sys.executable, "-m", "voila", "--no-browser", f"--port={port}",
            "--Voila.ip=127.0.0.1", str(ROOT / "notebooks" / "explore.ipynb"),
        ],
        cwd=ROOT / "notebooks",
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )  # fmt: skip
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=args.chromium)
            page = browser.new_page(viewport={"width": 1280, "height": 2400})
            deadline = time.time() + args.timeout
            while True:
                try:
                    page.goto(f"http://127.0.0.1:{port}/", timeout=args.timeout * 1000)
                    break
                except Exception:
                    if time.time() > deadline:
                        raise
                    time.sleep(1.0)
            # Wait for the whole notebook: the second application's two figures (four
            # image widgets in all) come after the first one's timed moves.
            page.wait_for_function(
                "document.querySelectorAll('.widget-image').length >= 4",
                timeout=args.timeout * 1000,
            )
            time.sleep(5.0)  # let the last images decode and paint
            app = page.locator(".jupyter-widgets.widget-vbox").first
            app.screenshot(path=args.out)
            moved = move_in_browser(page, "k1", presses=5)
            browser.close()
    finally:
        server.terminate()
        server.wait(timeout=30)
    print(f"wrote {args.out}")
    text = (
        f"k1 moved by {moved['presses']} arrow-key presses in the browser "
        f"({moved['before']} -> {moved['after']}): the response image changed "
        f"{moved['response_s']:.2f} s and the strip {moved['strip_s']:.2f} s after the "
        f"last press (debounce 0.15 s / 0.6 s included)"
    )
    print(text)
    if args.write:
        sys.path.insert(0, str(ROOT / "benchmarks"))
        from _results import write_section

        body = (
            "`python docs/tools/explorer_screenshot.py --write`: notebooks/explore.ipynb "
            "served by voila, in headless Chromium (playwright), on this machine. " + text + "."
        )
        write_section(ROOT / "benchmarks" / "RESULTS.md", "Explorer in a browser", body)
    return 0


def move_in_browser(page, label: str, presses: int) -> dict:
    """Press the right-arrow key on the slider ``label``'s handle, as a hand at the
    keyboard does, and time how long until the two figures change in the page."""
    slider = page.locator(".widget-slider", has=page.locator("label", has_text=label)).first
    readout = slider.locator(".widget-readout")
    images = page.locator(".widget-image")  # the first application's strip, then response
    strip_before = images.nth(0).get_attribute("src")
    response_before = images.nth(1).get_attribute("src")
    before = readout.inner_text()
    handle = slider.locator(".noUi-handle")
    handle.focus()
    for _ in range(presses):
        handle.press("ArrowRight")
    start = time.perf_counter()
    times = {}
    while len(times) < 2 and time.perf_counter() - start < 60:
        if "response_s" not in times and images.nth(1).get_attribute("src") != response_before:
            times["response_s"] = time.perf_counter() - start
        if "strip_s" not in times and images.nth(0).get_attribute("src") != strip_before:
            times["strip_s"] = time.perf_counter() - start
        time.sleep(0.01)
    if len(times) < 2:
        raise SystemExit(f"moving {label} in the browser changed {sorted(times) or 'nothing'}")
    return {"presses": presses, "before": before, "after": readout.inner_text(), **times}


if __name__ == "__main__":
    sys.exit(main())
