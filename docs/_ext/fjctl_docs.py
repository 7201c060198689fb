"""Sphinx helpers of the fjctl documentation.

* ``.. sympy-math::`` runs a few lines of Python at build time and renders
  the SymPy expression they leave in ``expr`` as display math, so that the
  Theory page shows what :mod:`fjctl.symbolic` derives instead of retyped
  formulas.  Code in the directives of one page shares a namespace, in page
  order.
* ``.. fjctl-run::`` runs Python at build time and shows its printed output
  as a literal block (tables of signal names, stability margins, ...).
* On ``builder-inited``, the help texts of the ``fjctl`` command and the
  reproduction report (when one is available) are written to include files
  under ``gen_modules/``.
* Module docstrings are rendered as written: numpydoc knows only the
  function and class sections, and would drop a module's own sections.
* :func:`example_order` orders the gallery.
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path
from typing import Any

from docutils import nodes
from docutils.parsers.rst import directives
from docutils.statemachine import StringList
from sphinx.application import Sphinx
from sphinx.directives.patches import MathDirective
from sphinx.util import logging
from sphinx.util.docutils import SphinxDirective

logger = logging.getLogger(__name__)

DOCS = Path(__file__).resolve().parents[1]
GENERATED = DOCS / "gen_modules"

#: Gallery order: the paper's story first, then the extensions.
EXAMPLE_ORDER = (
    "plot_quickstart.py",
    "plot_chattering_switching_gain.py",
    "plot_ekf_comparison.py",
    "plot_controller_comparison.py",
    "plot_three_link_arm.py",
    "plot_jacobian_47_vs_exact.py",
    "plot_saturation_functions.py",
    "plot_stability_conditions.py",
)


def example_order(filename: str) -> tuple[int, str]:
    """Sort key of sphinx-gallery's ``within_subsection_order``."""
    name = os.path.basename(filename)
    index = EXAMPLE_ORDER.index(name) if name in EXAMPLE_ORDER else len(EXAMPLE_ORDER)
    return index, name


# -- build-time code ------------------------------------------------------------------


def _namespace(directive: SphinxDirective) -> dict[str, Any]:
    """The code namespace of the current page (shared by its directives)."""
    spaces = directive.env.temp_data.setdefault("fjctl_namespaces", {})
    if directive.env.docname not in spaces:
        spaces[directive.env.docname] = {
            "__name__": "fjctl_docs_page",
            "decimals": decimals,
            "latex": latex,
        }
    return spaces[directive.env.docname]


def _run(directive: SphinxDirective, code: str) -> tuple[dict[str, Any], str]:
    namespace = _namespace(directive)
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, f"<{directive.env.docname}:{directive.lineno}>", "exec"), namespace)
    return namespace, out.getvalue()


#: LaTeX names of fjctl's symbol names: ``dq0`` is ``\dot q_{0}`` and so on.
_SYMBOL_PATTERNS = (
    (re.compile(r"^dtheta(\d+)$"), r"\dot\theta_{{{0}}}"),
    (re.compile(r"^theta(\d+)$"), r"\theta_{{{0}}}"),
    (re.compile(r"^dq(\d+)$"), r"\dot q_{{{0}}}"),
    (re.compile(r"^q(\d+)$"), r"q_{{{0}}}"),
    (re.compile(r"^dZ(\d+)$"), r"\dot Z_{{{0}}}"),
    (re.compile(r"^Z(\d+)$"), r"Z_{{{0}}}"),
    (re.compile(r"^u_s(\d+)$"), r"u_{{s,{0}}}"),
    (re.compile(r"^u_f(\d+)$"), r"u_{{f,{0}}}"),
    (re.compile(r"^eta(\d+)$"), r"\eta_{{{0}}}"),
    (re.compile(r"^u(\d+)$"), r"u_{{{0}}}"),
    (re.compile(r"^lc(\d+)$"), r"l_{{c,{0}}}"),
)


