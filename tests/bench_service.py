"""Benchmark of the service (prints figures; not collected by pytest).

    python tests/bench_service.py [--requests 1000] [--jobs 200] [--repeats 3] [--only latency|throughput|overhead]
                                  [--api-processes N] [--problem FILE ...]

1. latency (median, p99) and the API processes' CPU time per request of POST /jobs, GET /jobs/{id} and GET
   /jobs/{id}/result (a 61-frame static result, sent compressed as httpx and browsers accept it) with 50
   concurrent clients on loopback;
2. throughput in jobs/min for small static problems with 2 workers, on SQLite and on PostgreSQL
   (MRS_TEST_POSTGRES_URL; skipped when unset), against the same solves run directly in one process per core
   (goal: at least 90%): a synthetic 3-muscle problem whose solve takes about 10 ms, and, with ../shared, the
   smallest real trial (gait10dof18musc_walk_r, about 23 ms); or the static jobs of each ``--problem`` file;
3. overhead of the service (POST, queue, worker, poll, GET result) over a direct ``api.solve`` of
   ../shared/data/gait10dof18musc_walk_r.json with fiber-length-implicit (goal: at most 0.1 s per job).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.cli import THREAD_ENV  # noqa: E402 - loads no numpy

os.environ.update(THREAD_ENV)  # the direct solves run as the workers do, set before numpy is imported

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
import uuid  # noqa: E402

import orjson  # noqa: E402
from sqlalchemy import create_engine, make_url, text  # noqa: E402

from app.cli.api_processes import default_count  # noqa: E402
from solver import api  # noqa: E402

from harness import ServiceProcess, child_pids, command_line, cpu_seconds, finished_job, long_polled_job, wait_for  # noqa: E402
from shared_data import shared_path  # noqa: E402

WALK_R = shared_path("gait10dof18musc_walk_r.json")
SMALL = api.example(n_frames=21, muscles=3)
#: The shipped defaults (the tests use shorter leases); the figures are for these.
BENCH_ENV = {"MRS_LEASE_SECONDS": "30", "MRS_HEARTBEAT_SECONDS": "5", "MRS_SWEEP_SECONDS": "2",
             "MRS_POLL_SECONDS": "0.025", "MRS_PROGRESS_SECONDS": "0.25", "MRS_SHUTDOWN_GRACE_SECONDS": "10"}


#: API processes of the benchmarked service (--api-processes; else the service's default).
API_PROCESSES = default_count()


def pct(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(round(q / 100 * (len(ordered) - 1))))]


def _client_process(host: str, port: int, method: str, paths: list[str], body: bytes | None, threads: int,
                    go, out, headers: dict[str, str]) -> None:  # noqa: ANN001 - multiprocessing primitives
    """``threads`` clients, each with its own keep-alive connection, sharing this process's requests."""
    import http.client
    import threading

    latencies: list[float] = []
    lock = threading.Lock()
    todo = iter(paths)
    headers = {**headers, **({"content-type": "application/json"} if body else {})}

    def client() -> None:
        conn = http.client.HTTPConnection(host, port, timeout=60)
        mine = []
        while True:
            with lock:
                path = next(todo, None)
            if path is None:
                break
            start = time.perf_counter()
            conn.request(method, path, body=body, headers=headers)
            response = conn.getresponse()
            response.read()
            mine.append(time.perf_counter() - start)
            assert response.status in (200, 202), response.status
        conn.close()
        with lock:
            latencies.extend(mine)

    workers = [threading.Thread(target=client) for _ in range(threads)]
    go.wait()
    for w in workers:
        w.start()
    for w in workers:
        w.join()
    out.put(latencies)


