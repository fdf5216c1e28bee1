"""The page as a person uses it, in a real headless Chromium (Debian's, driven by Playwright): it
draws a moving figure, answers the speed slider, a trial button and "add character", and logs no
errors. The model is `make demo`'s (trained here once, ~3 minutes; MOTIONMANIFOLD_PAGE_RUN names
a run folder to use instead); it cannot turn or stop, so the page hides those controls. On a tiny
subject-16 run that turns (tests/conftest.py's turning_run) the turn buttons show and turn the
character. Screenshots go to $MOTIONMANIFOLD_ARTIFACTS/page (or the test's tmp).

Needs /usr/bin/chromium and web/node_modules (the README's install and .ci/run provide both);
without them the test is skipped, unless MOTIONMANIFOLD_REQUIRE_BROWSER=1 (as in CI) makes it fail.
"""

from __future__ import annotations

import io
import math
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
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


@contextmanager
def _browser_page(url: str) -> Iterator[tuple[Any, list[str]]]:
    """Chromium on the page at ``url``, and the console errors and page errors it logs."""
    from playwright.sync_api import sync_playwright

    errors: list[str] = []
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.on("console", lambda m: errors.append(m.text) if m.type == "error" else None)
            page.on("pageerror", lambda e: errors.append(str(e)))
            page.goto(url)
            yield page, errors
        finally:
            browser.close()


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
    import motionmanifold as mm

    run = mm.load(demo_run)
    srv = live(web=DEFAULT_WEB, run=run)
    with _browser_page(srv.url) as (page, errors):
        state = lambda: page.evaluate("window.mm")  # noqa: E731
        _wait("frames arrive", lambda: (state() or {}).get("frames", 0) > 30, 20)
        # subject 07 walks straight: no turning or stopping controls
        for hidden in ("#steer", "#turn-left", "#turn-right", "#stop", "#heading-input"):
            assert not page.is_visible(hidden), f"{hidden} is shown on a run that cannot turn or stop"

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


def test_the_turn_buttons_show_on_a_run_that_turns_and_turn(
    live: Any, turning_run: Path, artifacts: Path
) -> None:
    _need_browser()
    import motionmanifold as mm

    run = mm.load(turning_run)  # turns and veers, but no trial stops
    srv = live(web=DEFAULT_WEB, run=run)
    with _browser_page(srv.url) as (page, errors):
        state = lambda: page.evaluate("window.mm")  # noqa: E731
        _wait("frames arrive", lambda: (state() or {}).get("frames", 0) > 10, 20)
        for shown in ("#turn-left", "#turn-right", "#heading-input", "#heading-go"):
            assert page.is_visible(shown), f"{shown} is hidden on a run that turns"
        assert not page.is_visible("#stop"), "Stop is shown on a run that cannot stop"
        assert page.inner_text("#turn-left") == "⟲ 90° left"

        # walk straight first (the character starts in the middling trial, here the veer): a
        # speed command keeps the heading the character has, which the readout shows
        page.eval_on_selector(
            "#speed-slider",
            "(el) => { el.value = el.min; el.dispatchEvent(new Event('input', {bubbles: true})); }",
        )
        _wait("a speed command", lambda: page.inner_text("#following").startswith("speed="), 5.0)
        _wait("a commanded heading", lambda: page.inner_text("#heading-goal") != "—", 5.0)

        # the button: a 90-degree turn to the left, and the heading grows (+ is to the left)
        start = state()["last"]["heading"]
        page.click("#turn-left")
        _wait("the turn command", lambda: page.inner_text("#following").endswith("turn=90"), 5.0)
        goal = float(page.inner_text("#heading-goal").rstrip("°"))
        assert abs(_wrapped(goal - math.degrees(start) - 90)) < 10, (goal, math.degrees(start))
        _wait(
            "the heading turns 45 degrees to the left",
            lambda: math.degrees(state()["last"]["heading"] - start) > 45,
            10.0,
        )
        assert page.inner_text("#heading") != "—"
        page.locator("#view").screenshot(path=str(artifacts / "5_turned.png"))

        # the keyboard: arrow right turns 45 degrees to the right
        page.locator("body").click(position={"x": 5, "y": 5})
        page.keyboard.press("ArrowRight")
        _wait("arrow right", lambda: page.inner_text("#following").endswith("turn=-45"), 5.0)

        # an absolute heading from the input
        page.fill("#heading-input", "-30")
        page.click("#heading-go")
        _wait("the heading input", lambda: page.inner_text("#following").endswith("heading=-30"), 5.0)
        assert page.inner_text("#heading-goal") == "-30°"
        assert errors == [], errors


def _wrapped(degrees: float) -> float:
    return (degrees + 180.0) % 360.0 - 180.0
