"""Real-browser check: the meshcat replay draws the robot in headless Chromium (Debian's `chromium`).

Run with ``pytest -m browser tests/test_browser.py``; skipped when chromium is not installed
(``apt-get install -y chromium``). Both the live server started by an example and the
self-contained HTML file (file:// URL) are screenshot; the robot's orange URDF material
must cover a visible part of the 3-D pane, and a page whose scene is emptied must not.
"""
import json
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


def chromium(url: str, out: Path, budget_ms: int, *extra: str) -> subprocess.CompletedProcess:
    profile = out.parent / f"profile-{out.stem}"
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           f"--user-data-dir={profile}", f"--virtual-time-budget={budget_ms}", "--hide-scrollbars", *extra, url]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)


def screenshot(url: str, out: Path, budget_ms: int = 4000, size: str = "800,600") -> np.ndarray:
    """A headless screenshot (800×600 by default) of ``url`` as an (H, W, 3) float array in [0, 1]."""
    import matplotlib.image as mpimg

    chromium(url, out, budget_ms, f"--screenshot={out}", f"--window-size={size}")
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

    preset = prepare("xy_table", duration=1.0, transient=0.25)
    res = run_controller(preset, "robust_adaptive").result
    page = visualize.export_html(res, preset.build_robot(), tmp_path / "xy.html")
    img = screenshot(page.resolve().as_uri(), tmp_path / "xy.png")
    drawn = orange_fraction(img, pane=0.6)  # the HTML puts the plots in the right 40 %
    # an empty scene in the same page: the measure must tell the two apart
    empty = tmp_path / "empty.html"
    text = page.read_text()
    empty.write_text(re.sub(r'(id="meshcat-commands"[^>]*>).*?(</script>)', r"\1\2", text, count=1, flags=re.S))
    blank = orange_fraction(screenshot(empty.resolve().as_uri(), tmp_path / "empty.png"), pane=0.6)
    assert blank < 1e-4, f"orange in a page without a robot: {blank:.2e}"
    assert drawn > 1e-3, f"the robot covers only {drawn:.2e} of the 3-D pane"


@needs_chromium
@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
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


def dump_dom(url: str, out: Path, budget_ms: int = 3000, size: str = "1280,800") -> str:
    """The page's DOM after ``budget_ms`` of virtual time (its scripts have run)."""
    return chromium(url, out, budget_ms, "--dump-dom", f"--window-size={size}").stdout


def cursor_columns(img: np.ndarray, left: float = 0.6) -> np.ndarray:
    """x (pixels, from the plots pane's left) of the columns holding the replay's red cursor #e6194b."""
    pane = img[:, int(left * img.shape[1]):]
    r, g, b = pane[..., 0], pane[..., 1], pane[..., 2]
    mask = (np.abs(r - 0.902) < 0.06) & (np.abs(g - 0.098) < 0.08) & (np.abs(b - 0.294) < 0.08)
    counts = mask.sum(axis=0)
    return np.flatnonzero(counts >= 0.5 * counts.max()) if counts.max() >= 20 else np.array([], dtype=int)


@needs_chromium
@pytest.mark.slow  # the default tier's CPU budget (issue 22); CI runs it with -m slow
def test_the_plot_cursor_follows_the_animation(tmp_path):
    """Two screenshots at different animation times: the red cursor has moved right in every axis' column."""
    from adaptive_rb import visualize
    from adaptive_rb.experiments import prepare, run_controller

    preset = prepare("xy_table", ["simulation.transient=0.5"], duration=4.0)
    res = run_controller(preset, "adaptive").result
    page = visualize.export_html(res, preset.build_robot(), tmp_path / "xy.html")
    # the animation clock set through the page (replay.html#t=T seeks meshcat's animator and pauses it), so the
    # two frames are at known times whatever the machine's load
    early = cursor_columns(screenshot(page.resolve().as_uri() + "#t=0.8", tmp_path / "early.png", 3000, "1280,800"))
    late = cursor_columns(screenshot(page.resolve().as_uri() + "#t=3.0", tmp_path / "late.png", 3000, "1280,800"))
    assert early.size and late.size, "no cursor drawn"
    # the same axes are 400+ px wide for 4 s: 2.2 s more of animation moves the cursor well over 100 px
    assert late.mean() - early.mean() > 100, (early, late)


@needs_chromium
def test_a_seven_joint_replay_gives_every_axis_at_least_80_px(tmp_path):
    from adaptive_rb import visualize
    from adaptive_rb.model import chain_urdf, load_robot
    from adaptive_rb.plant import Plant
    from adaptive_rb.reference import Sinusoid
    from adaptive_rb.simulate import simulate
    from adaptive_rb.controllers import make_controller

    robot = load_robot(chain_urdf(7), armature=1.0)  # geared: kp = 50 N·m/rad is then a 7 rad/s loop
    plant = Plant(robot)
    ctrl = make_controller("pd", n_joints=7, dt=1e-3, kp=50.0, kd=5.0)
    res = simulate(plant, ctrl, Sinusoid([0.1] * 7, 0.5), duration=1.0, progress=False)
    page = visualize.export_html(res, robot, tmp_path / "chain.html")
    dom = dump_dom(page.resolve().as_uri(), tmp_path / "chain", 2000)
    m = re.search(r'data-replay-layout="([^"]*)"', dom)
    assert m, "the page reported no plot layout"
    import html
    import json

    axes = json.loads(html.unescape(m.group(1)))
    assert len(axes) == 7 * 2  # e and u per joint (PD logs no s)
    assert {a["joint"] for a in axes} == set(range(7))
    heights = [a["height"] for a in axes]
    assert min(heights) >= 80, heights
    assert min(a["width"] for a in axes) >= 300  # the 40 % pane of a 1280 px window, less its padding


@pytest.mark.slow  # a 10 s Panda run and its replay
def test_a_ten_second_panda_replay_is_under_5_mb(tmp_path):
    from adaptive_rb import visualize
    from adaptive_rb.experiments import prepare, run_controller

    p = prepare("panda", duration=10, transient=1)
    res = run_controller(p, "pd").result
    page = visualize.export_html(res, p.build_robot(), tmp_path / "panda.html")
    size = page.stat().st_size
    assert size < 5e6, f"{size / 1e6:.1f} MB"
    # and the meshes are in it, once: the robot's Panda links, the ghost sharing them
    text = page.read_text()
    shared = json.loads(re.search(r'id="meshcat-shared">(.*?)</script>', text, re.S).group(1))
    assert len(shared["pairs"]) >= 7
