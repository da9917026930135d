"""Fixtures of the browser twin tests (helpers.py has the cell and the page helpers)."""

from __future__ import annotations

from pathlib import Path

import pytest

from .helpers import CHROMIUM, CHROMIUM_ARGS, VIEWPORT, start_cell, stop_cell


@pytest.fixture
def cell(tmp_path):
    cell = start_cell(tmp_path)
    yield cell
    stop_cell(cell)


@pytest.fixture(scope="session")
def chromium():
    if not Path(CHROMIUM).exists():
        pytest.fail("Debian's chromium is missing: apt-get install -y chromium (make browser-deps "
                    "installs it when run as root)")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield browser
        browser.close()




@pytest.fixture
def browser(chromium):
    """A fresh browser context per test, closed with its pages afterwards: a page left open
    would go on reconnecting to a server that is gone and slow the next test's pages."""
    context = chromium.new_context(viewport=VIEWPORT)
    yield context
    context.close()
