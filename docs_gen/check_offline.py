#!/usr/bin/env python3
"""Check that a built MkDocs site opens from disk with no network: nothing external is fetched.

Usage: check_offline.py SITE_DIR [--browser]

Static checks (always):
- HTML: every attribute that makes a browser fetch (``src``, ``srcset``, ``poster``,
  ``data`` of <object>, ``href`` of <link> (except rel canonical/alternate/...), of <use>/<image>
  in SVG, of <base>), ``style`` attributes and <style> blocks (``url()``, ``@import``), and
  <meta http-equiv=refresh>. ``<a href>`` to other sites is fine (nothing is fetched until a
  click).
- CSS: ``url(...)`` and ``@import`` (fonts included: ``@font-face`` src is a ``url()``).
- JS: every absolute http(s) URL outside comments (protocol-relative ``//`` is not looked
  for in JS: it cannot be told from the end of a regex literal) must be a known
  *conditional* loader of Material
  whose condition is false for this site (mermaid only if a page has a mermaid diagram, the
  GitHub API only if ``repo_url`` shows the repository widget, the ResizeObserver polyfill
  only in browsers without ResizeObserver), or a known message string; any other URL fails.
  search/search_index.{json,js} is page text, not code, and is skipped.

Dynamic check (``--browser``): every HTML page is loaded in headless Chromium from file://
with a net log; any http(s)/ws(s) request initiated by a page fails the check (Chromium's
own background requests are told apart by their network isolation key).

Exit status: 0 if clean, 1 if anything would be fetched, 2 on usage errors.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from html.parser import HTMLParser
from pathlib import Path

EXTERNAL = re.compile(r"^\s*(?:[a-zA-Z][a-zA-Z0-9+.-]*:)?//", re.I)  # http://, https://, //host
REMOTE_SCHEME = re.compile(r"^\s*(?:https?|wss?|ftp):", re.I)
CSS_URL = re.compile(
    r"""url\(\s*(['"]?)([^'")]+)\1\s*\)|@import\s+(?:url\()?\s*['"]?([^'";)\s]+)""", re.I
)
JS_URL = re.compile(r"""https?://[A-Za-z0-9-]+(?:\.[A-Za-z0-9-]+)+[^\s"'`)\\]*""")
JS_COMMENT = re.compile(r"/\*[\s\S]*?\*/|^\s*//[^\n]*", re.M)

# rel values of <link> that do not fetch anything by themselves
LINK_REL_NO_FETCH = {"canonical", "alternate", "author", "license", "help", "prev", "next", "me"}
FETCH_ATTRS = {"src", "srcset", "poster", "background", "lowsrc", "dynsrc", "formaction"}


# Known absolute URLs in Material's (and lunr's) JS, each with a test on the site that is True
# when that URL would be fetched.
def _has(pattern: str):
    rx = re.compile(pattern)
    return lambda html_pages: any(rx.search(text) for text in html_pages.values())


JS_KNOWN = [
    # (URL regex, why, predicate(html_pages) -> fetched?)
    (
        r"//unpkg\.com/mermaid",
        "mermaid, loaded only for pages with a mermaid diagram",
        _has(r'class="[^"]*\bmermaid\b'),
    ),
    (
        r"//api\.github\.com/",
        "repository facts, loaded only when repo_url shows the source widget",
        _has(r'data-md-component="source"'),
    ),
    (
        r"//unpkg\.com/resize-observer-polyfill",
        "polyfill, loaded only where ResizeObserver is missing (every current browser has it)",
        lambda pages: False,
    ),
    (
        r"//unpkg\.com/iframe-worker",
        "iframe-worker shim from a CDN (vendor it instead)",
        lambda pages: True,
    ),
    (r"//github\.com/isaacs/node-glob/issues/", "message text in lunr/wordcut.js", lambda p: False),
    (
        r"^http://www\.w3\.org/(?:1998/Math/MathML|2000/svg|1999/xlink)$",
        "XML namespace names (KaTeX's MathML and SVG output): identifiers, never fetched",
        lambda p: False,
    ),
    (r"//bit\.ly/2s3ChXG", "message text in the search worker (console.warn)", lambda p: False),
]


class _Scanner(HTMLParser):
    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.found: list[tuple[int, str, str]] = []  # (line, what, url)
        self._in_style = False

    def _add(self, what: str, url: str) -> None:
        self.found.append((self.getpos()[0], what, url.strip()))

    def handle_starttag(self, tag, attrs):
        a = {k.lower(): (v or "") for k, v in attrs}
        for name, value in a.items():
            if name in FETCH_ATTRS or (name == "data" and tag == "object"):
                urls = (
                    [p.strip().split(" ")[0] for p in value.split(",")]
                    if name == "srcset"
                    else [value]
                )
                for url in urls:
                    if EXTERNAL.match(url):
                        self._add(f"<{tag} {name}>", url)
            elif name == "style":
                for url in _css_urls(value):
                    self._add(f"<{tag} style>", url)
        href = a.get("href", "") or a.get("xlink:href", "")
        if href and EXTERNAL.match(href):
            if tag == "link":
                rels = set(a.get("rel", "").lower().split())
                if not rels or not rels <= LINK_REL_NO_FETCH:
                    self._add(f"<link rel={a.get('rel', '')}>", href)
            elif tag in {"use", "image", "feimage", "base", "script"}:
                self._add(f"<{tag} href>", href)
        if tag == "meta" and a.get("http-equiv", "").lower() == "refresh":
            m = re.search(r"url\s*=\s*(\S+)", a.get("content", ""), re.I)
            if m and EXTERNAL.match(m.group(1)):
                self._add("<meta refresh>", m.group(1))
        if tag == "style":
            self._in_style = True

    def handle_endtag(self, tag):
        if tag == "style":
            self._in_style = False

    def handle_data(self, data):
        if self._in_style:
            for url in _css_urls(data):
                self._add("<style>", url)


def _css_urls(css: str) -> list[str]:
    out = []
    for m in CSS_URL.finditer(css):
        url = m.group(2) or m.group(3) or ""
        if EXTERNAL.match(url):
            out.append(url)
    return out


def static_check(site: Path) -> list[str]:
    """What the built ``site`` would fetch from the network, read from its files (none: [])."""
    problems: list[str] = []
    pages = {p: p.read_text(encoding="utf-8", errors="replace") for p in site.rglob("*.html")}
    if not pages:
        return [f"{site}: no HTML files (not a built site?)"]
    for path, text in pages.items():
        scanner = _Scanner()
        scanner.feed(text)
        for line, what, url in scanner.found:
            problems.append(f"{path.relative_to(site)}:{line}: {what} fetches {url}")
    for path in site.rglob("*.css"):
        text = path.read_text(encoding="utf-8", errors="replace")
        for url in _css_urls(JS_COMMENT.sub("", text)):
            problems.append(f"{path.relative_to(site)}: CSS fetches {url}")
    for path in site.rglob("*.js"):
        rel = path.relative_to(site).as_posix()
        if rel in {"search/search_index.js"}:
            continue
        code = JS_COMMENT.sub(
            lambda m: " " * len(m.group(0)), path.read_text(encoding="utf-8", errors="replace")
        )
        for m in JS_URL.finditer(code):
            url = m.group(0)
            for pattern, why, fetched in JS_KNOWN:
                if re.search(pattern, url):
                    if fetched(pages):
                        problems.append(f"{rel}: {url} is fetched: {why}")
                    break
            else:
                problems.append(
                    f"{rel}: unknown absolute URL in code: {url} (review; add to JS_KNOWN if "
                    "it is never fetched)"
                )
    return problems


def browser_check(site: Path, chromium: str) -> list[str]:
    """What the pages of ``site`` request when headless Chromium loads them (none: [])."""
    problems: list[str] = []
    for page in sorted(site.rglob("*.html")):
        with tempfile.TemporaryDirectory(prefix="offline-check-") as tmp:
            netlog = Path(tmp, "net.json")
            cmd = [
                chromium,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--no-first-run",
                f"--user-data-dir={tmp}/profile",
                f"--log-net-log={netlog}",
                "--virtual-time-budget=3000",
                "--dump-dom",
                page.resolve().as_uri(),
            ]
            subprocess.run(
                cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=120, check=False
            )
            try:
                log = json.loads(netlog.read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                problems.append(f"{page.relative_to(site)}: no readable net log ({exc})")
                continue
            types = {v: k for k, v in log["constants"]["logEventTypes"].items()}
            for event in log["events"]:
                params = event.get("params") or {}
                if types.get(event.get("type")) != "URL_REQUEST_START_JOB":
                    continue
                if not str(params.get("network_isolation_key", "")).startswith("file://"):
                    continue  # Chromium's own background traffic, not the page's
                url = params.get("url", "")
                if REMOTE_SCHEME.match(url):
                    problems.append(f"{page.relative_to(site)}: browser requested {url}")
    return problems


def main(argv: list[str] | None = None) -> int:
    """Check a built site (see the module docstring); return the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("site", type=Path, help="the built site (mkdocs site_dir)")
    parser.add_argument(
        "--browser",
        action="store_true",
        help="also load every page in headless Chromium and record its requests",
    )
    parser.add_argument("--chromium", default=shutil.which("chromium") or "chromium")
    args = parser.parse_args(argv)
    if not args.site.is_dir():
        parser.error(f"{args.site} is not a directory")
    problems = static_check(args.site)
    n_pages = sum(1 for _ in args.site.rglob("*.html"))
    if args.browser:
        problems += browser_check(args.site, args.chromium)
    for p in problems:
        print(p)
    kind = "static + browser" if args.browser else "static"
    print(f"check_offline ({kind}): {n_pages} pages, {len(problems)} external fetch(es)")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
