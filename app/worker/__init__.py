"""Worker processes: the job loop (loop.py), the solve processes it runs each job in (child.py), how a solve's end
becomes the job's (outcomes.py), an import job's OpenSim files (importing.py), and their supervision (processes.py)."""
