"""Soak: ~50 concurrent clients against a real `mrs serve` on loopback, in one of two scenarios.

``kill`` (the default): clients submit, poll, fetch, cancel and delete while the workers are SIGKILLed at random;
prints latency, throughput and jobs lost (must be 0).
``poll``: while every worker solves a long job, each client polls 5 times a second (GET a running job, GET a
finished job's result, and one request in ten a POST of a small job); prints the latency p50/p99 of all requests
and of each kind. ``--solve-nice`` sets the service's MRS_SOLVE_NICE, to compare solving at the API's priority;
``--idle`` polls with no solve running (small POSTs still queue, but are quick), the baseline. ``--api-processes``
sets the service's MRS_API_PROCESSES; the poll scenario also prints the CPU time the API processes spent per request
(a figure the load of other processes on the machine changes little, unlike the latencies).

    PYTHONPATH=. python tests/soak.py --seconds 120 --clients 50 --workers 2
    PYTHONPATH=. python tests/soak.py --scenario poll --seconds 60 --clients 50 --workers 2 [--solve-nice 0] [--idle]
                                      [--api-processes N]
Not collected by pytest (no test_ prefix). Traffic goes to 127.0.0.1 only; every loop is bounded in time.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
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
from app.cli.api_processes import default_count  # noqa: E402
from solver import api  # noqa: E402

from harness import ServiceProcess, cpu_seconds, finished_job, wait_for  # noqa: E402
from shared_data import shared_path  # noqa: E402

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


#: How often each client of the poll scenario sends a request (per second), and its share of POSTs.
POLL_RATE = 5.0
POST_SHARE = 0.1


def long_job() -> tuple[str, dict]:
    """A job that keeps a worker busy for the whole poll run: gait2392 on both legs (86 muscles) when the shared
    data is there, else the synthetic leg on a fine mesh."""
    path = shared_path("gait2392_walk_both.json")
    if path.exists():
        problem = json.loads(path.read_text())
        return "gait2392 both legs, fiber-length-implicit", {
            "problem": problem, "method": "fiber-length-implicit", "options": {"mesh_intervals": 200}}
    return "synthetic leg, fiber-length-implicit on 3000 intervals", {
        "problem": api.example(n_frames=401), "method": "fiber-length-implicit",
        "options": {"mesh_intervals": 3000, "transcription": "trapezoidal"}}


def poll_loop(url: str, until: float, latencies: dict[str, list[float]], lock: threading.Lock, seed: int,
              running: list[str], finished: str, small: dict) -> None:
    """One client of the poll scenario: 5 requests a second, paced by the clock (not by the answers)."""
    rng = random.Random(seed)
    # encoded once: the 25 KB of JSON would cost the load generator milliseconds per POST, timed as the service's
    post = {"content": json.dumps(small).encode(), "headers": {"content-type": "application/json"}}
    with httpx.Client(base_url=url, timeout=60) as client:
        next_at = time.monotonic() + rng.uniform(0, 1 / POLL_RATE)
        while next_at < until:
            time.sleep(max(0.0, next_at - time.monotonic()))
            next_at += 1 / POLL_RATE
            draw = rng.random()
            if draw < POST_SHARE:
                kind, method, path, kw = "POST /jobs", "POST", "/jobs", post
            elif draw < (1 + POST_SHARE) / 2:
                kind, method, path, kw = "GET /jobs/{id}", "GET", f"/jobs/{rng.choice(running)}", {}
            else:
                kind, method, path, kw = "GET /jobs/{id}/result", "GET", f"/jobs/{finished}/result", {}
            start = time.perf_counter()
            try:
                response = client.request(method, path, **kw)
            except httpx.HTTPError as exc:
                print(f"client {seed}: {exc}", file=sys.stderr)
                continue
            elapsed = time.perf_counter() - start
            if response.status_code >= 400:
                print(f"client {seed}: {kind} {response.status_code}", file=sys.stderr)
            with lock:
                latencies.setdefault(kind, []).append(elapsed)


def _poll_clients(url: str, until: float, seeds: list[int], running: list[str], finished: str, small: dict,
                  out: multiprocessing.Queue) -> None:
    """One load-generating process: a thread per client of ``seeds``; its latencies put on ``out`` at the end.

    In a session of its own: with Linux's autogroups each session gets an equal share of the CPU, and the clients
    would otherwise share theirs with `mrs serve` (started in this script's session), as no remote client does."""
    os.setsid()
    latencies: dict[str, list[float]] = {}
    lock = threading.Lock()
    threads = [threading.Thread(target=poll_loop, args=(url, until, latencies, lock, seed, running, finished, small),
                                daemon=True) for seed in seeds]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=until - time.monotonic() + 60)
    out.put(latencies)


