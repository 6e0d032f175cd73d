"""The 3D HTML views open offline in headless Chromium and show the meshes (issue 14).

Fails when the page is blank, when a role's colour is missing from the screenshot, or when the
page loads anything from the network (none of its scripts may have an http(s) source, and the
browser runs with every host unresolvable).
"""

from __future__ import annotations

import numpy as np
import pytest
from browser import colour_pixels, network_references, non_background, screenshot

from tacter_ctrl.anatomy import load_scenario, shipped_scenario
from tacter_ctrl.anatomy.palette import ROBOT, role_color

#: Screenshot pixels (1000 x 750) a role must cover to count as drawn (a legend swatch is ~100).
MIN_ROLE_PIXELS = 1500
#: Fraction of the page that must differ from the white background.
MIN_DRAWN = 0.10


def _check_page(html, png, roles, extra=()):
    text = html.read_text()
    assert "<script" in text and not network_references(text), network_references(text)[:3]
    img = screenshot(html, png)
    drawn = non_background(img)
    assert drawn >= MIN_DRAWN, f"page looks blank ({drawn:.1%} drawn)"
    counts = {r: colour_pixels(img, role_color(r)) for r in roles}
    counts.update({c: colour_pixels(img, c) for c in extra})
    for k, n in counts.items():
        assert n >= MIN_ROLE_PIXELS, (k, counts)
    return img, counts


def test_scenario_view_renders_offline(tmp_path):
    from tacter_ctrl.anatomy.views import _html

    sc = load_scenario(shipped_scenario("typical"))
    html = _html(sc, tmp_path / "scene.html")
    _check_page(html, tmp_path / "scene.png", ("critical", "wall"))


def test_blank_page_fails_the_check(tmp_path):
    # the check can fail: a page whose plotly script never loads (a network source) is blank
    html = tmp_path / "net.html"
    html.write_text('<html><body><script src="https://cdn.plot.ly/plotly-2.0.0.min.js">'
                    '</script><div id="p"></div><script>Plotly.newPlot("p", [{type: "mesh3d", '
                    'x: [0, 1, 0], y: [0, 0, 1], z: [0, 0, 0], color: "#e34a33"}])</script>'
                    '</body></html>')
    assert network_references(html.read_text())
    img = screenshot(html, tmp_path / "net.png")
    assert non_background(img) < MIN_DRAWN
    assert colour_pixels(img, role_color("critical")) < MIN_ROLE_PIXELS
    assert np.isfinite(img).all() and ROBOT


@pytest.mark.slow
def test_run_report_renders_offline(tmp_path):
    """A plan's report.html: anatomy, robot and closest approaches drawn, offline (slow: a
    plan, the report and a browser, ~10 s; the scenario view above covers the same plotly
    page in the default run)."""
    from test_report_clearance import _problem

    from planners.pipeline import plan
    from tacter_ctrl.workflow.report import write_report

    pb = _problem("typical", "sellar_face")
    res = plan(pb, seed=1)
    files = write_report(tmp_path / "rep", res, pb)
    html = tmp_path / "rep" / "report.html"
    assert files["report_html"] == str(html)
    _check_page(html, tmp_path / "rep.png", ("critical", "wall"), extra=(ROBOT,))
