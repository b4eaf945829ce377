"""Checking a report page: tags nest, and it is self-contained (no URL but data: images and #anchors,
no script, no stylesheet link). Used by test_reports.py and test_report_routes.py."""

from __future__ import annotations

from html.parser import HTMLParser


class _Checker(HTMLParser):
    """Checks that tags nest and collects every src/href value."""

    VOID = {"meta", "img", "br", "hr", "link", "input", "source", "col", "area", "base", "wbr"}

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.stack: list[str] = []
        self.errors: list[str] = []
        self.urls: list[str] = []
        self.tags: list[str] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        self.tags.append(tag)
        for k, v in attrs:
            if k in ("src", "href", "action", "poster", "data") and v is not None:
                self.urls.append(v)
        if tag not in self.VOID:
            self.stack.append(tag)

    def handle_endtag(self, tag: str) -> None:
        if tag in self.VOID:
            return
        if not self.stack or self.stack[-1] != tag:
            self.errors.append(f"</{tag}> closes <{self.stack[-1] if self.stack else None}>")
            return
        self.stack.pop()


def check_page(html: str) -> _Checker:
    """Well-formed and self-contained, or an assertion error saying why."""
    assert html.startswith("<!DOCTYPE html>")
    c = _Checker()
    c.feed(html)
    c.close()
    assert not c.errors, c.errors[:5]
    assert not c.stack, f"unclosed tags: {c.stack}"
    assert "http://" not in html and "https://" not in html
    assert "//" not in "".join(u for u in c.urls if not u.startswith("data:"))
    for u in c.urls:
        assert u.startswith("data:image/png;base64,") or u.startswith("#"), u[:80]
    assert "<script" not in html and "<link" not in html and "@import" not in html
    return c