def latex(expr: Any, **kwargs: Any) -> str:
    """``sympy.latex`` with fjctl's symbol names typeset as in the paper."""
    import sympy as sp

    names = {}
    for sym in getattr(expr, "free_symbols", ()):
        for pattern, template in _SYMBOL_PATTERNS:
            match = pattern.match(sym.name)
            if match:
                names[sym] = template.format(*match.groups())
                break
    kwargs.setdefault("mat_delim", "[")
    kwargs.setdefault("full_prec", False)
    kwargs.setdefault("mat_str", "matrix")
    return sp.latex(expr, symbol_names=names, **kwargs)


def decimals(expr: Any, digits: int = 6) -> Any:
    """``expr`` with its non-integer rationals as decimals (printed coefficients)."""
    import sympy as sp

    reps = {r: sp.Float(r, digits) for r in expr.atoms(sp.Rational) if not r.is_Integer}
    return expr.xreplace(reps)


class SympyMath(MathDirective):
    """Display math from a SymPy expression computed at build time.

    The content is Python; it must leave the expression in ``expr`` (or a
    finished LaTeX string in ``tex``).  ``:lhs:`` is LaTeX put in front of
    it, e.g. ``h_s =``.
    """

    has_content = True
    required_arguments = 0
    optional_arguments = 0
    option_spec = {
        **MathDirective.option_spec,
        "lhs": directives.unchanged,
        "tag": directives.unchanged,
        "show-code": directives.flag,
    }

    def run(self) -> list[nodes.Node]:
        code = "\n".join(self.content)
        namespace, _ = _run(self, code)
        shown: list[nodes.Node] = []
        if "show-code" in self.options:
            shown.append(nodes.literal_block(code, code, language="python"))
        if namespace.get("tex") is not None:
            body = str(namespace.pop("tex"))
        else:
            body = latex(namespace.pop("expr"))
        namespace.pop("expr", None)
        text = f"{self.options.get('lhs', '')} {body}".strip()
        if "tag" in self.options:
            # The paper's equation number; MathJax places it like a label.
            text = rf"\[ {text} \tag{{{self.options['tag']}}} \]"
            self.options["nowrap"] = True
        self.content = StringList([text], source=self.content.source(0))
        self.arguments = []
        return shown + super().run()


class FjctlRun(SphinxDirective):
    """Run Python at build time and show what it prints.

    ``:show-code:`` shows the code too; ``:rst:`` parses the printed text as
    reStructuredText (for tables generated from the package itself).
    """

    has_content = True
    option_spec = {"show-code": directives.flag, "rst": directives.flag}

    def run(self) -> list[nodes.Node]:
        code = "\n".join(self.content)
        _, printed = _run(self, code)
        out: list[nodes.Node] = []
        if "show-code" in self.options:
            out.append(nodes.literal_block(code, code, language="python"))
        text = printed.rstrip("\n")
        if "rst" in self.options:
            container = nodes.container()
            lines = StringList(text.splitlines(), source=f"<{self.env.docname} fjctl-run>")
            self.state.nested_parse(lines, self.content_offset, container)
            out.extend(container.children)
        else:
            out.append(nodes.literal_block(text, text, language="text"))
        return out


# -- include files written before reading ------------------------------------------------


def _help(*args: str) -> str | None:
    """``fjctl <args> --help``, or None if the command does not exist."""
    proc = subprocess.run(
        [sys.executable, "-m", "fjctl", *args, "--help"],
        capture_output=True,
        text=True,
        env={**os.environ, "COLUMNS": "88"},
        check=False,
    )
    return proc.stdout if proc.returncode == 0 else None


def _literal(text: str) -> str:
    return "::\n\n" + textwrap.indent(text.rstrip("\n"), "    ") + "\n"


