"""The HTML report in a real browser (headless Chromium via Playwright): it opens, the
tables are there and every embedded image is loaded (naturalWidth > 0).

Reduced: two example models, the rigid-body chain with every case and the cantilever
beam with its full (adaptive) mesh study but without time responses (exudyn's time
integration of the 128-element beam takes 1.5 minutes idle, several under load); the
UFCMT's report is the CLI's (``ufcmt crosscheck --report DIR``).
"""

import shutil

import pytest

from mstmm.modelfile import examples_dir

from crosscheck.html import mac_figure, write_report
from crosscheck.run import Options, check_model

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    opts = Options()
    checks = [check_model(examples_dir() / "spring_mass_chain.toml", opts),
              check_model(examples_dir() / "cantilever_beam.toml",
                          Options(time_responses=False))]
    return write_report(checks, tmp_path_factory.mktemp("report"), opts), checks


def test_report_in_the_browser(report):
    playwright = pytest.importorskip("playwright.sync_api")
    path, checks = report
    with playwright.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM)
        page = browser.new_page()
        page.goto(path.as_uri())
        page.wait_for_load_state("load")
        assert "Cross-check" in page.title()
        captions = page.locator("caption").all_inner_texts()
        for c in checks:
            assert any(f"{c.model}: verdicts" in t for t in captions)
            assert any(f"{c.model}: natural frequencies" in t for t in captions)
        assert any("convergence of exudyn" in t for t in captions)
        assert any("four-way differences" in t for t in captions)
        assert any("step and mesh from predicted differences" in t for t in captions)
        assert any("prediction against measurement" in t for t in captions)
        assert any("reductions" in t for t in captions)
        n_img = page.locator("img").count()
        assert n_img >= 8
        widths = page.evaluate("Array.from(document.images).map(i => i.complete ? "
                               "i.naturalWidth : 0)")
        assert len(widths) == n_img and min(widths) > 0
        # one verdict row per case, coloured by its result
        rows = page.locator("tr.pass, tr.fail").count()
        assert rows >= sum(len(c.verdicts) for c in checks)
        assert page.locator("text=Settings and versions").count() == 1
        browser.close()


def test_every_case_of_the_report_models_passes(report):
    _, checks = report
    for c in checks:
        for v in c.verdicts:
            assert v.passed, (v.name, v.value, v.tolerance)


def test_mac_axes_count_modes_from_one(report):
    """Mode 1 is the first row and column, as in the frequency table (not 0)."""
    _, checks = report
    c = checks[1]
    fig = mac_figure(c)
    ax = fig.axes[0]
    n = len(c.study.mstmm)
    assert ax.get_xlim() == (0.5, n + 0.5) and ax.get_ylim() == (0.5, n + 0.5)
    ticks = [t for t in ax.get_xticks() if 0.5 <= t <= n + 0.5]
    assert min(ticks) >= 1 and all(float(t).is_integer() for t in ticks)
