"""Sphinx pieces of vomkit's documentation site.

- ``.. vomkit-cli::``: every command of ``vomkit`` with its usage and options, generated from
  the argparse parser at build time (:func:`cli_rst`), so the page cannot drift from the
  command line.
- :func:`scraper`: sphinx-gallery's image scraper for vomkit objects. After each code block
  it takes every new value in the example's namespace that Jupyter would show as a picture
  (``_repr_png_``: a :class:`vomkit.Frame`, a :class:`vomkit.Figure`) and writes its PNG.
"""

from __future__ import annotations

import argparse
import re

from docutils.parsers.rst import Directive
from docutils.statemachine import StringList
from sphinx.util.nodes import nested_parse_with_titles


def _subcommands(parser: argparse.ArgumentParser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            helps = {a.dest: a.help for a in action._choices_actions}
            for name, sub in action.choices.items():
                yield name, helps.get(name) or "", sub


def _option_text(action: argparse.Action) -> str:
    if action.option_strings:
        names = ", ".join(action.option_strings)
        if action.nargs != 0:
            metavar = action.metavar or (
                "{" + ",".join(map(str, action.choices)) + "}" if action.choices else None
            )
            names += " " + (metavar or action.dest.upper())
        return names
    return action.metavar or action.dest


def _escape(text: str) -> str:
    return re.sub(r"([*`|\\_])", r"\\\1", text)


def _help(action: argparse.Action, parser: argparse.ArgumentParser) -> str:
    text = action.help or ""
    if "%(" in text:
        text = text % {**vars(action), "prog": parser.prog, "default": action.default}
    if action.choices and action.metavar and not any(str(c) in text for c in action.choices):
        text += " (one of: " + ", ".join(map(str, action.choices)) + ")"
    return " ".join(text.split())


def cli_rst(parser: argparse.ArgumentParser) -> list[str]:
    """reStructuredText for every subcommand of ``parser``: a section each, its usage as a
    literal block and its options as a table per argument group."""
    lines: list[str] = []
    for name, summary, sub in _subcommands(parser):
        title = f"vomkit {name}"
        lines += [f".. _cli-{name}:", "", title, "-" * len(title), ""]
        if summary:
            lines += [_escape(summary[0].upper() + summary[1:]) + ".", ""]
        usage = sub.format_usage().strip().removeprefix("usage: ")
        lines += ["::", ""] + ["    " + u for u in usage.splitlines()] + [""]
        for group in sub._action_groups:
            actions = [a for a in group._group_actions if a.help != argparse.SUPPRESS]
            actions = [a for a in actions if not isinstance(a, argparse._HelpAction)]
            if not actions:
                continue
            heading = {"positional arguments": "arguments", "options": "options"}.get(
                group.title or "", group.title or "options"
            )
            lines += [f".. list-table:: {_escape(heading)}", "   :widths: 35 65", ""]
            for action in actions:
                lines += [
                    f"   * - ``{_option_text(action)}``",
                    f"     - {_escape(_help(action, sub)) or ' '}",
                ]
            lines += [""]
    return lines


class CliDirective(Directive):
    """``.. vomkit-cli::``: the reference of every ``vomkit`` command."""

    has_content = False

    def run(self):
        from docutils import nodes

        from vomkit.cli.parser import build_parser

        container = StringList(cli_rst(build_parser()), source="vomkit.cli.parser")
        section = nodes.section()
        section.document = self.state.document
        nested_parse_with_titles(self.state, container, section)
        return section.children


def scraper(block, block_vars, gallery_conf):
    """sphinx-gallery image scraper: the PNG of each new picture-like value (see module)."""
    from sphinx_gallery.scrapers import figure_rst

    namespace = block_vars["example_globals"]
    seen = namespace.setdefault("__vomkit_shown__", [])
    rst = []
    for value in list(namespace.values()):
        if not hasattr(value, "_repr_png_") or isinstance(value, type):
            continue
        if any(value is s for s in seen):
            continue
        seen.append(value)
        path = next(block_vars["image_path_iterator"])
        data = value._repr_mimebundle_()[0] if hasattr(value, "_repr_mimebundle_") else {}
        with open(path, "wb") as f:
            f.write(data.get("image/png") or value._repr_png_())
        rst.append(figure_rst([path], gallery_conf["src_dir"], data.get("text/plain", "")))
    return "".join(rst)


def setup(app):
    app.add_directive("vomkit-cli", CliDirective)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
