"""Worker processes: the job loop (loop.py) and their supervision (processes.py)."""
