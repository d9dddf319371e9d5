"""The numerical core: problems, methods and their transcription to IPOPT (casadi and numpy only).

OpenBLAS (numpy's, and the one MUMPS uses inside IPOPT) runs one thread unless the user set
``OPENBLAS_NUM_THREADS``: on these problem sizes its extra threads only spin, adding CPU without shortening
a solve, and take the core that a second group or another process needs. Set here, before numpy or casadi
load OpenBLAS (it reads the variable when it is loaded).
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
