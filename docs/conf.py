"""Sphinx configuration of the lapform documentation.

Build with ``python -m sphinx -W --keep-going -b html docs docs/_build/html`` and run the
examples with ``-b doctest``; ``tests/test_docs.py`` does both. Besides the standard
extensions, this file holds what keeps the pages in step with the code, with no further
dependency:

- ``.. lapform-api:: lapform.<module>`` documents the public names of one module: the
  names of ``lapform.__all__`` defined there (under ``lapform.<name>``), then the names the
  module's own ``__all__`` declares public that the top level does not re-export (under
  ``lapform.<module>.<name>``). A build warns about a name of ``lapform.__all__`` that no
  section documents.
- ``.. lapform-cli:: [subcommand]`` prints the ``--help`` text of the ``lapform`` command
  (or of one subcommand) as the parser produces it at build time. A build warns about a
  subcommand that the command-line page does not document.
- References to a public name through its defining module (``lapform.gains.Region``), by
  its bare name from another module, or to a dataclass field resolve to where the name is
  documented.
- Absolute-value bars in docstrings (``|d_i|``) are escaped, so that reStructuredText
  does not read them as substitutions.
- A docstring that cites a document the project does not contain (a ``.md`` or ``.rst``
  file) is a warning: the documentation is what a docstring should point to.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import importlib
import inspect
import io
import os
import re
import sys
from pathlib import Path

from docutils import nodes
from docutils.statemachine import StringList
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective
from sphinx.util.nodes import make_refnode

ROOT = Path(__file__).resolve().parent.parent
# build the documentation of this source tree, installed or not
sys.path.insert(0, str(ROOT))

import lapform  # noqa: E402

logger = logging.getLogger("lapform.docs")

# -- project ------------------------------------------------------------------------------

project = "lapform"
author = "the lapform developers"
copyright = "the lapform developers"
version = release = lapform.__version__

extensions = [
    "sphinx.ext.autodoc",
    "sphinx.ext.doctest",
    "sphinx.ext.mathjax",
    "numpydoc",
]

exclude_patterns = ["_build"]
nitpicky = True
# Targets outside the project (no intersphinx: the build needs no network). Each entry is
# a class named in a package docstring that this documentation cannot link to.
nitpick_ignore = [
    ("py:class", "control.StateSpace"),
    ("py:class", "networkx.DiGraph"),
    ("py:func", "scipy.ndimage.distance_transform_edt"),
    ("py:meth", "matplotlib.path.Path.contains_points"),
]

# -- autodoc and numpydoc -----------------------------------------------------------------

# the numpydoc sections give the types; signatures stay short and link-free
autodoc_typehints = "none"
autodoc_member_order = "bysource"
numpydoc_show_class_members = False
numpydoc_class_members_toctree = False

# -- doctest ------------------------------------------------------------------------------

# only the ``.. doctest::`` and ``.. testcode::`` blocks of these pages; the docstrings'
# own examples run under ``pytest --doctest-modules``
doctest_test_doctest_blocks = ""
# the examples read the scenario files beside the pages, in docs/examples
doctest_global_setup = f"""
import os
import numpy as np
import lapform
_cwd = os.getcwd()
os.chdir({str(Path(__file__).resolve().parent / "examples")!r})
"""
doctest_global_cleanup = "os.chdir(_cwd)"

# -- HTML ---------------------------------------------------------------------------------

html_theme = "alabaster"
html_title = f"lapform {release}"
html_theme_options = {
    "description": "Formation control design with the complex Laplacian",
    "fixed_sidebar": False,
}
html_show_sourcelink = False

# -- the API directive ----------------------------------------------------------------------


def _home(obj) -> str | None:
    """The module an object is documented under: ``lapform.gains._region`` → ``lapform.gains``.

    A private module of a subpackage folds into the subpackage; a private top-level
    module (``lapform._certify``) is its own section.
    """
    modname = getattr(obj, "__module__", None)
    if not modname:
        return None
    parts = modname.split(".")
    while len(parts) > 2 and parts[-1].startswith("_"):
        parts.pop()
    return ".".join(parts)


def _kind(obj) -> str:
    if inspect.isclass(obj):
        return "autoexception" if issubclass(obj, BaseException) else "autoclass"
    if callable(obj):
        return "autofunction"
    return "autodata"


def _directive(kind: str, target: str) -> list[str]:
    lines = [f".. {kind}:: {target}"]
    if kind == "autoclass":
        lines.append("   :members:")
    elif kind == "autoexception":
        lines += ["   :members:", "   :show-inheritance:"]
    return [*lines, ""]


class ApiDirective(SphinxDirective):
    """``.. lapform-api:: lapform.weights``: one module's public names."""

    required_arguments = 1
    has_content = False

    def run(self):
        modname = self.arguments[0]
        try:
            module = importlib.import_module(modname)
        except ImportError as err:
            logger.warning(
                f"lapform-api: cannot import {modname}: {err}", location=self.get_location()
            )
            return []
        self.env.note_dependency(module.__file__)
        own = list(getattr(module, "__all__", []))
        top = [
            n
            for n in lapform.__all__
            if n != "__version__" and _home(getattr(lapform, n)) == modname
        ]
        top.sort(key=lambda n: own.index(n) if n in own else len(own))
        extra = [n for n in own if n not in lapform.__all__]

        # a module whose name the top level gives to a function (lapform.certify,
        # lapform.simulate) is shown without an index entry, so the two do not collide
        attr = getattr(lapform, modname.rsplit(".", 1)[-1], None)
        lines = [f".. automodule:: {modname}"]
        if attr is not module:
            lines.append("   :no-index:")
        lines.append("")
        for name in top:
            lines += _directive(_kind(getattr(lapform, name)), f"lapform.{name}")
        if extra:
            lines += [
                ".. rubric:: Also public in this module",
                "",
                f"Not re-exported by :mod:`lapform`; import them from ``{modname}``.",
                "",
            ]
            for name in extra:
                lines += _directive(_kind(getattr(module, name)), f"{modname}.{name}")

        placed = self.env.__dict__.setdefault("lapform_api_placed", {})
        placed.setdefault(self.env.docname, set()).update(top)
        container = nodes.container()
        self.state.nested_parse(StringList(lines, source=f"<lapform-api {modname}>"), 0, container)
        return container.children


