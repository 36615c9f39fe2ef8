"""``flapscope worker``: a Celery worker on the configured broker, supervised
(:mod:`workers.supervisor`: restarted when it dies, stopped within 10 s, and the sweep that
sends again what a fault lost)."""

from __future__ import annotations

import argparse


def _run_worker(args: argparse.Namespace) -> int:
    from backend.settings import get_settings
    from workers.supervisor import Supervisor

    settings = get_settings()
    settings.ensure_broker_folders()
    argv = [
        "worker",
        f"--loglevel={args.loglevel}",
        f"--queues={args.queues or settings.queue}",
        f"--pool={args.pool}",
    ]
    if args.concurrency:
        argv.append(f"--concurrency={args.concurrency}")
    if args.hostname:
        argv.append(f"--hostname={args.hostname}")
    if settings.resolved_broker_url.startswith("filesystem"):
        # No fan-out on the filesystem transport: workers cannot talk to each other.
        argv += ["--without-mingle", "--without-gossip", "--without-heartbeat"]
    extra = list(args.celery_args)
    argv += extra[1:] if extra[:1] == ["--"] else extra
    return Supervisor(argv, settings, restart=not args.no_restart).run()


def register_worker(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``flapscope worker``."""
    p = subparsers.add_parser(
        "worker",
        help="run a Celery worker that processes uploaded and streamed sessions",
        description=(
            "Run a Celery worker on FLAPSCOPE_BROKER_URL (default: the filesystem broker under "
            "var/broker), against FLAPSCOPE_DATABASE_URL and FLAPSCOPE_STORAGE_URL. Run as many "
            "as you like, on as many machines as share the broker, database and storage. "
            "The Celery worker runs as a child process: started again if it dies, stopped within "
            "10 s on SIGTERM, SIGINT or SIGHUP; beside it, every FLAPSCOPE_RECONCILE_EVERY_S, a sweep "
            "sends again the work of jobs that no worker is on and the broker holds nothing of. "
            "Arguments after '--' go to `celery worker` unchanged."
        ),
    )
    p.add_argument(
        "--concurrency", "-c", type=int, default=0, help="worker processes (default: one per core)"
    )
    p.add_argument("--queues", "-Q", default="", help="queues to read (default: FLAPSCOPE_QUEUE)")
    p.add_argument("--pool", default="prefork", choices=("prefork", "solo", "threads"), help="Celery pool")
    p.add_argument("--loglevel", "-l", default="info", help="log level (default info)")
    p.add_argument("--hostname", "-n", default="", help="worker node name")
    p.add_argument(
        "--no-restart",
        action="store_true",
        help="do not start the Celery worker again when it dies (an outer supervisor does)",
    )
    p.add_argument("celery_args", nargs=argparse.REMAINDER, help="more `celery worker` options after --")
    p.set_defaults(handler=_run_worker)
