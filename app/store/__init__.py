"""The job store: engines, tables, the compressed JSON column type, migrations runner and the queue."""
