"""The README's tables stay true to the code: every command of the CLI and every route of
the API appears in one of its tables."""

import re
from pathlib import Path

from core.cli import build_parser
from server.app import ServeConfig, create_app

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
TABLE_ROWS = "\n".join(line for line in README.splitlines() if line.startswith("|"))
DOCS_ROUTES = ("/docs", "/redoc", "/openapi.json", "/static-offline-docs", "/docs/oauth2-redirect")


def _norm(path: str) -> str:
    return re.sub(r"\{[^}]*\}", "{}", path)


def test_every_command_is_in_the_commands_table():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    missing = [name for name in sub.choices if f"`stribeck {name}" not in TABLE_ROWS]
    assert not missing, f"commands missing from the README's table: {missing}"


def test_every_route_is_in_an_endpoint_table():
    app = create_app(ServeConfig())
    rows = _norm(TABLE_ROWS)
    missing = []
    for route in app.routes:
        path = getattr(route, "path", "")
        if not path.startswith(("/api", "/ws")) or path.startswith(DOCS_ROUTES):
            continue
        if not re.search(re.escape(_norm(path)) + r"(?![A-Za-z0-9_/{}])", rows):
            missing.append(path)
    assert not missing, f"routes missing from the README's tables: {missing}"


def test_every_flag_says_what_it_does():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    bare = [
        f"{name} {'/'.join(a.option_strings) or a.dest}"
        for name, sp in sub.choices.items()
        for a in sp._actions
        if a.dest != "help" and not a.help
    ]
    assert not bare, f"flags without a help text: {bare}"