def _load(url: str, method: str, path_of, body: bytes | None, clients: int, total: int,
          headers: dict[str, str] | None = None) -> tuple[list[float], float]:
    """``clients`` concurrent keep-alive clients (threads spread over 5 processes, so the load generator is
    light: the stdlib client costs a fraction of a millisecond per request); returns latencies and wall time."""
    import multiprocessing

    host, port = url.removeprefix("http://").split(":")
    ctx = multiprocessing.get_context("fork")
    go, out = ctx.Event(), ctx.Queue()
    n_procs = 5
    paths = [path_of(i) for i in range(total)]
    procs = [ctx.Process(target=_client_process, args=(host, int(port), method, paths[k::n_procs], body,
                                                       clients // n_procs, go, out, headers or {}))
             for k in range(n_procs)]
    for p in procs:
        p.start()
    time.sleep(0.5)
    start = time.perf_counter()
    go.set()
    latencies = [x for _ in procs for x in out.get(timeout=600)]
    elapsed = time.perf_counter() - start
    for p in procs:
        p.join()
    return latencies, elapsed


def bench_latency(label: str, database_url: str, tmp: Path, requests: int) -> None:
    with ServiceProcess(database_url, tmp / f"latency-{label}.log", workers=0, env=BENCH_ENV) as service:
        pids = service.wait_api_processes(API_PROCESSES)
        body = json.dumps({"problem": SMALL, "method": "static"}).encode()
        with service.client() as client:
            done = [client.post("/jobs", json={"problem": api.example(), "method": "static"}).json()["id"]
                    for _ in range(10)]
            _finish_here(database_url, done)  # the first queued, so the first claimed
            ids = [client.post("/jobs", content=body, headers={"content-type": "application/json"}).json()["id"]
                   for _ in range(50)]

        def api_cpu() -> float:  # every API process's: `mrs serve` and the extra ones
            return sum(cpu_seconds(pid) for pid in pids)

        figures = []
        for name, method, path_of, sent, headers in (
                ("POST /jobs", "POST", lambda i: "/jobs", body, {}),
                ("GET /jobs/{id}", "GET", lambda i: f"/jobs/{ids[i % len(ids)]}", None, {}),
                ("GET .../result", "GET", lambda i: f"/jobs/{done[i % len(done)]}/result", None,
                 {"accept-encoding": "gzip, deflate"})):
            cpu = api_cpu()
            values, wall = _load(service.url, method, path_of, sent, 50, requests, headers)
            figures.append((name, values, len(values) / wall, api_cpu() - cpu))
    for name, values, rate, cpu in figures:
        print(f"  {label:<10} {name:<15} 50 clients, {API_PROCESSES} API processes, {len(values)} requests: "
              f"median {1e3 * statistics.median(values):6.1f} ms, p99 {1e3 * pct(values, 99):6.1f} ms, "
              f"{rate:5.0f} req/s, server CPU {1e3 * cpu / len(values):4.2f} ms/request", flush=True)


def _finish_here(database_url: str, job_ids: list[str]) -> None:
    """Play the worker in this process: solve and finish the queued jobs ``job_ids`` (and no other)."""
    from app.store.db import make_engine
    from app.store.queue import Queue

    engine = make_engine(database_url, pool_size=1)
    queue = Queue(engine)
    for _ in job_ids:
        claim = queue.claim_next("bench", 60)
        assert claim is not None and claim.id in job_ids, claim
        assert queue.finish(claim, "bench", "succeeded", api.solve(claim.problem, claim.method).to_dict(), None)
    engine.dispose()


#: The problem the direct pool's processes solve (set by the pool's initializer).
_DIRECT_PROBLEM: dict = {}


def _set_direct_problem(problem: dict) -> None:
    _DIRECT_PROBLEM.update(problem)


def _solve_direct(_: int) -> None:
    api.solve(_DIRECT_PROBLEM, "static")


def direct_throughput(jobs: int, problem: dict) -> tuple[float, float]:
    """Jobs/min of the same static solves run directly, one process per core (a warm pool, as workers are), and
    their CPU seconds per job."""
    import multiprocessing

    n = os.cpu_count() or 1
    with multiprocessing.get_context("spawn").Pool(n, _set_direct_problem, (problem,)) as pool:
        pool.map(_solve_direct, range(2 * n))  # imports and first-use costs
        pids = [process.pid for process in pool._pool]  # type: ignore[attr-defined]  # the pool's processes
        before = sum(cpu_seconds(pid) for pid in pids)
        start = time.perf_counter()
        pool.map(_solve_direct, range(jobs), chunksize=1)
        elapsed = time.perf_counter() - start
        cpu = sum(cpu_seconds(pid) for pid in pids) - before
    return 60 * jobs / elapsed, cpu / jobs


def _tree_cpu(root: int) -> dict[str, float]:
    """CPU seconds of ``root`` and its descendants by role: API processes, workers, solve processes."""
    out = {"api": 0.0, "workers": 0.0, "solves": 0.0}
    todo = [root]
    while todo:
        pid = todo.pop()
        todo.extend(child_pids(pid))
        command = command_line(pid)
        role = ("workers" if " worker " in command else "solves" if "multiprocessing" in command else "api")
        try:
            out[role] += cpu_seconds(pid)
        except OSError:  # gone meanwhile
            pass
    return out


def _postgres_cpu() -> float:
    """CPU seconds of this machine's PostgreSQL server processes (0 when there are none)."""
    total = 0.0
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                if (entry / "comm").read_text().strip() == "postgres":
                    total += cpu_seconds(int(entry.name))
            except (OSError, IndexError, ValueError):
                pass
    return total


#: Problem files whose static jobs the throughput benchmark runs instead of its own two (``--problem``).
EXTRA_WORKLOADS: list[Path] = []


def workloads() -> list[tuple[str, dict]]:
    """The throughput benchmark's small static jobs: a synthetic one (tens of milliseconds of solve at most: the
    service's own cost per job shows most) and, with ../shared, the smallest real trial; or the ``--problem``
    files."""
    if EXTRA_WORKLOADS:
        return [(path.stem, json.loads(path.read_text())) for path in EXTRA_WORKLOADS]
    out = [("21 frames, 3 muscles", SMALL)]
    if WALK_R.exists():
        out.append(("gait10dof18musc_walk_r, 74 frames, 9 muscles", json.loads(WALK_R.read_text())))
    else:
        print("(the real trial skipped: ../shared/data is absent)")
    return out


def bench_throughput(label: str, database_url: str, tmp: Path, jobs: int) -> None:
    for index, (what, problem) in enumerate(workloads()):
        url = database_url if not index else _fresh(database_url, tmp)
        _bench_throughput(label, url, tmp, jobs, what, problem)


def _fresh(database_url: str, tmp: Path) -> str:
    """Another SQLite file for the next workload (a PostgreSQL schema is reused: its jobs are all finished)."""
    return f"sqlite:///{tmp / f'bench-{uuid.uuid4().hex[:6]}.db'}" if database_url.startswith("sqlite") \
        else database_url


def _bench_throughput(label: str, database_url: str, tmp: Path, jobs: int, what: str, problem: dict) -> None:
    with ServiceProcess(database_url, tmp / f"throughput-{label}.log", workers=2, env=BENCH_ENV) as service:
        with service.client() as client:
            wait_for(lambda: client.get("/health").json()["workers_active"] == 2, 60, 0.2, "2 workers")
            # Warm-up: enough jobs that every worker's solve process has imported the solver and solved once, as
            # those of a long-running service have.
            warm = [client.post("/jobs", json={"problem": problem, "method": "static"}).json()["id"] for _ in range(8)]
            for job_id in warm:
                finished_job(client, job_id, 60, 0.05)
            succeeded = client.get("/health").json()["queue"]["succeeded"]  # the warm-up's (and an earlier workload's)
            # One batch, as a study is submitted, so that the workers rather than 200 POSTs set the pace.
            body = json.dumps({"jobs": [{"problem": problem, "method": "static"}] * jobs}).encode()
            cpu, pg_cpu = _tree_cpu(service.pid), _postgres_cpu()
            start = time.time()  # the jobs' finished_at is this machine's clock too
            posted = client.post("/batches", content=body, headers={"content-type": "application/json"})
            assert posted.status_code == 202, posted.text
            ids = [job["id"] for job in posted.json()["jobs"]]
            done = jobs + succeeded
            # a poll every 0.25 s, not more: the API's CPU for each one is taken from the workers on a small machine;
            # the end is the last job's finished_at, whatever the polling interval
            wait_for(lambda: client.get("/health").json()["queue"]["succeeded"] == done, 600, 0.25, "the jobs")
            cpu = {role: (seconds - cpu[role]) / jobs for role, seconds in _tree_cpu(service.pid).items()}
            cpu["postgresql"] = (_postgres_cpu() - pg_cpu) / jobs
            listed = client.get("/jobs", params={"status": "succeeded", "limit": 500}).json()
            assert listed["total"] == done and all(j["attempts"] == 1 for j in listed["items"])
            assert set(ids) <= {j["id"] for j in listed["items"]}
            elapsed = max(_timestamp(j["finished_at"]) for j in listed["items"] if j["id"] in set(ids)) - start
    direct, direct_cpu = direct_throughput(jobs, problem)
    print(f"  {label:<10} 2 workers, a batch of {jobs} static jobs ({what}): {elapsed:6.2f} s, "
          f"{60 * jobs / elapsed:6.0f} jobs/min; direct, {os.cpu_count()} processes: {direct:6.0f} jobs/min; "
          f"service/direct {60 * jobs / elapsed / direct:5.1%} (goal >= 90%)", flush=True)
    # the load-insensitive view: on a machine the service has to itself, jobs/min is cores / CPU per job
    parts = ", ".join(f"{role} {1e3 * seconds:.2f}" for role, seconds in cpu.items() if seconds)
    print(f"  {'':<10} CPU per job: service {1e3 * sum(cpu.values()):5.2f} ms ({parts}); direct "
          f"{1e3 * direct_cpu:5.2f} ms; direct/service {direct_cpu / sum(cpu.values()):5.1%}", flush=True)


def _timestamp(iso: str) -> float:
    """Seconds since the epoch of an API timestamp (UTC)."""
    from datetime import datetime, timezone

    moment = datetime.fromisoformat(iso.replace("Z", "+00:00"))
    return (moment if moment.tzinfo else moment.replace(tzinfo=timezone.utc)).timestamp()


def _seconds(a: str, b: str) -> float:
    from datetime import datetime

    return (datetime.fromisoformat(b) - datetime.fromisoformat(a)).total_seconds()


def bench_overhead(tmp: Path, repeats: int) -> None:
    if not WALK_R.exists():
        print(f"  skipped: {WALK_R} not found")
        return
    problem = json.loads(WALK_R.read_text())
    method = "fiber-length-implicit"
    direct: list[float] = []
    served: list[float] = []
    parts: list[tuple[float, float, float]] = []
    with ServiceProcess(f"sqlite:///{tmp / 'overhead.db'}", tmp / "overhead.log", workers=1,
                        env=BENCH_ENV) as service:
        body = json.dumps({"problem": problem, "method": method}).encode()
        with service.client() as client:
            wait_for(lambda: client.get("/health").json()["workers_active"] == 1, 60, 0.2, "the worker")
            # Direct and served runs alternate so both see the same machine load; run 0 of each is a warm-up
            # (imports, first-use costs) as a long-running worker has paid it.
            for run in range(repeats + 1):
                start = time.perf_counter()
                result = api.solve(problem, method, {})
                elapsed = time.perf_counter() - start
                assert result.converged
                if run:
                    direct.append(elapsed)
                start = time.perf_counter()
                job_id = client.post("/jobs", content=body, headers={"content-type": "application/json"}).json()["id"]
                job = long_polled_job(client, job_id, 600)
                fetched = orjson.loads(client.get(f"/jobs/{job_id}/result").content)  # as app.client does
                elapsed = time.perf_counter() - start
                assert job["status"] == "succeeded" and fetched["converged"]
                if run:
                    served.append(elapsed)
                    parts.append((_seconds(job["created_at"], job["started_at"]),
                                  _seconds(job["started_at"], job["finished_at"]), fetched["stats"]["total_seconds"]))
    d, s = statistics.median(direct), statistics.median(served)
    goal = 0.1
    print(f"  {WALK_R.name}, {method} (default options), median of {repeats} alternating runs:")
    print(f"    direct api.solve          {d:7.3f} s   (runs: {', '.join(f'{x:.3f}' for x in direct)})")
    print(f"    through the service       {s:7.3f} s   (runs: {', '.join(f'{x:.3f}' for x in served)})")
    print(f"    overhead                  {s - d:7.3f} s = {100 * (s - d) / d:5.1f}%   "
          f"(goal <= {goal:.1f} s: {'met' if s - d <= goal else 'NOT met'})")
    waits, works, solves = (statistics.median(p[i] for p in parts) for i in range(3))
    print(f"    service breakdown (medians): queued {waits:.3f} s, worker {works:.3f} s "
          f"(of which solver {solves:.3f} s), POST + long poll + result fetch {s - waits - works:.3f} s", flush=True)


def _postgres_schema_url(base: str) -> tuple[str, str]:
    schema = f"mrs_bench_{uuid.uuid4().hex[:10]}"
    engine = create_engine(base)
    with engine.begin() as conn:
        conn.execute(text(f'CREATE SCHEMA "{schema}"'))
    engine.dispose()
    url = make_url(base).update_query_dict({"options": f"-csearch_path={schema}"})
    return url.render_as_string(hide_password=False), schema


def _drop_schema(base: str, schema: str) -> None:
    engine = create_engine(base)
    with engine.begin() as conn:
        conn.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
    engine.dispose()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--requests", type=int, default=1000, help="requests per latency measurement")
    parser.add_argument("--jobs", type=int, default=200, help="jobs per throughput measurement")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs of the overhead measurement")
    parser.add_argument("--only", choices=("latency", "throughput", "overhead"), default=None,
                        help="run one of the three measurements")
    parser.add_argument("--api-processes", type=int, default=None,
                        help="the service's MRS_API_PROCESSES (default: its own, one per core up to 4)")
    parser.add_argument("--problem", type=Path, action="append", default=[],
                        help="a problem file whose static jobs the throughput measurement runs instead of its own "
                             "(repeatable), e.g. ../shared/data/gait2392_walk_r.json for a job of 80 ms")
    args = parser.parse_args()
    EXTRA_WORKLOADS.extend(args.problem)
    global API_PROCESSES
    if args.api_processes is not None:
        BENCH_ENV["MRS_API_PROCESSES"] = str(args.api_processes)
        API_PROCESSES = args.api_processes
    pg_base = os.environ.get("MRS_TEST_POSTGRES_URL")
    print(f"machine: {os.cpu_count()} cores, Python {sys.version.split()[0]}, "
          f"load average before start {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory(prefix="mrs-bench-") as folder:
        tmp = Path(folder)
        databases = [("sqlite", lambda: (f"sqlite:///{tmp / f'bench-{uuid.uuid4().hex[:6]}.db'}", None))]
        if pg_base:
            databases.append(("postgresql", lambda: _postgres_schema_url(pg_base)))
        else:
            print("(PostgreSQL skipped: MRS_TEST_POSTGRES_URL is not set)")
        for title, bench, size in (("latency", bench_latency, args.requests),
                                   ("throughput", bench_throughput, args.jobs)):
            if args.only not in (None, title):
                continue
            print(f"{title}:")
            for label, make in databases:
                url, schema = make()
                try:
                    bench(label, url, tmp, size)
                finally:
                    if schema:
                        _drop_schema(pg_base, schema)
        if args.only in (None, "overhead"):
            print("overhead:")
            bench_overhead(tmp, args.repeats)


if __name__ == "__main__":
    main()
