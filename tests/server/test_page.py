"""The page as a person uses it, in a real headless Chromium (Debian's, driven by Playwright): it
draws a moving figure, answers the speed slider, a trial button and "add character", and logs no
errors. The model is `make demo`'s (trained here once, ~3 minutes; MOTIONMANIFOLD_PAGE_RUN names
a run folder to use instead). Screenshots go to $MOTIONMANIFOLD_ARTIFACTS/page (or the test's tmp).

Needs /usr/bin/chromium and web/node_modules (the README's install and .ci/run provide both);
without them the test is skipped, unless MOTIONMANIFOLD_REQUIRE_BROWSER=1 (as in CI) makes it fail.
"""

from __future__ import annotations

import io
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from motionmanifold.dynamics.config import NetworkConfig
from motionmanifold.dynamics.run import TrainOptions, train_run
from motionmanifold.evaluation.reproduce import profile
from motionmanifold.manifold.run import FitOptions, fit_run
from motionmanifold.server.app import DEFAULT_WEB, THREE

CHROMIUM = Path("/usr/bin/chromium")
# headless, no GPU: WebGL through SwiftShader; no background connections (this machine's network
# is closed, and refusals of them would be noise)
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--headless",
    "--use-angle=swiftshader-webgl",
    "--enable-unsafe-swiftshader",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


def _need_browser() -> None:
    missing = [str(p) for p in (CHROMIUM, DEFAULT_WEB / THREE) if not p.exists()]
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        missing.append("python playwright")
    if missing:
        why = f"needs {', '.join(missing)} (make installs them; .ci/run too)"
        if os.environ.get("MOTIONMANIFOLD_REQUIRE_BROWSER") == "1":
            pytest.fail(why)
        pytest.skip(why)


@pytest.fixture(scope="module")
def demo_run(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    given = os.environ.get("MOTIONMANIFOLD_PAGE_RUN")
    if given:
        return Path(given)
    _need_browser()
    out = tmp_path_factory.mktemp("demo_run")
    demo = profile("demo")
    fit_run(FitOptions(out=out, data=data_dir, gplvm=demo.gplvm, force=True))
    train_run(TrainOptions(run=out, network=NetworkConfig(), train=demo.train_for("tracking")))
    return out


@pytest.fixture
def artifacts(tmp_path: Path) -> Path:
    root = os.environ.get("MOTIONMANIFOLD_ARTIFACTS")
    folder = Path(root) / "page" if root else tmp_path
    folder.mkdir(parents=True, exist_ok=True)
    return folder


def _canvas(page: Any, path: Path) -> np.ndarray:
    png = page.locator("#view").screenshot(path=str(path))
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=np.int16)


def _wait(what: str, ok: Callable[[], bool], timeout: float) -> float:
    """Poll ``ok`` until it holds; the seconds it took (fails after ``timeout``)."""
    t0 = time.monotonic()
    while not ok():
        if time.monotonic() - t0 > timeout:
            pytest.fail(f"{what}: not within {timeout:g} s")
        time.sleep(0.05)
    return time.monotonic() - t0


def test_the_page_draws_and_answers_the_controls(live: Any, demo_run: Path, artifacts: Path) -> None:
    _need_browser()
    from playwright.sync_api import sync_playwright

    import motionmanifold as mm

    run = mm.load(demo_run)
    srv = live(web=DEFAULT_WEB, run=run)
    errors: list[str] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(srv.url)
            state = lambda: page.evaluate("window.mm")  # noqa: E731
            _wait("frames arrive", lambda: (state() or {}).get("frames", 0) > 30, 20)

            # a moving figure: the canvas changes between two screenshots
            a = _canvas(page, artifacts / "1_walking.png")
            time.sleep(0.5)
            b = _canvas(page, artifacts / "2_walking_later.png")
            changed = np.abs(a - b).sum(axis=2) > 30
            assert changed.mean() > 0.001, f"the canvas barely changed ({changed.mean():.4%} of pixels)"

            # the slider: the measured speed arrives within 0.1 m/s of it in <= 2 s
            _, hi = run.speed_range
            target = round(min(hi - 0.1, 1.6), 2)
            page.eval_on_selector(
                "#speed-slider",
                "(el, v) => { el.value = v; el.dispatchEvent(new Event('input', {bubbles: true})); }",
                str(target),
            )
            took = _wait(
                f"measured speed within 0.1 of {target}",
                lambda: abs(float(page.inner_text("#measured") or "nan") - target) <= 0.1,
                2.0,
            )
            print(f"measured speed within 0.1 m/s of {target} after {took:.2f} s")
            page.locator("#view").screenshot(path=str(artifacts / "3_faster.png"))
            assert page.inner_text("#commanded").startswith(f"{target:.2f}")

            # the keyboard: arrow down lowers the commanded speed by 0.05
            page.locator("body").click(position={"x": 5, "y": 5})
            page.keyboard.press("ArrowDown")
            _wait("arrow down", lambda: page.inner_text("#commanded").startswith(f"{target - 0.05:.2f}"), 2.0)

            # a trial button: the character follows that trial
            page.click("button[data-trial='07_04']")
            _wait("the trial button", lambda: "07_04" in page.inner_text("#following"), 2.0)

            # add a character: two in the scene, both drawn
            page.click("#add")
            _wait("a second character", lambda: state()["characters"] == 2, 3.0)
            time.sleep(0.5)
            page.screenshot(path=str(artifacts / "4_two_characters.png"))
            assert errors == [], errors
        finally:
            browser.close()
