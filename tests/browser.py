"""Headless Chromium screenshots of our HTML views, offline (for the browser tests).

Debian's ``chromium`` package (``apt-get install -y chromium``; ``.ci/run`` installs it when
missing). The browser runs with a fresh profile, no background networking, and every host
name unresolvable plus a dead proxy, so a page that needs the network renders blank.
"""

from __future__ import annotations

import colorsys
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         # offline: no name resolves, and any connection goes to a closed local port
         "--host-resolver-rules=MAP * ~NOTFOUND", "--proxy-server=127.0.0.1:9",
         "--proxy-bypass-list=<-loopback>")


def chromium() -> str:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        raise RuntimeError("the browser tests need Debian's chromium: apt-get install -y "
                           "chromium")
    return exe


def screenshot(html: Path, png: Path, size=(1000, 750), budget_ms: int = 1500,
               timeout: float = 60.0) -> np.ndarray:
    """Render ``html`` from disk and return the screenshot as (h, w, 3) float RGB in 0..1."""
    import matplotlib.image as mpimg

    with tempfile.TemporaryDirectory(prefix="tacter_chromium_") as prof:
        cmd = [chromium(), *FLAGS, f"--user-data-dir={prof}",
               f"--window-size={size[0]},{size[1]}", f"--virtual-time-budget={budget_ms}",
               f"--screenshot={png}", Path(html).resolve().as_uri()]
        subprocess.run(cmd, check=True, capture_output=True, timeout=timeout)
    return np.asarray(mpimg.imread(png), float)[..., :3]


def colour_pixels(img: np.ndarray, color: str, hue_tol: float = 12.0,
                  min_sat: float = 0.25) -> int:
    """Pixels whose hue is within ``hue_tol`` degrees of ``color``'s (any shading) and whose
    saturation is at least ``min_sat`` (so white and grey never count)."""
    c = color.lstrip("#")
    h0, _, _ = colorsys.rgb_to_hsv(*(int(c[k:k + 2], 16) / 255 for k in (0, 2, 4)))
    mx, mn = img.max(-1), img.min(-1)
    sat = np.where(mx > 0, (mx - mn) / np.maximum(mx, 1e-9), 0)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    d = np.maximum(mx - mn, 1e-9)
    h = np.where(mx == r, ((g - b) / d) % 6, np.where(mx == g, (b - r) / d + 2, (r - g) / d + 4))
    dh = np.abs(h * 60 - h0 * 360)
    dh = np.minimum(dh, 360 - dh)
    return int(np.sum((dh <= hue_tol) & (sat >= min_sat) & (mx > 0.15)))


def non_background(img: np.ndarray, bg=(1.0, 1.0, 1.0), tol: float = 0.04) -> float:
    """Fraction of pixels that differ from the background colour."""
    return float(np.mean(np.abs(img - np.asarray(bg)).max(-1) > tol))


def network_references(html_text: str) -> list[str]:
    """Tags that would load a resource from the network (``<script src>``, ``<link href>``,
    ``<img src>``, ``<iframe src>`` with http, https or // sources). Hyperlinks (``<a>``)
    and URLs inside script text are not loads."""
    import re

    return re.findall(r"""<(?:script|link|img|iframe)\b[^>]*?(?:src|href)\s*=\s*["']"""
                      r"""(?:https?:)?//[^"']+""", html_text, flags=re.IGNORECASE)
