"""Sphinx configuration of the documentation site (MyST Markdown pages).

``make docs`` builds it with warnings as errors, then checks every internal link of the
built HTML (docs/_ext/check_links.py).  The reference pages for parameters and scripts
are generated from the code at build time (docs/_ext/rehab_docs.py).
"""
from __future__ import annotations

import logging
import sys
from pathlib import Path

DOCS = Path(__file__).resolve().parent
ROOT = DOCS.parent
sys.path[:0] = [str(DOCS / '_ext'), str(ROOT / 'src')]

project = 'rehab-nn-control'
author = 'the rehab-nn-control authors'
copyright = '2026, ' + author

extensions = [
    'myst_parser',
    'sphinx.ext.autodoc',
    'sphinx.ext.napoleon',      # the numpydoc docstrings of src/
    'sphinx.ext.mathjax',
    'rehab_docs',               # generated reference pages (parameters, CLI, topics)
]
source_suffix = {'.md': 'markdown'}
root_doc = 'index'
exclude_patterns = ['_build', '_generated/*', 'README.md']
myst_enable_extensions = ['colon_fence', 'dollarmath', 'deflist']
myst_heading_anchors = 3
# Benchmark records are written by scripts (docs/benchmarks/); a skipped heading level
# there is a style slip, not a broken page.
suppress_warnings = ['myst.header']

napoleon_numpy_docstring = True
napoleon_google_docstring = False
autodoc_member_order = 'bysource'
autodoc_typehints = 'description'
# defaults as written in the source: `environ=os.environ` must not print this machine's
# environment into the page
autodoc_preserve_defaults = True
autodoc_default_options = {'members': True, 'undoc-members': False}

html_theme = 'alabaster'
html_title = 'rehab-nn-control'
html_static_path = ['_static']
html_css_files = ['rehab.css']
html_theme_options = {
    'description': 'Adaptive RBF-NN control of a 2-DOF rehabilitation robot on ROS 2 Jazzy',
    'fixed_sidebar': True,
    'page_width': '1100px',
    'sidebar_width': '240px',
}


# The guides and benchmark globs may match nothing yet (every guide listed by name, no
# benchmark page written); Sphinx's warning for that has no type that suppress_warnings
# could name, so it is filtered here, for these two globs only.
OPTIONAL_GLOBS = ("'guides/*'", "'benchmarks/*'")


class _OptionalGlobs(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        return not ("didn't match any documents" in message
                    and any(glob in message for glob in OPTIONAL_GLOBS))


def setup(app):
    logging.getLogger('sphinx.sphinx.directives.other').addFilter(_OptionalGlobs())
