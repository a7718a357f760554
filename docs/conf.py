"""Sphinx configuration of the crident documentation (``sphinx-build -W --keep-going -b html docs OUT``).

The build must give no warning: ``tests/test_docs.py`` runs it with ``-W`` (warnings are errors).
The API reference is built from the docstrings by autodoc; napoleon reads their numpydoc sections.
"""

from __future__ import annotations

import os
import sys

sys.path.insert(0, os.path.abspath(os.path.join(os.path.dirname(__file__), "..")))
os.environ.setdefault("MPLBACKEND", "Agg")

project = "crident"
author = "the crident authors"
copyright = "2026, the crident authors"

extensions = ["sphinx.ext.autodoc", "sphinx.ext.napoleon"]

napoleon_google_docstring = False
napoleon_numpy_docstring = True
napoleon_use_param = False
napoleon_use_rtype = False
napoleon_use_ivar = False
# The docstrings' types are prose ("numpy.ndarray, shape (p, m)"); as cross-references every word would be looked
# up ("shape", "p" match attributes of several classes).  Parameters render as a plain field list
# (napoleon_use_param = False) and so do Attributes: as attribute directives they would also duplicate the
# dataclass fields autodoc already documents.
napoleon_custom_sections = [("Attributes", "params_style")]

autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_default_options = {"members": True}

# Unresolved cross-references (types in signatures such as ``numpy.ndarray``) are not checked: the docstrings
# name numpy, scipy and casadi types that this build has no inventory for (no network at build time).
nitpicky = False

exclude_patterns = ["_build"]
html_theme = "alabaster"
html_static_path: list[str] = []
