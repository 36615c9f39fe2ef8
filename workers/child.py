"""The Celery worker itself, as ``flapscope worker`` runs it in a child process:
``python -m workers.child <celery worker arguments>``."""

from __future__ import annotations

import sys


def main(argv: list[str]) -> None:
    from workers.celery_app import app

    app.worker_main(argv)


if __name__ == "__main__":
    main(sys.argv[1:])
