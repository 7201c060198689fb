"""Sphinx configuration of the fjctl documentation.

Build (offline, warnings as errors)::

    python -m sphinx -W --keep-going -b html docs docs/_build/html

Environment variables:

``FJCTL_DOCS_ONLINE=1``
    Enable intersphinx links to python-control, NumPy, SciPy, SymPy,
    Matplotlib and Python (their inventories are downloaded).  Off by default
    so that the build needs no network.
``FJCTL_DOCS_GALLERY=0``
    Do not execute the gallery examples (their pages show the code only).
``FJCTL_DOCS_REPORT=path/to/report.md``
    Include this reproduction report on the "Reproducing the paper" page
    (default: ``docs/_static/reproduction/report.md`` or
    ``section7/report.md`` when present).
``FJCTL_DOCS_REPRODUCE=quick``
    Run ``fjctl reproduce --quick`` first and include its report (minutes).

Equations are typeset in the reader's browser by the copy of MathJax that
``sphinx-mathjax-offline`` ships (the ``docs`` extra): it is copied to
``_static/mathjax`` of the built site, so neither the build nor a reader
needs a network, and no LaTeX installation is involved.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE / "_ext"))

os.environ.setdefault("MPLBACKEND", "Agg")

import fjctl  # noqa: E402

# -- project ----------------------------------------------------------------------

project = "fjctl"
author = "fjctl developers"
copyright = "2026, fjctl developers"
release = fjctl.__version__
version = ".".join(release.split(".")[:2])

# -- extensions -----------------------------------------------------------------------

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.intersphinx",
    "sphinx.ext.mathjax",
    # Copies its bundled MathJax 3 to _static/mathjax after a successful
    # build; without it sphinx.ext.mathjax loads the script from a CDN and a
    # reader offline sees raw TeX.
    "sphinx-mathjax-offline",
    "sphinx.ext.viewcode",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
    "fjctl_docs",
]

templates_path: list[str] = []
exclude_patterns = ["_build", "examples", "Thumbs.db", ".DS_Store", "**.ipynb_checkpoints"]
default_role = "py:obj"
nitpicky = False

# -- autodoc / autosummary / numpydoc ---------------------------------------------

autosummary_generate = False
autosummary_imported_members = False
autosummary_ignore_module_all = False
autodoc_default_options = {"member-order": "bysource"}
autodoc_typehints = "none"  # types are in the numpydoc sections
autodoc_preserve_defaults = True

numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
numpydoc_xref_param_type = False
numpydoc_attributes_as_param_list = True

# -- intersphinx: online only on request -------------------------------------------

intersphinx_mapping: dict[str, tuple[str, str | None]] = {}
if os.environ.get("FJCTL_DOCS_ONLINE", "0") not in ("", "0"):
    intersphinx_mapping = {
        "python": ("https://docs.python.org/3", None),
        "control": ("https://python-control.readthedocs.io/en/stable", None),
        "numpy": ("https://numpy.org/doc/stable", None),
        "scipy": ("https://docs.scipy.org/doc/scipy", None),
        "sympy": ("https://docs.sympy.org/latest", None),
        "matplotlib": ("https://matplotlib.org/stable", None),
    }
intersphinx_timeout = 10

# -- gallery ------------------------------------------------------------------------

sphinx_gallery_conf = {
    "examples_dirs": "examples",
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "ignore_pattern": r"__init__\.py",
    "within_subsection_order": "fjctl_docs.example_order",
    "plot_gallery": os.environ.get("FJCTL_DOCS_GALLERY", "1") not in ("", "0"),
    "download_all_examples": False,
    "remove_config_comments": True,
    "min_reported_time": 1,
    "matplotlib_animations": False,
    "image_srcset": [],
    # The examples check the relations their text states and raise when one
    # stops holding.  A failing example fails the build: sphinx-gallery runs
    # the remaining ones (no abort, so one build reports every failure) and
    # then raises instead of warning.  Examples are re-run even when their
    # source is unchanged, since what they check is the library's behaviour.
    "abort_on_example_error": False,
    "only_warn_on_example_error": False,
    "run_stale_examples": True,
    "capture_repr": (),
}

# -- HTML ---------------------------------------------------------------------------

html_theme = "pydata_sphinx_theme"
html_title = f"fjctl {release}"
html_static_path = ["_static"]
html_css_files = ["fjctl.css"]
html_context: dict[str, object] = {"default_mode": "light"}
html_theme_options = {
    "navbar_align": "left",
    "show_toc_level": 2,
    "navigation_with_keys": False,
    "secondary_sidebar_items": ["page-toc"],
    "footer_start": ["copyright"],
    "footer_end": ["sphinx-version"],
}
html_show_sourcelink = False
# Relative to _static: the script sphinx-mathjax-offline copies there.  Set
# here as well as by the extension, so that the page template's path and
# the copied files cannot drift apart unnoticed (tests/test_papercuts.py).
mathjax_path = "mathjax/tex-chtml.js"
math_number_all = False
math_eqref_format = "({number})"
