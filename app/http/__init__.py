"""The HTTP API: app factory, routes, request/response schemas, error handlers, body limit, CSV export."""
