"""Muscle redundancy service: HTTP API (http), job store and queue (store), workers (worker), the mrs command (cli)."""