def _write_cli_help() -> bool:
    """Write ``gen_modules/cli_*.inc``; return whether ``fjctl reproduce`` exists."""
    top = _help() or "(the fjctl command is not installed)\n"
    (GENERATED / "cli_fjctl.inc").write_text(_literal(top))
    derive = _help("derive") or "(not available)\n"
    (GENERATED / "cli_derive.inc").write_text(_literal(derive))
    reproduce = _help("reproduce")
    if reproduce is None:
        text = (
            ".. note::\n\n   This installation of fjctl has no ``reproduce`` command yet; "
            "its help text appears here when it does.\n"
        )
    else:
        text = _literal(reproduce)
    (GENERATED / "cli_reproduce.inc").write_text(text)
    return reproduce is not None


#: Where a quick reproduction goes when the build is asked to run one.
QUICK_REPRODUCTION = DOCS / "_build" / "reproduction-quick"


def _report_source() -> Path | None:
    """A reproduction report to include.

    ``$FJCTL_DOCS_REPORT`` if set; else, with ``FJCTL_DOCS_REPRODUCE=quick``,
    the report of a ``fjctl reproduce --quick`` run made now; else a report
    found in ``docs/_static/reproduction/`` or in ``section7/`` (the default
    output directory of ``fjctl reproduce``).
    """
    env = os.environ.get("FJCTL_DOCS_REPORT")
    if env:
        return Path(env)
    if os.environ.get("FJCTL_DOCS_REPRODUCE", "") == "quick":
        logger.info("running fjctl reproduce --quick for the report (this takes minutes)")
        subprocess.run(
            [sys.executable, "-m", "fjctl", "reproduce", "--quick", "--formats", "png",
             "--out", str(QUICK_REPRODUCTION)],
            check=True,
        )
        return QUICK_REPRODUCTION / "report.md"
    for path in (
        DOCS / "_static" / "reproduction" / "report.md",
        DOCS.parent / "section7" / "report.md",
    ):
        if path.is_file():
            return path
    return None


def _write_report() -> None:
    path = _report_source()
    target = GENERATED / "report.inc"
    if path is None:
        target.write_text(
            ".. note::\n\n"
            "   No reproduction report was found when this page was built.  Run\n"
            "   ``fjctl reproduce`` and rebuild the documentation to include its\n"
            "   verdicts here (or point ``FJCTL_DOCS_REPORT`` at a ``report.md``, or\n"
            "   build with ``FJCTL_DOCS_REPRODUCE=quick`` to make a shortened run first).\n"
        )
        return
    text = path.read_text()
    # the repository-relative path when the report is in the source tree
    root = DOCS.parent.resolve()
    shown = path.resolve().relative_to(root) if path.resolve().is_relative_to(root) else path
    target.write_text(
        f"From ``{shown}``, read when this page was built.\n\n"
        + _report_summary(text)
        + "\n.. rubric:: The full report\n\n"
        + _literal(text)
    )


def _md_inline(text: str) -> str:
    """Markdown inline code to reStructuredText (bold is the same in both)."""
    return re.sub(r"(?<!`)`([^`]+)`(?!`)", r"``\1``", text)


def _report_summary(markdown: str) -> str:
    """The report's opening paragraphs and its verdict table, as reStructuredText."""
    lines = markdown.splitlines()
    out: list[str] = []
    table: list[list[str]] = []
    for line in lines:
        if line.startswith("## "):
            break  # the claims follow; they stay in the full report
        if line.startswith("|"):
            cells = [c.strip() for c in line.strip().strip("|").split("|")]
            if not all(set(c) <= set("-: ") for c in cells):
                table.append(cells)
        elif line.startswith("# "):
            continue
        elif not table:
            out.append(_md_inline(line))
    if len(table) > 1 and all(len(row) == len(table[0]) for row in table):
        out += ["", ".. list-table::", "   :header-rows: 1", ""]
        for row in table:
            out.append(f"   * - {_md_inline(row[0])}")
            out += [f"     - {_md_inline(cell)}" for cell in row[1:]]
    return "\n".join(out) + "\n"


# -- API pages --------------------------------------------------------------------------

