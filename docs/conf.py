"""Sphinx configuration: numpydoc, autosummary and a sphinx-gallery of ``examples/``."""

import os
import sys
import warnings

sys.path.insert(0, os.path.abspath(".."))
import valid_sklearn  # noqa: E402
from valid_sklearn.tables import ValidSklearnWarning  # noqa: E402

# the gallery is the first code a user copies: the package's own warning fails the build
warnings.filterwarnings("error", category=ValidSklearnWarning)

project = "valid_sklearn"
author = "the valid_sklearn developers"
copyright = "2026, the valid_sklearn developers"
release = version = valid_sklearn.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.autosummary",
    "sphinx.ext.intersphinx",
    "numpydoc",
    "sphinx_gallery.gen_gallery",
    "sphinxarg.ext",
]
autosummary_generate = True
autodoc_default_options = {"members": True, "inherited-members": False}
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False
default_role = "obj"
exclude_patterns = [
    "_build",
    "auto_examples/*.ipynb",
    "auto_examples/*.py",
    "auto_examples/*.zip",
    "auto_examples/*.md5",
    "auto_examples/*.json",
]
html_theme = "alabaster"
intersphinx_mapping = {}  # no network on the build machines: plain references only
suppress_warnings = ["ref.python"]
nitpicky = False

sphinx_gallery_conf = {
    "examples_dirs": "../examples",
    "gallery_dirs": "auto_examples",
    "filename_pattern": r"/plot_",
    "download_all_examples": False,
    "abort_on_example_error": True,
    "remove_config_comments": True,
}


def _skip_sklearn_plumbing(app, what, name, obj, skip, options):
    """The public surface only: no private or dunder members, nothing scikit-learn's base
    classes add (metadata routing, get/set_params)."""
    owner = getattr(obj, "__module__", "") or ""
    if name.startswith("_") or (name.startswith("set_") and name.endswith("_request")):
        return True
    return True if owner.startswith("sklearn") else skip


def setup(app):
    app.connect("autodoc-skip-member", _skip_sklearn_plumbing)
