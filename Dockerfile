# Muscle redundancy service: `mrs serve` (API + one worker process) on 0.0.0.0:8000, SQLite in the /data volume.
# It refuses to listen open: create an API key in the volume first (the token is printed once).
#   docker build -t mrs .
#   docker run --rm -v mrs-data:/data mrs mrs keys create ops --admin
#   docker run -p 8000:8000 -v mrs-data:/data mrs
FROM python:3.11-slim

# The OpenSim importer (POST /jobs/import) and the figures (GET /jobs/{id}/figure.svg) are installed by default;
# --build-arg EXTRAS= leaves them out.
ARG EXTRAS=opensim,figures

ENV PYTHONDONTWRITEBYTECODE=1 \
    PYTHONUNBUFFERED=1 \
    PIP_NO_CACHE_DIR=1 \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    OPENBLAS_NUM_THREADS=1 \
    MRS_DATABASE_URL=sqlite:////data/mrs.db \
    MRS_COMPILE_CACHE=/data/compiled

# A C compiler: the dynamic methods compile a big model's per-point functions once and keep them in the volume
# (MRS_COMPILE_CACHE); without one they stay interpreted, slower but with the same values.
RUN apt-get update && apt-get install -y --no-install-recommends gcc libc6-dev && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/mrs
COPY pyproject.toml README.md constraints.txt ./
COPY app ./app
COPY solver ./solver
COPY migrations ./migrations
RUN pip install -c constraints.txt ".${EXTRAS:+[$EXTRAS]}" \
    && useradd --system --create-home --uid 10001 mrs \
    && mkdir -p /data \
    && chown mrs:mrs /data

USER mrs
VOLUME ["/data"]
EXPOSE 8000

HEALTHCHECK --interval=30s --timeout=5s --start-period=30s --retries=3 \
    CMD ["python", "-c", "import sys, urllib.request; sys.exit(0 if urllib.request.urlopen('http://127.0.0.1:8000/health', timeout=4).status == 200 else 1)"]

CMD ["mrs", "serve", "--host", "0.0.0.0", "--port", "8000"]
