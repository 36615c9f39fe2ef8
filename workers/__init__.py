"""Celery workers: the app (``celery_app``) and thin tasks (``tasks``) over backend's services."""
