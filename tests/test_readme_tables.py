"""The tables stay true to the code: every command of the CLI, with each of its flags, has a
row in the README's Commands table (the docs' Commands page includes that table), and every
route of the API appears in the endpoint table of docs/api.md."""

import re
from pathlib import Path

import fastapi.routing

from stribeck.cli import build_parser
from stribeck.server.app import ServeConfig, create_app

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
COMMANDS = README.split("\n## Commands\n", 1)[1].split("\n## ", 1)[0]
COMMAND_ROWS = [line for line in COMMANDS.splitlines() if line.startswith("| `stribeck")]
API = (ROOT / "docs" / "api.md").read_text()
ENDPOINT_ROWS = "\n".join(line for line in API.splitlines() if line.startswith("|"))
DOCS_ROUTES = ("/docs", "/redoc", "/openapi.json", "/static-offline-docs", "/docs/oauth2-redirect")


def _norm(path: str) -> str:
    return re.sub(r"\{[^}]*\}", "{}", path)


def _subcommands():
    parser = build_parser()
    return next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction").choices


def _rows_of(name: str) -> str:
    """The rows whose command column names ``stribeck NAME`` (a row may name two forms)."""
    return " ".join(row for row in COMMAND_ROWS if re.search(rf"`stribeck {re.escape(name)}[ `]", row.split("` |")[0]))


def test_every_command_is_in_the_commands_table():
    missing = [name for name in _subcommands() if not _rows_of(name)]
    assert not missing, f"commands missing from the README's Commands table: {missing}"


def test_every_flag_is_in_its_commands_row():
    """``--json`` is said once above the table; every other flag is in its command's row."""
    missing = [
        f"{name} {option}"
        for name, sp in _subcommands().items()
        for a in sp._actions
        for option in a.option_strings[-1:]
        if option.startswith("--")
        and option not in ("--help", "--json")
        and not re.search(re.escape(option) + r"(?![A-Za-z0-9-])", _rows_of(name))
    ]
    assert not missing, f"flags missing from their row of the README's Commands table: {missing}"
    assert "Each takes `--json`" in COMMANDS


def test_the_commands_page_includes_the_readme_table():
    """docs/cli.md shows the README's table through pymdownx.snippets, between these markers."""
    assert '--8<-- "README.md:commands"' in (ROOT / "docs" / "cli.md").read_text().splitlines()
    start, end = COMMANDS.index("<!-- --8<-- [start:commands] -->"), COMMANDS.index("<!-- --8<-- [end:commands] -->")
    assert all(start < COMMANDS.index(row) < end for row in COMMAND_ROWS)


def test_every_route_is_in_an_endpoint_table():
    app = create_app(ServeConfig())
    rows = _norm(ENDPOINT_ROWS)
    missing = []
    paths = [c.path for c in fastapi.routing.iter_route_contexts(app.routes)]  # the routes inside the routers
    assert any(p.startswith("/api") for p in paths) and "/ws" in paths
    for path in paths:
        if not path.startswith(("/api", "/ws")) or path.startswith(DOCS_ROUTES):
            continue
        if not re.search(re.escape(_norm(path)) + r"(?![A-Za-z0-9_/{}])", rows):
            missing.append(path)
    assert not missing, f"routes missing from the endpoint table of docs/api.md: {missing}"


def test_every_flag_says_what_it_does():
    bare = [
        f"{name} {'/'.join(a.option_strings) or a.dest}"
        for name, sp in _subcommands().items()
        for a in sp._actions
        if a.dest != "help" and not a.help
    ]
    assert not bare, f"flags without a help text: {bare}"
