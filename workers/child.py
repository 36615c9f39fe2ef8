"""The Celery worker itself, as ``flapscope worker`` runs it in a child process:
``python -m workers.child <celery worker arguments>``."""

from __future__ import annotations

import sys


def main(argv: list[str]) -> None:
    import os

    from backend.settings import get_settings
    from workers.celery_app import app

    # Processing yields the CPU to the API's reads where both share a machine (the demo, one box):
    # on a machine of its own a worker loses nothing by it. Its pool processes inherit it.
    nice = get_settings().worker_nice
    if nice:
        os.nice(nice)
    app.worker_main(argv)


if __name__ == "__main__":
    main(sys.argv[1:])
