"""mkdocs hook: a table cell's code span keeps its pipes.

GitHub's tables need a pipe inside a code span escaped (`pid\\|nfl`), and the sources keep it
so (README.md and docs/*.md read right on GitHub); Python-Markdown already leaves a code
span's pipes alone and would print the backslash. Here it goes, in table cells only, after the
snippets (README.md's Commands table in cli.md) are in."""

import re

_CELL = re.compile(r"<td>.*?</td>", re.S)
_CODE = re.compile(r"<code>.*?</code>", re.S)


def on_page_content(html, **kwargs):
    return _CELL.sub(lambda c: _CODE.sub(lambda m: m.group(0).replace("\\|", "|"), c.group(0)), html)
