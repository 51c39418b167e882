"""Sphinx configuration of vomkit's documentation site (``docs/building.md`` says how to build).

Sphinx reads the docstrings (autodoc, napoleon), the Markdown pages (myst-parser: the method
page is ``docs/method.md`` itself) and the command line's parser (``_ext/vomkit_docs.py``);
sphinx-gallery runs every script in ``examples/`` and keeps the pictures they make.
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE / "_ext"))
sys.path.insert(0, str(ROOT / "src"))

import vomkit  # noqa: E402

project = "vomkit"
author = "the vomkit authors"
release = version = vomkit.__version__
copyright = "vomkit authors, MIT licence"

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.napoleon",
    "sphinx.ext.mathjax",
    "myst_parser",
    "sphinx_gallery.gen_gallery",
    "vomkit_docs",
]
source_suffix = {".rst": "restructuredtext", ".md": "markdown"}
root_doc = "index"
exclude_patterns = ["_build", "notebooks", "README.md", "auto_examples/*.ipynb"]
templates_path: list[str] = []

html_theme = "furo"
html_title = f"vomkit {release}"
html_static_path: list[str] = []

myst_heading_anchors = 3
myst_enable_extensions = ["deflist"]  # the glossary of docs/method.md
suppress_warnings = ["myst.xref_missing"]  # included files link to repository files, not pages

autodoc_member_order = "bysource"
autodoc_typehints = "description"
autodoc_default_options = {"members": True, "show-inheritance": False}
napoleon_use_ivar = True  # dataclass "Attributes:" as fields, not a second description
napoleon_numpy_docstring = True
napoleon_google_docstring = True

# The gallery: its examples render small pictures (256 px), so that the site builds in CI in
# well under a minute once the kernels are compiled.
sphinx_gallery_conf = {
    "examples_dirs": str(ROOT / "examples"),
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "image_scrapers": ("vomkit_docs.scraper",),
    "reset_modules": (),  # nothing to reset between examples, and no matplotlib to import
    "capture_repr": (),
    "download_all_examples": False,
    "plot_gallery": "True",
    "abort_on_example_error": True,
    "only_warn_on_example_error": False,
    "remove_config_comments": True,
    "within_subsection_order": "FileNameSortKey",
    "show_memory": False,
    "min_reported_time": 10**9,
}