#: Sections of the API reference; public modules not listed land in the last.
API_GROUPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("Robots and derivations",
     ("fjctl.models", "fjctl.robot", "fjctl.urdf", "fjctl.symbolic", "fjctl.derive")),
    ("Blocks",
     ("fjctl.plant", "fjctl.reference", "fjctl.saturation", "fjctl.rbf", "fjctl.laws",
      "fjctl.smc", "fjctl.gains", "fjctl.gain_design", "fjctl.ekf", "fjctl.baselines",
      "fjctl.signals",
      "fjctl.blocks", "fjctl.contract")),
    ("Diagrams, simulation and measures",
     ("fjctl.closedloop", "fjctl.fused", "fjctl.foreign", "fjctl.integrators",
      "fjctl.metrics")),
    ("Reproduction and command line", ("fjctl.experiments", "fjctl.cli")),
    ("Scenarios and studies", ("fjctl.scenario", "fjctl.studies")),
    ("Deployment", ("fjctl.export",)),
)


def _public_modules() -> list[str]:
    """Public fjctl modules whose names are not all re-exported by their package.

    (A module whose ``__all__`` its parent package re-exports, like the
    submodules of :mod:`fjctl.symbolic`, is documented through the package.)
    """
    import importlib
    import pkgutil

    import fjctl

    names = []
    for info in pkgutil.walk_packages(fjctl.__path__, prefix="fjctl."):
        parts = info.name.split(".")
        if any(p.startswith("_") for p in parts) or ".templates" in info.name:
            continue
        module = importlib.import_module(info.name)
        parent = importlib.import_module(info.name.rsplit(".", 1)[0])
        exported = getattr(module, "__all__", None)
        if parent is not fjctl and exported is not None and all(
            getattr(parent, n, None) is getattr(module, n) for n in exported
        ):
            continue
        names.append(info.name)
    return names


def _kinds(module: Any) -> dict[str, list[str]]:
    import inspect

    kinds: dict[str, list[str]] = {"data": [], "classes": [], "exceptions": [], "functions": []}
    for name in getattr(module, "__all__", ()):
        obj = getattr(module, name)
        if inspect.ismodule(obj) or (name.startswith("__") and name.endswith("__")):
            continue
        if inspect.isclass(obj):
            kinds["exceptions" if issubclass(obj, BaseException) else "classes"].append(name)
        elif callable(obj):
            kinds["functions"].append(name)
        else:
            kinds["data"].append(name)
    return kinds


def _module_page(modname: str) -> str:
    import importlib

    module = importlib.import_module(modname)
    kinds = _kinds(module)
    title = f"``{modname}``"
    lines = [title, "=" * len(title), "", f".. automodule:: {modname}", "",
             f".. currentmodule:: {modname}", ""]
    everything = kinds["classes"] + kinds["exceptions"] + kinds["functions"] + kinds["data"]
    if everything:
        lines += ["Summary", "-------", "", ".. autosummary::", "   :nosignatures:", ""]
        lines += [f"   {name}" for name in everything] + [""]
    sections = (
        ("Constants", "data", ".. autodata:: {}\n   :no-value:"),
        ("Classes", "classes", ".. autoclass:: {}\n   :members:\n   :show-inheritance:"),
        ("Exceptions", "exceptions", ".. autoexception:: {}"),
        ("Functions", "functions", ".. autofunction:: {}"),
    )
    for heading, key, template in sections:
        if kinds[key]:
            lines += [heading, "-" * len(heading), ""]
            for name in kinds[key]:
                lines += [template.format(name), ""]
    return "\n".join(lines)


def _summary_line(modname: str) -> str:
    import importlib

    doc = (importlib.import_module(modname).__doc__ or "").strip().splitlines()
    return doc[0].rstrip(".") if doc else ""


