#!/usr/bin/env python3
"""Checks the documents' relative links and code fences.

Usage: python3 tools/check_links.py [FILE.md ...]
(default: README.md, CHANGELOG.md and docs/*.md of the repository).

Every relative link or image ([text](path), [text](path#anchor),
[text](#anchor)) must name a file or folder that exists, and an anchor
must be a heading of the target Markdown file (GitHub's slugs). Every
opening code fence must carry a language tag (```sh, ```rust, ...).
Links inside code spans and code blocks are not links. Exits 1 and lists
every problem as FILE:LINE: message.
"""

import os
import re
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
LINK = re.compile(r"!?\[(?:[^\]\[]|\[[^\]]*\])*\]\(([^()\s]+)(?:\s+\"[^\"]*\")?\)")
FENCE = re.compile(r"^\s*(`{3,}|~{3,})(.*)$")


def strip_code_spans(line):
    return re.sub(r"(`+)(.+?)\1", "", line)


def slug(heading):
    text = strip_code_spans_keep(heading).strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def strip_code_spans_keep(text):
    """The heading's text with code-span backticks removed (GitHub keeps
    the span's content in the slug) and link syntax reduced to its text."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", text)
    return text.replace("`", "")


def scan(path):
    """(links with line numbers, anchors, fence problems) of a Markdown file."""
    links, anchors, problems = [], set(), []
    counts = {}
    fence = None
    with open(path, encoding="utf-8") as f:
        for number, line in enumerate(f, 1):
            m = FENCE.match(line)
            if m:
                marker = m.group(1)
                if fence is None:
                    fence = marker
                    if not m.group(2).strip():
                        problems.append((number, "code block without a language tag"))
                elif marker[0] == fence[0] and len(marker) >= len(fence) and not m.group(2).strip():
                    fence = None
                continue
            if fence is not None:
                continue
            h = re.match(r"^(#{1,6})\s+(.*?)\s*#*\s*$", line)
            if h:
                base = slug(h.group(2))
                n = counts.get(base, 0)
                counts[base] = n + 1
                anchors.add(base if n == 0 else f"{base}-{n}")
            for m in LINK.finditer(strip_code_spans(line)):
                links.append((number, m.group(1)))
            for m in re.finditer(r"<a\s+(?:name|id)=\"([^\"]+)\"", line):
                anchors.add(m.group(1))
    if fence is not None:
        problems.append((number, "code block not closed"))
    return links, anchors, problems


def main(argv):
    files = argv[1:] or (
        [os.path.join(ROOT, n) for n in ("README.md", "CHANGELOG.md")]
        + sorted(
            os.path.join(ROOT, "docs", n)
            for n in os.listdir(os.path.join(ROOT, "docs"))
            if n.endswith(".md")
        )
    )
    cache = {}

    def info(path):
        if path not in cache:
            cache[path] = scan(path)
        return cache[path]

    errors = []
    for path in files:
        if not os.path.exists(path):
            continue
        rel = os.path.relpath(path, ROOT)
        links, anchors, problems = info(path)
        for number, message in problems:
            errors.append(f"{rel}:{number}: {message}")
        for number, target in links:
            if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # http:, https:, mailto:
                continue
            file_part, _, anchor = target.partition("#")
            dest = os.path.normpath(os.path.join(os.path.dirname(path), file_part)) if file_part else path
            if not os.path.exists(dest):
                errors.append(f"{rel}:{number}: {target}: no such file")
                continue
            if anchor and dest.endswith(".md"):
                if anchor not in info(dest)[1]:
                    errors.append(f"{rel}:{number}: {target}: no heading #{anchor} in {os.path.relpath(dest, ROOT)}")
    for e in errors:
        print(e)
    if errors:
        print(f"check_links: {len(errors)} problem(s)")
        return 1
    print(f"check_links: {len(files)} files, every relative link resolves")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
