"""Server-rendered pages under /ui/ (jobs, submit, one job); every data access goes through the queue dependency."""
