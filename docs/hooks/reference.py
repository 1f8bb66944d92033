"""MkDocs hook: the reference pages are made from the code at build time.

A page whose text is ``<!-- reference: NAME -->`` gets ``swarm reference NAME``'s Markdown
(``swarm.commands.reference``), so the site always says what the installed code does.
"""

import re

MARK = re.compile(r"<!-- reference: ([a-z-]+) -->")


def on_page_markdown(markdown, page, config, files):
    from swarm.cli import build_parser
    from swarm.commands.reference import PAGES, commands_page

    def generated(m):
        name = m.group(1)
        if name not in PAGES:
            raise ValueError(f"{page.file.src_path}: no reference page {name!r}")
        return commands_page(build_parser()) if name == "commands" else PAGES[name]()

    return MARK.sub(generated, markdown)