def _percentiles(values: list[float]) -> str:
    values = sorted(values)
    return (f"n {len(values):6d}  p50 {1000 * values[len(values) // 2]:6.1f} ms  "
            f"p99 {1000 * values[min(len(values) - 1, int(len(values) * 0.99))]:6.1f} ms")


def run_poll(args: argparse.Namespace, service: ServiceProcess) -> int:
    """The poll scenario (see the module's docstring)."""
    api_pids = service.wait_api_processes(args.api_processes or default_count())
    small = {"problem": api.example(), "method": "static", "options": {}}
    with service.client() as client:
        done = client.post("/jobs", json=small).json()["id"]
        finished_job(client, done, timeout=120)
        what, long = long_job()
        if args.idle:  # the baseline: the same requests with no solve running (the jobs polled are finished)
            what, ids, running = "nothing", [], [done]
        else:
            ids = [client.post("/jobs", json=long).json()["id"] for _ in range(args.workers + 2)]
            wait_for(lambda: sum(client.get(f"/jobs/{i}").json()["status"] == "running" for i in ids)
                     >= args.workers, 300, 0.5, "every worker solving")
            running = [i for i in ids if client.get(f"/jobs/{i}").json()["status"] == "running"]
    start = time.monotonic()
    until = start + args.seconds
    cpu = sum(cpu_seconds(pid) for pid in api_pids)
    ctx = multiprocessing.get_context("fork")
    out: multiprocessing.Queue = ctx.Queue()
    shares = [range(p, args.clients, args.client_processes) for p in range(args.client_processes)]
    procs = [ctx.Process(target=_poll_clients, args=(service.url, until, list(share), running, done, small, out))
             for share in shares]
    for proc in procs:
        proc.start()
    latencies: dict[str, list[float]] = {}
    for _ in procs:
        for kind, values in out.get(timeout=args.seconds + 120).items():
            latencies.setdefault(kind, []).extend(values)
    for proc in procs:
        proc.join(timeout=30)
    elapsed = time.monotonic() - start
    cpu = sum(cpu_seconds(pid) for pid in api_pids) - cpu
    load = os.getloadavg()[0]
    with service.client() as client:
        still = [i for i in running if client.get(f"/jobs/{i}").json()["status"] == "running"]
        for job_id in ids:
            client.post(f"/jobs/{job_id}/cancel")
    every = [v for values in latencies.values() for v in values]
    print(f"poll: clients {args.clients} at {POLL_RATE:g}/s in {args.client_processes} processes, "
          f"workers {args.workers} solving {what} "
          f"(still solving at the end: {len(still)} of {len(running)}), MRS_SOLVE_NICE {args.solve_nice}, "
          f"{elapsed:.0f} s, {len(every) / elapsed:.0f} requests/s")
    print(f"API processes {len(api_pids)}: server CPU {1e3 * cpu / len(every):.2f} ms/request; load average at the "
          f"end {load:.2f} on {os.cpu_count()} cores")
    print(f"all requests            {_percentiles(every)}")
    for kind in sorted(latencies):
        print(f"{kind:23s} {_percentiles(latencies[kind])}")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", choices=("kill", "poll"), default="kill")
    parser.add_argument("--seconds", type=float, default=120)
    parser.add_argument("--clients", type=int, default=50)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--solve-nice", type=int, default=None, help="the service's MRS_SOLVE_NICE (default: its own)")
    parser.add_argument("--client-processes", type=int, default=4,
                        help="poll: processes the clients are spread over (threads of one process share its GIL, "
                             "and 50 of them wait for it: their waits would count as the service's latency)")
    parser.add_argument("--idle", action="store_true", help="poll: no long solves (the baseline of the same requests)")
    parser.add_argument("--api-processes", type=int, default=None,
                        help="the service's MRS_API_PROCESSES (default: its own, one per core up to 4)")
    args = parser.parse_args()
    folder = Path(tempfile.mkdtemp(prefix="mrs-soak-"))
    env = {"MRS_MAX_ATTEMPTS": "10"}
    if args.api_processes is not None:
        env["MRS_API_PROCESSES"] = str(args.api_processes)
    if args.solve_nice is not None:
        env["MRS_SOLVE_NICE"] = str(args.solve_nice)
    service = ServiceProcess(f"sqlite:///{folder / 'soak.db'}", folder / "serve.log", workers=args.workers, env=env)
    service.start()
    if args.scenario == "poll":
        try:
            return run_poll(args, service)
        finally:
            service.stop()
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
