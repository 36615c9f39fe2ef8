"""``flapscope serve`` and ``flapscope token``: the platform's commands (entry points)."""

from __future__ import annotations

import argparse
import gc
import sys
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    SubParsers = argparse._SubParsersAction[argparse.ArgumentParser]


def _serve(args: argparse.Namespace) -> int:
    import uvicorn

    from backend.app import create_app
    from backend.migrate import upgrade
    from backend.requestid import configure_logging
    from backend.settings import get_settings
    from backend.storage import Storage

    settings = get_settings()
    configure_logging(args.log_level)
    if not args.no_migrate:
        upgrade(settings.resolved_database_url)
    try:
        Storage(settings.resolved_storage_url, settings.storage_options).prepare()
    except OSError as exc:
        print(f"error: FLAPSCOPE_STORAGE_URL {settings.resolved_storage_url}: {exc}", file=sys.stderr)
        return 2
    server = _server_class()(
        uvicorn.Config(
            create_app(settings),
            host=args.host,
            port=args.port,
            log_level=args.log_level,
            # Requests in progress get this long once a stop is asked for; then they are cancelled
            # (their long work gives up too: backend.cancel.STOPPING), so a stop is over in 10 s.
            timeout_graceful_shutdown=5,
        )
    )
    # What start-up made (modules, the app, the settings) lives as long as the server: out of
    # the collector's sight, a full collection under load scans only what requests made.
    gc.collect()
    gc.freeze()
    server.run()
    return 0


def _server_class() -> Any:
    """uvicorn's server, stopping on SIGHUP too, and telling long work to give up on a stop."""
    import signal

    import uvicorn
    from uvicorn import server as uvicorn_server

    from backend.cancel import STOPPING

    # SIGHUP (the terminal gone) stops the API as SIGTERM does: gracefully, never half-way.
    if signal.SIGHUP not in uvicorn_server.HANDLED_SIGNALS:
        uvicorn_server.HANDLED_SIGNALS = (*uvicorn_server.HANDLED_SIGNALS, signal.SIGHUP)

    class Server(uvicorn.Server):  # type: ignore[misc]
        def handle_exit(self, sig: int, frame: object) -> None:
            STOPPING.set()  # long checks in worker threads give up now
            super().handle_exit(sig, frame)

    return Server


def register_serve(subparsers: SubParsers) -> None:
    """Add ``flapscope serve``."""
    p = subparsers.add_parser(
        "serve",
        help="serve the REST API and the dashboard",
        description=(
            "Apply the database migrations, make the storage's folder or bucket if it is missing, "
            "then serve the REST API (/api/v1, documented at /docs) and the dashboard on HOST:PORT. "
            "Settings come from FLAPSCOPE_* variables and .env."
        ),
    )
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port (default 8000)")
    p.add_argument("--log-level", default="info", help="uvicorn log level (default info)")
    p.add_argument("--no-migrate", action="store_true", help="do not apply migrations at start")
    p.set_defaults(handler=_serve)


def _token_create(args: argparse.Namespace) -> int:
    from backend import tokens
    from backend.db import Database
    from backend.migrate import upgrade
    from backend.settings import get_settings

    settings = get_settings()
    upgrade(settings.resolved_database_url)
    database = Database.from_url(settings.resolved_database_url)
    try:
        with database.transaction() as db:
            token = tokens.create(db, args.name)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    finally:
        database.dispose()
    print(token)
    print(
        f"token {args.name!r} created; it is shown only this once. Send it as 'Authorization: Bearer <token>'.",
        file=sys.stderr,
    )
    return 0


def _token_list(_args: argparse.Namespace) -> int:
    from backend import repository as repo
    from backend.db import Database
    from backend.migrate import upgrade
    from backend.settings import get_settings

    settings = get_settings()
    upgrade(settings.resolved_database_url)
    database = Database.from_url(settings.resolved_database_url)
    with database.transaction() as db:
        for t in repo.list_tokens(db):
            print(f"{t.name}\tcreated {t.created_at:%Y-%m-%d %H:%M}\tlast used {t.last_used_at or 'never'}")
    database.dispose()
    return 0


def _token_revoke(args: argparse.Namespace) -> int:
    from backend import tokens
    from backend.db import Database
    from backend.settings import get_settings

    database = Database.from_url(get_settings().resolved_database_url)
    with database.transaction() as db:
        n = tokens.revoke(db, args.name)
    database.dispose()
    print(f"revoked {n} token(s) named {args.name!r}", file=sys.stderr)
    return 0 if n else 1


def register_token(subparsers: SubParsers) -> None:
    """Add ``flapscope token create|list|revoke``."""
    p = subparsers.add_parser(
        "token",
        help="create, list or revoke API tokens",
        description="API tokens for writes (and reads, with FLAPSCOPE_READS_NEED_TOKEN). Only a hash is stored.",
    )
    sub = p.add_subparsers(dest="token_command", metavar="ACTION")
    sub.required = True
    c = sub.add_parser("create", help="make a token named NAME and print it once")
    c.add_argument("name", metavar="NAME", help="who or what will use it")
    c.set_defaults(handler=_token_create)
    ls = sub.add_parser("list", help="list the tokens' names (never the tokens)")
    ls.set_defaults(handler=_token_list)
    r = sub.add_parser("revoke", help="delete every token named NAME")
    r.add_argument("name", metavar="NAME")
    r.set_defaults(handler=_token_revoke)
