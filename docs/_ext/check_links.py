"""Check every internal link of the built HTML site: the file exists, and so does the
anchor (``id``) a link points to.  ``make docs`` runs it after ``sphinx-build -W``.

    python docs/_ext/check_links.py docs/_build/html      # exit 1 and a list if broken
"""
from __future__ import annotations

import sys
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit


class _Page(HTMLParser):
    def __init__(self):
        super().__init__()
        self.links: list[str] = []
        self.ids: set[str] = set()

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if attrs.get('id'):
            self.ids.add(attrs['id'])
        if tag == 'a' and attrs.get('name'):
            self.ids.add(attrs['name'])
        for key in ('href', 'src'):
            if attrs.get(key) and not (tag == 'link' and key == 'href'
                                       and attrs.get('rel') == 'search'):
                self.links.append(attrs[key])


def _parse(path: Path) -> _Page:
    page = _Page()
    page.feed(path.read_text(errors='replace'))
    return page


def broken_links(site: Path) -> list[str]:
    """``page: link`` for every internal link that has no target in ``site``."""
    site = site.resolve()
    pages = {p: _parse(p) for p in site.rglob('*.html')}
    broken = []
    for path, page in sorted(pages.items()):
        for link in page.links:
            parts = urlsplit(link)
            if parts.scheme or parts.netloc or link.startswith(('mailto:', 'javascript:')):
                continue                      # external: not ours to check offline
            target = path if not parts.path else (path.parent / unquote(parts.path)).resolve()
            if target.is_dir():
                target = target / 'index.html'
            if not target.exists():
                broken.append(f'{path.relative_to(site)}: {link} (no such file)')
                continue
            fragment = unquote(parts.fragment)
            if fragment and target.suffix == '.html':
                ids = pages[target].ids if target in pages else _parse(target).ids
                if fragment not in ids:
                    broken.append(f'{path.relative_to(site)}: {link} (no anchor #{fragment})')
    return broken


def main(argv: list[str]) -> int:
    site = Path(argv[1] if len(argv) > 1 else 'docs/_build/html')
    if not (site / 'index.html').exists():
        print(f'check_links: {site}/index.html not found: build the site first')
        return 2
    broken = broken_links(site)
    for line in broken:
        print(f'broken link: {line}')
    count = sum(1 for _ in site.rglob('*.html'))
    print(f'check_links: {count} pages, {len(broken)} broken internal links')
    return 1 if broken else 0


if __name__ == '__main__':
    raise SystemExit(main(sys.argv))
