"""``beamslc serve`` end to end in a real headless browser (Debian's chromium, driven by
Playwright): the page loads and shows a render, a slider moves and the image changes, an
error typed into the editor shows its diagnostic at its line, the fix renders again.

``BEAMSL_SERVE_SCREENSHOT=docs/images/serve.png`` also saves a screenshot of the page
(with the error on show) there."""
from __future__ import annotations

import asyncio
import base64
import os
import shutil
import threading
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

import numpy as np
import pytest

from beamsl.base.images import read_image
from beamsl.io.serve import Session, create_app

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="needs Debian's chromium on PATH "
                                "(apt-get install chromium); CI installs it")
ROOT = Path(__file__).resolve().parent.parent
BROKEN_LINE = 17  # `fb = noise(...)` in figure5's stylised.bsl


@contextmanager
def running(session: Session) -> Iterator[str]:
    """The page's server on a free localhost port in a thread; yields its URL."""
    from aiohttp import web
    loop = asyncio.new_event_loop()
    started = threading.Event()
    box: dict[str, object] = {}

    async def start() -> None:
        runner = web.AppRunner(create_app(session))
        await runner.setup()
        site = web.TCPSite(runner, "127.0.0.1", 0)
        await site.start()
        box["runner"], box["port"] = runner, runner.addresses[0][1]
        started.set()

    thread = threading.Thread(target=lambda: (loop.run_until_complete(start()),
                                              loop.run_forever()), daemon=True)
    thread.start()
    assert started.wait(30)
    try:
        yield f"http://127.0.0.1:{box['port']}/"
    finally:
        runner: web.AppRunner = box["runner"]  # type: ignore[assignment]
        asyncio.run_coroutine_threadsafe(runner.cleanup(), loop).result(30)
        loop.call_soon_threadsafe(loop.stop)
        thread.join(30)


def shown_image(page, tmp: Path) -> np.ndarray:
    """The pixels of the image the page shows (drawn on a canvas, decoded by OpenImageIO)."""
    data = page.evaluate("""() => {
        const img = document.getElementById('render');
        const c = document.createElement('canvas');
        c.width = img.naturalWidth; c.height = img.naturalHeight;
        c.getContext('2d').drawImage(img, 0, 0);
        return c.toDataURL('image/png').split(',')[1]; }""")
    f = tmp / f"shown{len(list(tmp.iterdir()))}.png"
    f.write_bytes(base64.b64decode(data))
    return read_image(f)[..., :3]


def wait_full_image(page, after: int) -> int:
    """Wait for a full-size image newer than image number ``after``; its number."""
    # a function, not an expression: the page's CSP forbids evaluating strings
    page.wait_for_function("n => window.beamslPage.images > n && "
                           "window.beamslPage.last.level === 'full'", arg=after,
                           timeout=30_000)
    return page.evaluate("window.beamslPage.images")


def test_slider_error_and_fix_in_a_browser(tmp_path: Path) -> None:
    from playwright.sync_api import sync_playwright
    d = tmp_path / "scene"
    shutil.copytree(ROOT / "examples" / "figure5", d)
    shot = os.environ.get("BEAMSL_SERVE_SCREENSHOT")
    size = (640, 360) if shot else (320, 180)  # the screenshot at the scene's own size
    session = Session(d / "scene.json", size=size)
    errors: list[str] = []
    with running(session) as url, sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=["--no-sandbox"],
                                     headless=True)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 820})
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.goto(url)
            n = wait_full_image(page, 0)
            assert page.locator("#render").evaluate("e => e.naturalWidth") == size[0]
            before = shown_image(page, tmp_path)
            assert before.max() > 0

            slider = page.locator('input[type=range][data-param="gain"]')
            assert slider.get_attribute("max") == "20"
            slider.focus()
            page.keyboard.press("End")  # gain 6 -> 20, as a user's keyboard would
            n = wait_full_image(page, n)
            after = shown_image(page, tmp_path)
            assert after.mean() > 1.5 * before.mean()
            assert session.params["gain"] == 20 and session.builds == 1  # no rebuild
            assert page.locator("#param-gain input[type=number]").input_value() == "20"

            editor = page.locator("#source")
            at = editor.input_value().index("fb = noise(v") + len("fb = noise")
            editor.evaluate(f"e => {{ e.focus(); e.setSelectionRange({at}, {at}); }}")
            page.keyboard.press("Backspace")  # noise( -> nois(
            diag = page.locator("#diagnostics pre.error").first
            diag.wait_for(timeout=30_000)
            assert f"stylised.bsl:{BROKEN_LINE}:10: error[E101]: unknown function 'nois'" \
                in diag.inner_text()
            gutter = page.locator(f'#gutter div[data-line="{BROKEN_LINE}"]')
            assert gutter.get_attribute("class") == "error"
            assert "nois" in page.locator("#backdrop div.error span.mark").inner_text()
            assert "nois(v" in editor.input_value()  # the text is kept
            assert page.locator("#render").get_attribute("src").startswith("blob:")
            if shot:
                page.screenshot(path=shot)

            page.keyboard.type("e")  # the fix
            page.locator("#diagnostics .none").wait_for(timeout=30_000)
            assert page.locator("#gutter div.error").count() == 0
            n = wait_full_image(page, n)
            fixed = shown_image(page, tmp_path)
            assert np.abs(fixed - after).max() < 1e-6  # the same shader again
            assert session.source_ok and session.compiles == 3
        finally:
            browser.close()
    assert not errors, errors
