"""MkDocs hook: the CLI and REST API reference pages, generated from the code at build time.

The CLI page is every ``copilot`` parser's own ``--help``, so an option's default, choices and
help are written once, in the parser. The API page is the FastAPI app's OpenAPI schema, rendered
as a table per route and shipped beside it as ``reference/openapi.json``.
"""

from __future__ import annotations

import argparse
import json
import os

from mkdocs.structure.files import File


def _parsers(parser: argparse.ArgumentParser, path: tuple[str, ...] = ("copilot",)):
    yield path, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, child in action.choices.items():
                yield from _parsers(child, (*path, name))


def cli_markdown() -> str:
    from copilot.cli import build_parser

    os.environ["COLUMNS"] = "100"  # argparse wraps to the terminal: fix the width for a stable page
    lines = ["# CLI reference", "",
             "Generated from the parsers at build time: what `copilot ... --help` prints.", ""]
    for path, parser in _parsers(build_parser()):
        lines += [f"## `{' '.join(path)}`", "", "```text", parser.format_help().rstrip(), "```", ""]
    return "\n".join(lines)


def openapi_schema() -> dict:
    from copilot.api import CopilotState, make_app
    from copilot.skills.decision import DecisionConfig, DecisionCore

    return make_app(CopilotState(DecisionCore(None, DecisionConfig(mode="nsc")))).openapi()


def api_markdown(schema: dict) -> str:
    lines = ["# REST API reference", "",
             "Generated from the app's OpenAPI schema at build time "
             "([openapi.json](openapi.json); a running co-pilot serves it at `/openapi.json` and `/docs`).", "",
             "| method | path | what it does |", "|---|---|---|"]
    for path, operations in schema["paths"].items():
        for method, operation in operations.items():
            summary = operation.get("summary") or ""
            description = (operation.get("description") or "").strip().split("\n\n")[0].replace("\n", " ")
            text = f"**{summary}**: {description}" if description else summary
            cell = text.replace("|", "\\|")
            lines.append(f"| {method.upper()} | `{path}` | {cell} |")
    return "\n".join(lines) + "\n"


def on_files(files, config):
    schema = openapi_schema()
    for path, content in (("reference/cli.md", cli_markdown()), ("reference/api.md", api_markdown(schema)),
                          ("reference/openapi.json", json.dumps(schema, indent=1))):
        files.append(File.generated(config, path, content=content))
    return files
