"""A real headless Chromium opens a report from a file with the network cut off: it renders without
console errors, asks for nothing but the page itself, shows every figure, and prints to PDF.

The screenshot and the PDF are kept in ./artifacts/ (git-ignored) for a human to look at.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from loggers.sim import paper_line, simulate
from server.reports import build_report
from server.reports.from_recording import input_from_recording

CHROMIUM = "/usr/bin/chromium"
ARTIFACTS = Path(__file__).resolve().parent.parent / "artifacts"
#: A4 PDF pages a report of a ~80 s session should fill (figures, tables): at least this many
MIN_PDF_PAGES = 4

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(not Path(CHROMIUM).exists(), reason="needs /usr/bin/chromium"),
]


@pytest.fixture(scope="module")
def report_file() -> Path:
    rec = simulate(paper_line(0), 0)
    rep = build_report(input_from_recording(rec, variants={"live": {}, "beta-0.6": {"beta_prior": 0.6}}))
    ARTIFACTS.mkdir(exist_ok=True)
    path = ARTIFACTS / "report-paper-line.html"
    path.write_text(rep.html, encoding="utf-8")
    return path


def test_report_renders_offline_without_console_errors(report_file: Path) -> None:
    from playwright.sync_api import sync_playwright

    messages: list[str] = []
    requests: list[str] = []
    with sync_playwright() as p:
        browser = p.chromium.launch(
            executable_path=CHROMIUM,
            args=["--no-sandbox", "--disable-gpu", "--disable-background-networking"],
        )
        try:
            ctx = browser.new_context(viewport={"width": 1100, "height": 900}, offline=True)
            page = ctx.new_page()
            page.on(
                "console",
                lambda m: messages.append(f"{m.type}: {m.text}") if m.type in ("error", "warning") else None,
            )
            page.on("pageerror", lambda e: messages.append(f"pageerror: {e}"))
            page.on("requestfailed", lambda r: messages.append(f"request failed: {r.url[:80]}"))
            page.on("request", lambda r: requests.append(r.url))
            page.goto(report_file.as_uri(), wait_until="load")
            images = page.eval_on_selector_all(
                "img", "els => els.map(e => [e.complete, e.naturalWidth, e.naturalHeight])"
            )
            title = page.title()
            headings = page.eval_on_selector_all("h2", "els => els.map(e => e.textContent)")
            page.screenshot(path=str(ARTIFACTS / "report-paper-line.png"), full_page=True)
            page.emulate_media(media="print")
            pdf = page.pdf(path=str(ARTIFACTS / "report-paper-line.pdf"), format="A4")
        finally:
            browser.close()
    assert messages == []
    assert [u for u in requests if not u.startswith("data:")] == [report_file.as_uri()]
    assert len(images) == 10  # 8 figures of the main variant + 2 comparing the variants
    assert all(ok and w > 200 and h > 100 for ok, w, h in images), images
    assert title.startswith("humantrack report")
    assert headings[:6] == [
        "Summary",
        "Trajectory on the site plan",
        "Accuracy against the reference",
        "Activity",
        "What the tracker learned",
        "Data quality",
    ]
    assert "Variants side by side" in headings
    pages = pdf.count(b"/Type /Page") - pdf.count(b"/Type /Pages")
    assert pdf.startswith(b"%PDF") and pages >= MIN_PDF_PAGES, pages
