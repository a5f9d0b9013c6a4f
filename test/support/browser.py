"""Headless Debian Chromium for the browser tests (selenium + /usr/bin/chromium, chromedriver).

`chrome(tmp_path)` returns a WebDriver, or skips LOUDLY when chromium or chromedriver is absent
(tools/install_system_packages.sh installs them; `make test` runs it). Never downloads a browser."""
from __future__ import annotations

import os
import pathlib
import shutil
import warnings

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]

CHROMIUM_FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--disable-dev-shm-usage", "--window-size=1400,1500"]


def chromium_paths():
    browser = shutil.which("chromium") or ("/usr/bin/chromium" if shutil.os.path.exists("/usr/bin/chromium") else None)
    driver = shutil.which("chromedriver") or ("/usr/bin/chromedriver" if shutil.os.path.exists("/usr/bin/chromedriver") else None)
    return browser, driver


def chrome(profile_dir):
    """A fresh headless Chromium (profile in `profile_dir`); skip loudly without Debian's chromium."""
    browser, driver = chromium_paths()
    if not browser or not driver:
        msg = ("BROWSER TESTS SKIPPED: Debian's chromium and chromium-driver are not installed "
               "(run tools/install_system_packages.sh, which `make test` does)")
        warnings.warn(msg)
        print("\n" + "!" * 20 + " " + msg + " " + "!" * 20)
        pytest.skip(msg)
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    opts = webdriver.ChromeOptions()
    opts.binary_location = browser
    for flag in CHROMIUM_FLAGS:
        opts.add_argument(flag)
    opts.add_argument(f"--user-data-dir={profile_dir}")
    return webdriver.Chrome(service=Service(executable_path=driver), options=opts)


def save_screenshot(driver, path: pathlib.Path, docs_name: str | None = None) -> pathlib.Path:
    """Save a PNG of the page at `path`; with HEXO_UPDATE_DOCS_IMG=1 also a small copy in docs/img/."""
    driver.save_screenshot(str(path))
    assert path.stat().st_size > 10_000, f"screenshot {path} is suspiciously small"
    if docs_name and os.environ.get("HEXO_UPDATE_DOCS_IMG") == "1":
        from PIL import Image
        img = Image.open(path).convert("RGB")
        img = img.resize((img.width * 2 // 3, img.height * 2 // 3), Image.LANCZOS)
        out = REPO / "docs" / "img" / docs_name
        out.parent.mkdir(parents=True, exist_ok=True)
        img.quantize(colors=96, method=Image.Quantize.MEDIANCUT).save(out, optimize=True)
    return path
