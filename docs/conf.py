"""Sphinx configuration of fieldscope's API reference (autodoc + numpydoc).

Built by ``.ci/run`` with warnings as errors::

    python -m sphinx -W --keep-going -b html docs docs/_build/html

The pages are made from the numpydoc docstrings of the public API. Scene models are pydantic models: their
fields are listed from the model (type, default, constraints) by autodoc_pydantic, and the numpydoc
``Parameters`` section of a model's docstring says what each field means and in which units.
"""

from __future__ import annotations

import sys
from pathlib import Path

# Document the source beside this folder, whether or not fieldscope is installed (an editable install
# points here anyway).
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

import fieldscope  # noqa: E402

project = "fieldscope"
author = "the fieldscope developers"
copyright = "2026, the fieldscope developers"
version = release = fieldscope.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.mathjax",
    "numpydoc",
    "sphinxcontrib.autodoc_pydantic",
]

exclude_patterns = ["_build", "gallery"]
# Docstrings mark code with ``double backquotes``; a single-backquoted name is a cross-reference.
default_role = "py:obj"

# autodoc: members in source order, type hints in the signature (the docstrings give units and meaning).
autodoc_member_order = "bysource"
autodoc_typehints = "signature"
autodoc_preserve_defaults = True
# ``where`` is the models' prefix for error messages (``camera.zoom: ...``), not a setting.
autodoc_default_options = {"exclude-members": "where"}

# numpydoc: the pages list the members they document themselves (api.rst); numpydoc's own member tables
# would repeat every inherited pydantic method.
numpydoc_show_class_members = False
numpydoc_show_inherited_class_members = False
numpydoc_class_members_toctree = False
numpydoc_attributes_as_param_list = True

# autodoc_pydantic: a model's fields with their types, defaults and constraints, in source order, under its
# docstring (whose numpydoc Parameters say what each field means and its units); no JSON schema, config or
# validator listings, and no parameter list in the signature (the fields follow).
autodoc_pydantic_model_show_json = False
autodoc_pydantic_model_show_config_summary = False
autodoc_pydantic_model_show_validator_summary = False
autodoc_pydantic_model_show_validator_members = False
autodoc_pydantic_model_show_field_summary = False
autodoc_pydantic_model_member_order = "bysource"
autodoc_pydantic_model_signature_prefix = "model"
autodoc_pydantic_field_list_validators = False
autodoc_pydantic_field_show_constraints = True
autodoc_pydantic_field_show_alias = False

html_theme = "alabaster"
html_title = f"fieldscope {release}"
