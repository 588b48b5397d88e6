"""Real-browser check: the meshcat replay draws the robot in headless Chromium (Debian's `chromium`).

Run with ``pytest -m browser tests/test_browser.py``; skipped when chromium is not installed
(``apt-get install -y chromium``). Both the live server started by an example and the
self-contained HTML file (file:// URL) are screenshot; the robot's orange URDF material
must cover a visible part of the 3-D pane, and a page whose scene is emptied must not.
"""
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.browser

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
needs_chromium = pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed "
                                    "(apt-get install -y chromium)")
EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def screenshot(url: str, out: Path, budget_ms: int = 4000) -> np.ndarray:
    """A 800×600 headless screenshot of ``url`` as an (H, W, 3) float array in [0, 1]."""
    import matplotlib.image as mpimg

    profile = out.parent / f"profile-{out.stem}"
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={profile}", f"--screenshot={out}", "--window-size=800,600",
           f"--virtual-time-budget={budget_ms}", "--hide-scrollbars", url]
    subprocess.run(cmd, capture_output=True, timeout=120, check=False)
    assert out.is_file(), f"chromium wrote no screenshot for {url}"
    return mpimg.imread(out)[..., :3]


def orange_fraction(img: np.ndarray, pane: float = 1.0) -> float:
    """Share of the 3-D pane (the left ``pane`` of the page) in the URDF's orange (0.95, 0.55, 0.15).

    The meshcat background is a blue gradient (r < g < b) and the grid is grey, so
    a pixel with r ≫ g ≫ b is the robot's orange link/carriage.
    """
    pane = img[:, : int(pane * img.shape[1])]
    r, g, b = pane[..., 0], pane[..., 1], pane[..., 2]
    mask = (r > 0.55) & (r - g > 0.15) & (g - b > 0.12)
    return float(mask.mean())


@needs_chromium
def test_static_html_draws_the_robot(tmp_path):
    from adaptive_rb import visualize
    from adaptive_rb.experiments import prepare, run_controller

    preset = prepare("xy_table", duration=1.0)
    res = run_controller(preset, "robust_adaptive").result
    page = visualize.export_html(res, preset.build_robot(), tmp_path / "xy.html")
    img = screenshot(page.resolve().as_uri(), tmp_path / "xy.png")
    drawn = orange_fraction(img, pane=0.6)  # the HTML puts the plots in the right 40 %
    # an empty scene in the same page: the measure must tell the two apart
    empty = tmp_path / "empty.html"
    text = page.read_text()
    empty.write_text(re.sub(r'(id="meshcat-commands">).*?(</script>)', r"\1[]\2", text, count=1, flags=re.S))
    blank = orange_fraction(screenshot(empty.resolve().as_uri(), tmp_path / "empty.png"), pane=0.6)
    assert blank < 1e-4, f"orange in a page without a robot: {blank:.2e}"
    assert drawn > 1e-3, f"the robot covers only {drawn:.2e} of the 3-D pane"


@needs_chromium
def test_live_meshcat_from_example_draws_the_robot(tmp_path):
    proc = subprocess.Popen([sys.executable, "-u", str(EXAMPLES / "two_link_arm.py"), "--duration", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, start_new_session=True)
    try:
        url, deadline = None, time.monotonic() + 120
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line and proc.poll() is not None:
                break
            m = re.match(r"meshcat: (\S+)", line)
            url = m.group(1) if m else None
        assert url, "the example printed no meshcat URL"
        img = screenshot(url, tmp_path / "live.png")
        drawn = orange_fraction(img)
        assert drawn > 1e-3, f"the live viewer shows {drawn:.2e} of the robot's orange"
    finally:
        proc.send_signal(signal.SIGINT)  # the example stops its meshcat server on Ctrl-C
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