# -- the command-line directive -------------------------------------------------------------


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _help_text(argv: list[str]) -> str:
    """What ``lapform <argv> --help`` prints, 88 columns wide (argparse takes COLUMNS − 2)."""
    from lapform.cli import _parser

    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "90"
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out), contextlib.suppress(SystemExit):
            _parser().parse_args([*argv, "--help"])
    finally:
        if old is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = old
    return out.getvalue().rstrip()


class CliDirective(SphinxDirective):
    """``.. lapform-cli:: check``: the subcommand's ``--help`` text (no argument: the command's)."""

    optional_arguments = 1
    has_content = False

    def run(self):
        from lapform.cli import _parser

        argv = list(self.arguments)
        known = _subcommands(_parser())
        if argv and argv[0] not in known:
            logger.warning(
                f"lapform-cli: no subcommand {argv[0]!r}; the command has {', '.join(known)}",
                location=self.get_location(),
            )
            return []
        self.env.note_dependency(str(ROOT / "lapform" / "cli.py"))
        shown = self.env.__dict__.setdefault("lapform_cli_shown", {})
        shown.setdefault(self.env.docname, set()).update(argv)
        text = _help_text(argv)
        block = nodes.literal_block(text, text)
        block["language"] = "text"
        return [block]


# -- consistency checks ---------------------------------------------------------------------


def _purge(app, env, docname):
    for key in ("lapform_api_placed", "lapform_cli_shown"):
        env.__dict__.get(key, {}).pop(docname, None)


def _merge(app, env, docnames, other):
    for key in ("lapform_api_placed", "lapform_cli_shown"):
        mine = env.__dict__.setdefault(key, {})
        for docname, names in other.__dict__.get(key, {}).items():
            if docname in docnames:
                mine.setdefault(docname, set()).update(names)


def _check_coverage(app, env):
    placed = set().union(*env.__dict__.get("lapform_api_placed", {}).values())
    missing = [n for n in lapform.__all__ if n != "__version__" and n not in placed]
    for name in missing:
        home = _home(getattr(lapform, name))
        logger.warning(
            f"lapform.{name} is public (lapform.__all__) but the API reference has no "
            f"section for its module {home}: add '.. lapform-api:: {home}' to docs/api.rst"
        )
    from lapform.cli import _parser

    shown = set().union(*env.__dict__.get("lapform_cli_shown", {}).values())
    for name in _subcommands(_parser()):
        if name not in shown:
            logger.warning(
                f"the subcommand 'lapform {name}' is not documented: add a section with "
                f"'.. lapform-cli:: {name}' to docs/cli.rst"
            )


# -- references: public names under their defining module's path ---------------------------


def _alias_targets(target: str) -> list[str]:
    """Names a reference may mean: ``lapform.gains.Region`` is ``lapform.Region``."""
    parts = target.lstrip(".").split(".")
    if parts[0] != "lapform":
        return ["lapform." + ".".join(parts)]
    return [
        "lapform." + ".".join(parts[k:])
        for k in range(2, len(parts))
        if ".".join(parts[:k]) in sys.modules
    ]