def _top_level() -> list[str]:
    """The ``fjctl`` package: its re-exports, as aliases of their home objects."""
    import inspect

    import fjctl

    lines = [".. py:module:: fjctl", "", "``fjctl``", "---------", "",
             "``import fjctl`` gives the most used names; each is documented in its module.",
             "SymPy is not imported.", ""]
    for name in fjctl.__all__:
        obj = getattr(fjctl, name)
        if inspect.ismodule(obj):
            lines += [f"``fjctl.{name}``", f"    The module :mod:`{obj.__name__}`.", ""]
        elif name == "__version__":
            lines += [".. py:data:: __version__", "",
                      f"   The version of fjctl, ``{fjctl.__version__!r}``.", ""]
        elif f"fjctl.{name}" in sys.modules:
            # The name shadows the module of the same name: no second object.
            home = f"{obj.__module__}.{obj.__qualname__}"
            lines += [f"``fjctl.{name}``", f"    Alias of :func:`{home}` (the module is "
                      f":mod:`fjctl.{name}`).", ""]
        else:
            home = f"{obj.__module__}.{obj.__qualname__}"
            if inspect.isclass(obj):
                directive = "exception" if issubclass(obj, BaseException) else "class"
                role = "exc" if directive == "exception" else "class"
            else:
                directive, role = "function", "func"
            lines += [f".. py:{directive}:: {name}", "   :no-index-entry:", "",
                      f"   Alias of :{role}:`{home}`.", ""]
    return lines


def _write_api() -> None:
    modules = _public_modules()
    groups = []
    for title, group in API_GROUPS:
        # A listed package brings its own public submodules along.
        members = [m for m in modules if any(m == g or m.startswith(g + ".") for g in group)]
        members.sort(key=lambda m: next(i for i, g in enumerate(group)
                                        if m == g or m.startswith(g + ".")))
        groups.append((title, members))
    grouped = {m for _, members in groups for m in members}
    others = [m for m in modules if m not in grouped]
    if others:
        groups.append(("Other modules", others))
    lines = []
    for title, members in groups:
        if not members:
            continue
        lines += [title, "-" * len(title), "", ".. list-table::", "   :widths: 30 70", ""]
        for modname in members:
            lines += [f"   * - :mod:`{modname}`", f"     - {_summary_line(modname)}"]
        lines += [""]
    lines += _top_level()
    lines += [".. toctree::", "   :hidden:", ""]
    for _, members in groups:
        lines += [f"   gen_modules/{modname}" for modname in members]
        for modname in members:
            page = GENERATED / f"{modname}.rst"
            text = _module_page(modname)
            if not page.exists() or page.read_text() != text:
                page.write_text(text)
    (GENERATED / "api.inc").write_text("\n".join(lines) + "\n")


def _builder_inited(app: Sphinx) -> None:
    GENERATED.mkdir(exist_ok=True)
    _write_api()
    has_reproduce = _write_cli_help()
    app.config.html_context["fjctl_has_reproduce"] = has_reproduce
    _write_report()


# -- module docstrings as written -------------------------------------------------------

_STASH = "_fjctl_module_docstrings"


def _stash_module_doc(
    app: Sphinx, what: str, name: str, obj: Any, options: Any, lines: list[str]
) -> None:
    if what == "module":
        getattr(app, _STASH)[name] = list(lines)


def _restore_module_doc(
    app: Sphinx, what: str, name: str, obj: Any, options: Any, lines: list[str]
) -> None:
    stash = getattr(app, _STASH)
    if what == "module" and name in stash:
        lines[:] = stash.pop(name)


def setup(app: Sphinx) -> dict[str, Any]:
    setattr(app, _STASH, {})
    app.add_directive("sympy-math", SympyMath)
    app.add_directive("fjctl-run", FjctlRun)
    app.connect("builder-inited", _builder_inited)
    # numpydoc connects at the default priority 500: stash before it, restore after.
    app.connect("autodoc-process-docstring", _stash_module_doc, priority=100)
    app.connect("autodoc-process-docstring", _restore_module_doc, priority=900)
    return {"version": "0.1", "parallel_read_safe": False, "parallel_write_safe": True}
