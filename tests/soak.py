"""Soak: ~50 concurrent clients submit, poll, fetch, cancel and delete against a real `mrs serve` on
loopback while its workers are SIGKILLed at random; prints latency, throughput and jobs lost (must be 0).

    PYTHONPATH=. python tests/soak.py --seconds 120 --clients 50 --workers 2
Not collected by pytest (no test_ prefix). Traffic goes to 127.0.0.1 only; every loop is bounded in time.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).parent))
from solver import api  # noqa: E402

from harness import ServiceProcess  # noqa: E402

TERMINAL = {"succeeded", "failed", "cancelled"}


def client_loop(url: str, until: float, latencies: list[float], accepted: dict[str, str], lock: threading.Lock,
                seed: int) -> None:
    """One client: submit a small job, poll it, fetch its result, sometimes cancel, sometimes delete."""
    rng = random.Random(seed)
    problem = api.example(n_frames=rng.choice([21, 41]), muscles=rng.choice([3, 6]))

    def call(client: httpx.Client, method: str, path: str, **kw) -> httpx.Response:
        start = time.perf_counter()
        response = client.request(method, path, **kw)
        with lock:
            latencies.append(time.perf_counter() - start)
        return response

    with httpx.Client(base_url=url, timeout=60) as client:
        while time.monotonic() < until:
            try:
                method = rng.choice(["static", "static", "static", "fiber-length-implicit"])
                options = {"mesh_intervals": 30} if method != "static" else {}
                job = {"problem": problem, "method": method, "options": options}
                response = call(client, "POST", "/jobs", json=job)
                if response.status_code != 202:
                    raise RuntimeError(f"POST {response.status_code}: {response.text[:200]}")
                job_id = response.json()["id"]
                with lock:
                    accepted[job_id] = "accepted"
                cancel = rng.random() < 0.2
                if cancel:
                    call(client, "POST", f"/jobs/{job_id}/cancel")
                while time.monotonic() < until + 60:
                    job = call(client, "GET", f"/jobs/{job_id}").json()
                    if job["status"] in TERMINAL:
                        break
                    time.sleep(0.2)
                if job["has_result"]:
                    call(client, "GET", f"/jobs/{job_id}/result")
                if rng.random() < 0.3 and job["status"] in TERMINAL:
                    if call(client, "DELETE", f"/jobs/{job_id}").status_code == 204:
                        with lock:
                            accepted[job_id] = "deleted"
            except (httpx.HTTPError, RuntimeError) as exc:
                print(f"client {seed}: {exc}", file=sys.stderr)
                time.sleep(0.5)


def killer(url: str, until: float, kills: list[int], rng: random.Random) -> None:
    """SIGKILL a random worker of this service every few seconds (pids from /health)."""
    while time.monotonic() < until:
        time.sleep(rng.uniform(3, 8))
        try:
            workers = httpx.get(f"{url}/health", timeout=10).json()["workers"]
        except httpx.HTTPError:
            continue
        if workers:
            pid = rng.choice(workers)["pid"]
            try:
                os.kill(pid, signal.SIGKILL)
                kills.append(pid)
            except ProcessLookupError:
                pass


def verify(url: str, accepted: dict[str, str], deadline: float) -> tuple[int, dict[str, int]]:
    """Wait for every kept job to end; count those not terminal or without an intact result/error."""
    lost, statuses = 0, {}
    with httpx.Client(base_url=url, timeout=60) as client:
        for job_id, state in accepted.items():
            if state == "deleted":
                statuses["deleted"] = statuses.get("deleted", 0) + 1
                continue
            while True:
                job = client.get(f"/jobs/{job_id}").json()
                if job.get("status") in TERMINAL or time.monotonic() > deadline:
                    break
                time.sleep(0.5)
            status = job.get("status", "missing")
            statuses[status] = statuses.get(status, 0) + 1
            ok = status in TERMINAL
            if status == "succeeded":
                result = client.get(f"/jobs/{job_id}/result")
                ok = result.status_code == 200 and "activations" in json.loads(result.text)
            elif status in ("failed", "cancelled"):
                ok = bool(job.get("error"))
            lost += not ok
    return lost, statuses


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=120)
    parser.add_argument("--clients", type=int, default=50)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="mrs-soak-"))
    service = ServiceProcess(f"sqlite:///{folder / 'soak.db'}", folder / "serve.log", workers=args.workers,
                             env={"MRS_MAX_ATTEMPTS": "10"})
    service.start()
    latencies: list[float] = []
    accepted: dict[str, str] = {}
    kills: list[int] = []
    lock = threading.Lock()
    start = time.monotonic()
    until = start + args.seconds
    try:
        threads = [threading.Thread(target=client_loop, args=(service.url, until, latencies, accepted, lock, i),
                                    daemon=True) for i in range(args.clients)]
        threads.append(threading.Thread(target=killer, args=(service.url, until, kills, random.Random(1)), daemon=True))
        for t in threads:
            t.start()
        for t in threads:
            t.join(timeout=args.seconds + 120)
        elapsed = time.monotonic() - start
        lost, statuses = verify(service.url, accepted, time.monotonic() + 120)
    finally:
        service.stop()
    latencies.sort()
    finished = sum(n for s, n in statuses.items() if s != "missing")
    print(f"clients {args.clients}, workers {args.workers}, {elapsed:.0f} s, workers SIGKILLed {len(kills)}")
    print(f"requests {len(latencies)}, latency p50 {1000 * latencies[len(latencies) // 2]:.1f} ms, "
          f"p99 {1000 * latencies[int(len(latencies) * 0.99)]:.1f} ms")
    print(f"jobs accepted {len(accepted)}, finished {finished} ({60 * finished / elapsed:.1f} per minute), "
          f"by status {statuses}")
    print(f"jobs lost {lost}")
    return 1 if lost else 0


if __name__ == "__main__":
    raise SystemExit(main())
