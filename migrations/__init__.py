"""Alembic migrations of the job store (run with ``mrs migrate`` or :func:`app.migrate.upgrade`)."""