def _find(objects, target: str) -> str | None:
    found = [name for name in _alias_targets(target) if name in objects]
    if not found and "." not in target.lstrip("."):
        suffix = "." + target.lstrip(".")
        found = [n for n in objects if n.startswith("lapform.") and n.endswith(suffix)]
        if len(found) != 1:
            return None
    return found[0] if found else None


def _field_owner(objects, target: str) -> str | None:
    """``Certificate.delay_margin``: the documented dataclass that has this field."""
    owner, _, attr = target.lstrip(".").rpartition(".")
    name = owner if owner in objects else _find(objects, owner) if owner else None
    if name is None or objects[name].objtype not in ("class", "exception"):
        return None
    modname, _, qualname = name.rpartition(".")
    cls = getattr(sys.modules.get(modname), qualname, None)
    if not dataclasses.is_dataclass(cls) or attr not in {f.name for f in dataclasses.fields(cls)}:
        return None
    return name


def _resolve_alias(app, env, node, contnode):
    """Resolve a reference to a re-exported name, a unique public name, or a field.

    Public names are documented once, under ``lapform.<name>`` (or under their module for
    names the top level does not re-export); docstrings also reach them through their
    defining module (``lapform.gains.Region``) or by their bare name from another module.
    A dataclass field (``Certificate.delay_margin``) is described in its class's
    Attributes section, so a reference to it links to the class.
    """
    if node.get("refdomain") != "py" or node.get("reftype") == "mod":
        return None
    objects = env.get_domain("py").objects
    target = node.get("reftarget", "")
    name = _find(objects, target)
    if name is None and node.get("reftype") in ("attr", "obj"):
        name = _field_owner(objects, target)
    if name is None:
        return None
    entry = objects[name]
    return make_refnode(app.builder, node["refdoc"], entry.docname, entry.node_id, contnode, name)


# -- docstrings that point outside the project ----------------------------------------------

#: A file a docstring names: ``notes.md``, ``docs/page.rst``.
_CITED_FILE = re.compile(r"(?<![\w/.-])((?:[\w.-]+/)*[\w-]+\.(?:md|rst))\b")


def _source_location(obj) -> str:
    try:
        path = Path(inspect.getsourcefile(obj)).resolve()
        line = 1 if inspect.ismodule(obj) else inspect.getsourcelines(obj)[1]
    except (TypeError, OSError):
        return ""
    try:
        path = path.relative_to(ROOT)
    except ValueError:
        pass
    return f"{path}:{line}: "


def _check_docstring(app, what, name, obj, options, lines):
    """Warn about a docstring that cites a document the project does not contain."""
    cited = {m[1] for line in lines for m in _CITED_FILE.finditer(line)}
    for path in sorted(c for c in cited if not (ROOT / c).is_file()):
        logger.warning(
            f"{_source_location(obj)}the docstring of {name} cites {path}, which is not a "
            f"file of the project; cite the documentation instead, e.g. "
            f":ref:`concepts-weights` (the section labels are in docs/concepts.rst)"
        )


# -- absolute values in docstrings ----------------------------------------------------------

# Docstrings write absolute values and norms the way they read in ``help()``: |d_i|,
# |arg λ| + τ|λ|. In reStructuredText a word between bars is a substitution reference, so
# the bars are escaped in running text; literal and math blocks, doctest blocks, inline
# literals and :math: roles are left as they are.
_VERBATIM = re.compile(r"(``.+?``|:math:`[^`]*`)")


def _escape_line(line: str) -> str:
    parts = _VERBATIM.split(line)
    parts[::2] = [re.sub(r"(?<!\\)\|", r"\\|", p) for p in parts[::2]]
    return "".join(parts)


def _escape_bars(app, what, name, obj, options, lines):
    block_indent = None  # indentation of the line that opened a literal or directive block
    opener = None
    doctest = False
    for k, line in enumerate(lines):
        text = line.strip()
        indent = len(line) - len(line.lstrip())
        if not text:
            doctest = False
            continue
        if block_indent is not None and indent > block_indent:
            continue
        block_indent = None
        if opener is not None and indent > opener:
            block_indent, opener = opener, None
            continue
        opener = None
        if text.startswith(">>>"):
            doctest = True
        if doctest:
            continue
        if text.endswith("::"):
            opener = indent
        lines[k] = _escape_line(line)


def setup(app):
    app.add_directive("lapform-api", ApiDirective)
    app.add_directive("lapform-cli", CliDirective)
    app.connect("env-purge-doc", _purge)
    app.connect("env-merge-info", _merge)
    app.connect("env-check-consistency", _check_coverage)
    app.connect("missing-reference", _resolve_alias)
    # before numpydoc rewrites the docstring
    app.connect("autodoc-process-docstring", _check_docstring, priority=100)
    # after numpydoc has turned the sections into reStructuredText
    app.connect("autodoc-process-docstring", _escape_bars, priority=600)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
