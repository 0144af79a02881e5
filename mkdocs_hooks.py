"""MkDocs hook (mkdocs.yml ``hooks:``): the docstrings' Sphinx roles (:func:`x`, :class:`x`, ...) as plain code.

The solver's docstrings name other objects the Sphinx way; mkdocstrings renders the role as text before
the code span. This drops the role (and a leading ``~``), leaving the code span. No network, no plugin.
"""

import re

_ROLE = re.compile(r":(?:py:)?(?:func|class|data|meth|mod|attr|exc|obj|const):<code>~?\.?([^<]*)</code>")


def on_page_content(html, **kwargs):
    return _ROLE.sub(r"<code>\1</code>", html)
