#!/usr/bin/env python3
"""Checks the documentation: every relative link and image in README.md,
docs/*.md and bench/results/README.md must name an existing file (and, with a
#fragment into a Markdown file, an existing heading), and none of them may
point outside the repository (no ../shared, no path that leaves the tree).

Usage: tools/check_docs_links.py [REPO_ROOT]   exit 0 if clean, 1 otherwise.
"""
import os
import re
import sys

LINK = re.compile(r'!?\[(?:[^\]\\]|\\.)*\]\(([^)\s]+)(?:\s+"[^"]*")?\)')
FENCE = re.compile(r'^\s*(```|~~~)')


def strip_code(text):
    """The text without fenced code blocks and inline code spans."""
    out, fenced = [], False
    for line in text.split('\n'):
        if FENCE.match(line):
            fenced = not fenced
            out.append('')
            continue
        out.append('' if fenced else re.sub(r'`[^`]*`', '', line))
    return '\n'.join(out)


def slug(heading):
    """GitHub's anchor for a heading."""
    h = heading.strip().lower()
    h = re.sub(r'[^\w\- ]', '', h)
    return h.replace(' ', '-')


def anchors(path):
    result, counts = set(), {}
    fenced = False
    for line in open(path, encoding='utf-8').read().split('\n'):
        if FENCE.match(line):
            fenced = not fenced
            continue
        m = None if fenced else re.match(r'^#{1,6}\s+(.*?)\s*#*\s*$', line)
        if m:
            s = slug(m.group(1))
            n = counts.get(s, 0)
            counts[s] = n + 1
            result.add(s if n == 0 else f'{s}-{n}')
    return result


def main():
    root = os.path.abspath(sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), '..'))
    files = [os.path.join(root, 'README.md')]
    docs = os.path.join(root, 'docs')
    if os.path.isdir(docs):
        files += sorted(os.path.join(docs, f) for f in os.listdir(docs) if f.endswith('.md'))
    bench = os.path.join(root, 'bench', 'results', 'README.md')
    if os.path.exists(bench):
        files.append(bench)
    errors = []
    for path in files:
        rel = os.path.relpath(path, root)
        raw = open(path, encoding='utf-8').read()
        for n, line in enumerate(raw.split('\n'), 1):
            if '../shared' in line or 'PHYSICS.md' in line:
                errors.append(f'{rel}:{n}: points outside the repository: {line.strip()}')
        for n, line in enumerate(strip_code(raw).split('\n'), 1):
            for target in LINK.findall(line):
                if re.match(r'^[a-z][a-z0-9+.-]*:', target, re.I):  # https:, mailto:
                    continue
                file_part, _, fragment = target.partition('#')
                dest = os.path.normpath(os.path.join(os.path.dirname(path), file_part)) if file_part else path
                if os.path.relpath(dest, root).startswith('..'):
                    errors.append(f'{rel}:{n}: link leaves the repository: {target}')
                elif not os.path.exists(dest):
                    errors.append(f'{rel}:{n}: broken link: {target}')
                elif fragment and dest.endswith('.md') and fragment not in anchors(dest):
                    errors.append(f'{rel}:{n}: no heading #{fragment} in {os.path.relpath(dest, root)}')
    for e in errors:
        print(e)
    print(f'check_docs_links: {len(files)} files, {len(errors)} problems')
    return 1 if errors else 0


if __name__ == '__main__':
    sys.exit(main())
