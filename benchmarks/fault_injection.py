"""Fault injection for ``gcpgp-opt benchmark`` (issue #18): kill runs at random points, resume them, compare.

    python benchmarks/fault_injection.py --runs N --seed S [--workers 2] [--dask] [--json OUT.json] [--keep]

1. One uninterrupted reference run (``--suite synthetic-intersections --num-scenarios 6 --seed 0 --planners idm
   --max-iterations 20`` by default) with a ``--cache-dir`` in a temporary folder, then a second uninterrupted
   run on the now warm cache: its duration ``T`` scales the kill delays (and its ``scenarios.csv`` must equal
   the reference's too).
2. ``N`` runs, each a subprocess in its own process group (session), killed after ``u * T`` seconds (``u`` uniform
   in [0, 1) from ``numpy.random.default_rng(S)``) by one of: ``sigint`` (SIGINT to the process group, like
   Ctrl-C in a terminal), ``sigterm`` (SIGTERM of the benchmark process only, like ``kill PID``, a service
   manager or a batch system's time limit; it stops the run as Ctrl-C does, exit 143), ``sigkill`` (SIGKILL of
   the benchmark process only, like the OOM killer) or, with
   ``--dask`` (a ``distributed.LocalCluster`` on 127.0.0.1 started here and passed as ``--dask-scheduler``),
   ``worker-kill`` (SIGKILL of the busiest Dask worker process, ``u`` times the warm run's simulation time after
   the first task reached a worker; its nanny restarts it). A share of the runs
   (``--cold-cache-share``) gets an empty cache of its own, so that kills also land in scenario generation and
   cache writes. A killed run is then continued with ``--resume`` until it completes; a ``--resume`` refused
   because nothing was saved yet (no ``run.json``) is followed by a fresh run (``fresh`` in the table).
3. Per run: ``scenarios.csv`` must be byte-identical to the reference's (it has no wall-clock column:
   ``docs/results_schema.md``; ``summary.json`` is compared too, without its ``runtime_ms`` blocks); no file
   outside the run's output directory and its cache directory may appear, change or vanish in the sandbox (the
   subprocesses run with their working directory, ``HOME`` and ``TMPDIR`` inside it, as do the Dask workers'
   ``TMPDIR``), and no process may remain in the run's process groups or name its output directory.
4. A table and a last line ``N runs: K identical, ...``; exit status 1 when any check failed.

Everything runs under the niceness of this process (start it with ``nice -n 19`` on a shared machine).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
NOTHING_TO_RESUME = ("there is no run to resume", "holds no benchmark run")
"""Phrases of ``--resume`` refusals that mean nothing was saved yet (the run is then started afresh)."""
SIGNAL_OF = {"sigterm": signal.SIGTERM, "sigkill": signal.SIGKILL}
"""Kill kinds that signal the benchmark process only (``sigint`` goes to its process group)."""
KINDS = ("sigint", "sigterm", "sigkill")
"""The kill kinds drawn for every run (``worker-kill`` too with ``--dask``)."""


@dataclass
class Row:
    run: int
    kind: str
    delay_s: float
    cold_cache: bool
    rc_at_kill: int | None = None
    kill_at_s: float | None = None
    killed: bool = True
    state_at_kill: str = "-"
    saved_at_kill: int = 0
    resumes: int = 0
    fresh_starts: int = 0
    completed: bool = False
    csv_identical: bool = False
    summary_identical: bool = False
    stray_files: list[str] = field(default_factory=list)
    orphans: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return (
            self.completed
            and self.csv_identical
            and self.summary_identical
            and not self.stray_files
            and not self.orphans
        )


# ------------------------------------------------------------------------------------------------ helpers
def benchmark_argv(args: argparse.Namespace, out: Path, cache: Path, scheduler: str | None) -> list[str]:
    argv = [
        sys.executable,
        "-m",
        "gcpgp_opt.cli",
        "benchmark",
        "--suite",
        args.suite,
        "--num-scenarios",
        str(args.num_scenarios),
        "--seed",
        str(args.suite_seed),
        "--planners",
        args.planners,
        "--max-iterations",
        str(args.max_iterations),
        "--cache-dir",
        str(cache),
        "--no-progress",
        "--out",
        str(out),
    ]
    if scheduler is not None:
        argv += ["--dask-scheduler", scheduler]
    else:
        argv += ["--workers", str(args.workers)]
    return argv


def child_env(sandbox: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.update(
        HOME=str(sandbox / "home"),
        TMPDIR=str(sandbox / "tmp"),
        PYTHONPATH=os.pathsep.join([str(REPO), *filter(None, [env.get("PYTHONPATH", "")])]),
    )
    for key in ("XDG_CACHE_HOME", "XDG_CONFIG_HOME", "XDG_DATA_HOME", "MPLCONFIGDIR", "TORCHINDUCTOR_CACHE_DIR"):
        env.pop(key, None)  # defaults under HOME, i.e. inside the sandbox, where a write is visible
    return env


def _sigint_default() -> None:
    """SIGINT back to its default action in the benchmark process (before exec)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(argv: list[str], sandbox: Path, log: Path) -> subprocess.Popen[bytes]:
    fh = log.open("ab")
    fh.write(f"$ {' '.join(argv)}\n".encode())
    fh.flush()
    proc = subprocess.Popen(
        argv,
        cwd=sandbox / "work",
        env=child_env(sandbox),
        stdout=fh,
        stderr=fh,
        start_new_session=True,
        preexec_fn=_sigint_default,  # a harness started with `&` passes SIGINT on ignored: Ctrl-C as in a terminal
    )
    fh.close()
    return proc


def run_to_end(argv: list[str], sandbox: Path, log: Path, timeout_s: float) -> tuple[int, str, int]:
    """Run a command to its end; (exit status, its log lines, process group)."""
    before = log.stat().st_size if log.exists() else 0
    proc = start(argv, sandbox, log)
    try:
        rc = proc.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        kill_group(proc.pid)
        rc = proc.wait()
    with log.open("rb") as fh:
        fh.seek(before)
        text = fh.read().decode(errors="replace")
    return rc, text, proc.pid


def kill_group(pgid: int) -> None:
    try:
        os.killpg(pgid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass


def snapshot(root: Path) -> dict[str, tuple[int, int]]:
    """relative path -> (size, mtime_ns) of every file and link under ``root`` (directories as size -1)."""
    out: dict[str, tuple[int, int]] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            try:
                st = p.lstat()
            except FileNotFoundError:
                continue
            is_dir = name in dirnames and not p.is_symlink()
            out[str(p.relative_to(root))] = (-1 if is_dir else st.st_size, 0 if is_dir else st.st_mtime_ns)
    return out


def changed(before: dict[str, tuple[int, int]], after: dict[str, tuple[int, int]], allowed: list[str]) -> list[str]:
    """Paths that appeared (+), vanished (-) or changed (~) outside the ``allowed`` folders (relative paths)."""

    def inside(p: str) -> bool:  # in an allowed folder, or one of the folders above it (created for it)
        return any(p == a or p.startswith(a + os.sep) or a.startswith(p + os.sep) for a in allowed)

    out = [f"+{p}" for p in sorted(set(after) - set(before)) if not inside(p)]
    out += [f"-{p}" for p in sorted(set(before) - set(after)) if not inside(p)]
    out += [f"~{p}" for p in sorted(set(before) & set(after)) if not inside(p) and before[p] != after[p]]
    return out


def processes_of(pgids: set[int], needle: str) -> list[str]:
    """Live processes in one of ``pgids`` or whose command line contains ``needle``, as 'pid cmd' lines."""
    import psutil

    me = os.getpid()
    found = []
    for p in psutil.process_iter(["pid", "cmdline", "status"]):
        try:
            if p.info["pid"] == me or p.info["status"] == psutil.STATUS_ZOMBIE:
                continue
            cmd = " ".join(p.info["cmdline"] or [])
            if os.getpgid(p.info["pid"]) in pgids or needle in cmd:
                found.append(f"{p.info['pid']} {cmd[:160]}")
        except (psutil.Error, ProcessLookupError, PermissionError):
            continue
    return found


def wait_gone(pgids: set[int], needle: str, grace_s: float) -> list[str]:
    """The processes of :func:`processes_of` still alive after ``grace_s`` seconds (polled)."""
    deadline = time.monotonic() + grace_s
    while True:
        left = processes_of(pgids, needle)
        if not left or time.monotonic() > deadline:
            return left
        time.sleep(0.2)


def saved_records(out: Path) -> int:
    """Distinct scenario indices in ``out/results.jsonl`` whose line parses."""
    path = out / "results.jsonl"
    if not path.is_file():
        return 0
    seen = set()
    for line in path.read_text(errors="replace").splitlines():
        try:
            seen.add(int(json.loads(line)["index"]))
        except (ValueError, KeyError, TypeError):
            continue
    return len(seen)


def run_state(out: Path) -> str:
    try:
        return str(json.loads((out / "run.json").read_text())["state"])
    except (OSError, ValueError, KeyError, TypeError):
        return "no run.json" if out.is_dir() else "no out dir"


def summary_view(out: Path) -> Any:
    from gcpgp_opt.benchmark.report import deterministic_view

    try:
        return deterministic_view(json.loads((out / "summary.json").read_text()))
    except (OSError, ValueError):
        return None


def read_bytes(path: Path) -> bytes | None:
    try:
        return path.read_bytes()
    except OSError:
        return None


# ------------------------------------------------------------------------------------------------ dask
class Cluster:
    """A ``distributed.LocalCluster`` on 127.0.0.1 (one thread per worker process, workers' TMPDIR given)."""

    def __init__(self, workers: int, scratch: Path, worker_tmp: Path) -> None:
        from distributed import Client, LocalCluster

        self.cluster = LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=None,
            local_directory=str(scratch),
            env={"TMPDIR": str(worker_tmp)},
        )
        self.client = Client(self.cluster)
        self.address = str(self.cluster.scheduler_address)

    def busy(self) -> dict[str, int]:
        """worker address -> number of tasks it is processing."""
        return {w: len(keys) for w, keys in self.client.processing().items() if keys}

    def wait_busy(self, proc: subprocess.Popen[bytes], timeout_s: float) -> bool:
        """Wait until a worker processes a task (True) or ``proc`` has ended (False)."""
        deadline = time.monotonic() + timeout_s
        while proc.poll() is None and time.monotonic() < deadline:
            if self.busy():
                return True
            time.sleep(0.02)
        return False

    def wait_idle(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while self.busy() and time.monotonic() < deadline:
            time.sleep(0.1)

    def victim(self) -> tuple[str, int, int]:
        """(address, pid, tasks processing) of the busiest worker (the first by address when none is busy)."""
        pids = dict(self.client.run(os.getpid))
        busy = self.busy()
        addr = max(sorted(pids), key=lambda w: busy.get(w, 0))
        return addr, int(pids[addr]), busy.get(addr, 0)

    def wait_workers(self, n: int, timeout_s: float = 60.0) -> bool:
        try:
            self.client.wait_for_workers(n, timeout=timeout_s)
            return True
        except Exception:
            return False

    def close(self) -> None:
        self.client.close()
        self.cluster.close()


# ------------------------------------------------------------------------------------------------ one run
def _kill(args: argparse.Namespace, row: Row, proc: subprocess.Popen[bytes], cluster: Cluster | None) -> None:
    """Kill the run ``row.delay_s`` after its start (worker-kill: after its first task reached a worker) by
    ``row.kind``, unless it finished before; records the exit status and when it was killed in ``row``."""
    t0 = time.monotonic()
    try:
        if row.kind == "worker-kill":
            assert cluster is not None
            busy = cluster.wait_busy(proc, args.timeout)  # the delay counts from the first task on a worker
            proc.wait(timeout=row.delay_s if busy else 0.0)
        else:
            proc.wait(timeout=row.delay_s)
        row.killed = False  # finished before the kill
        row.rc_at_kill = proc.returncode
        row.notes.append(f"finished before the kill (exit {proc.returncode})")
    except subprocess.TimeoutExpired:
        row.kill_at_s = time.monotonic() - t0
        if row.kind == "sigint":
            os.killpg(proc.pid, signal.SIGINT)
        elif row.kind in SIGNAL_OF:
            os.kill(proc.pid, SIGNAL_OF[row.kind])
        else:  # worker-kill: a worker running one of the run's tasks if there is one
            assert cluster is not None
            try:
                victim, pid, tasks = cluster.victim()
                os.kill(pid, signal.SIGKILL)
                row.notes.append(f"killed dask worker {victim} (pid {pid}), running {tasks} task(s)")
            except Exception as exc:  # a worker still restarting, say: recorded, the run goes on
                row.notes.append(f"no dask worker killed: {exc!r}")
        try:
            row.rc_at_kill = proc.wait(timeout=args.timeout)
        except subprocess.TimeoutExpired:
            row.notes.append(f"still running {args.timeout:.0f} s after the kill; killed its group")
            kill_group(proc.pid)
            row.rc_at_kill = proc.wait()


def _resume_to_end(
    args: argparse.Namespace, row: Row, argv: list[str], sandbox: Path, log: Path, pgids: set[int]
) -> int | None:
    """``--resume`` (a fresh start when nothing was saved yet) until the run exits 0 or ``args.max_resumes``
    attempts; the last exit status (the kill's when it finished)."""
    rc = row.rc_at_kill
    attempts = 0
    while rc != 0 and attempts < args.max_resumes:
        attempts += 1
        rc, text, pgid = run_to_end([*argv, "--resume"], sandbox, log, args.timeout)
        pgids.add(pgid)
        row.resumes += 1
        if rc == 2 and any(phrase in text for phrase in NOTHING_TO_RESUME):
            row.notes.append("--resume refused: nothing saved yet; started afresh")
            rc, text, pgid = run_to_end(argv, sandbox, log, args.timeout)
            pgids.add(pgid)
            row.fresh_starts += 1
        if rc != 0:
            last = [ln for ln in text.splitlines() if ln.strip()][-1:] or ["(no output)"]
            row.notes.append(f"attempt {attempts} exit {rc}: {last[0][:200]}")
    return rc


def _check_outputs(
    args: argparse.Namespace, row: Row, out: Path, rc: int | None, ref_csv: bytes, ref_summary: Any
) -> None:
    """Completion (every scenario saved once), ``scenarios.csv`` and ``summary.json`` against the reference."""
    lines = read_bytes(out / "results.jsonl") or b""
    row.completed = (
        rc == 0
        and run_state(out) == "complete"
        and saved_records(out) == args.num_scenarios == lines.count(b"\n")  # every scenario once, none twice
    )
    row.csv_identical = read_bytes(out / "scenarios.csv") == ref_csv
    view = summary_view(out)
    row.summary_identical = view is not None and view == ref_summary
    if not row.summary_identical and view is not None and isinstance(ref_summary, dict):
        keys = sorted(k for k in set(view) | set(ref_summary) if view.get(k) != ref_summary.get(k))
        row.notes.append(f"summary.json differs in {keys}")


def inject(
    args: argparse.Namespace,
    row: Row,
    root: Path,
    sandbox: Path,
    ref_csv: bytes,
    ref_summary: Any,
    cluster: Cluster | None,
) -> None:
    tag = f"run-{row.run:02d}"
    out = sandbox / "runs" / tag / "out"
    cache = sandbox / "runs" / tag / "cache" if row.cold_cache else sandbox / "cache"
    log = root / "logs" / f"{tag}.log"
    allowed = [str(out.relative_to(sandbox)), str(cache.relative_to(sandbox))]
    scheduler = cluster.address if cluster is not None else None
    argv = benchmark_argv(args, out, cache, scheduler)
    if cluster is not None:
        cluster.wait_idle(30.0)  # tasks of a previous (killed) run's client may still be finishing
    before = snapshot(sandbox)
    pgids: set[int] = set()

    proc = start(argv, sandbox, log)
    pgids.add(proc.pid)
    _kill(args, row, proc, cluster)
    if row.kind == "worker-kill" and cluster is not None and not cluster.wait_workers(args.workers):
        row.notes.append("the dask cluster did not get its workers back")
    left = wait_gone({proc.pid}, str(out), args.grace)
    if left:
        row.orphans += [f"after the kill: {p}" for p in left]
        kill_group(proc.pid)  # clean up, so that the next runs are not disturbed
        wait_gone({proc.pid}, str(out), 5.0)
    row.state_at_kill = run_state(out)
    row.saved_at_kill = saved_records(out)

    rc = _resume_to_end(args, row, argv, sandbox, log, pgids)
    _check_outputs(args, row, out, rc, ref_csv, ref_summary)
    left = wait_gone(pgids, str(out), args.grace)
    row.orphans += [f"at the end: {p}" for p in left]
    for g in pgids:
        kill_group(g)
    row.stray_files = changed(before, snapshot(sandbox), allowed)


# ------------------------------------------------------------------------------------------------ main
def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, required=True, help="number of killed-and-resumed runs (N)")
    ap.add_argument("--seed", type=int, required=True, help="seed of the kill kinds, delays and cold caches (S)")
    ap.add_argument("--workers", type=int, default=2, help="local worker processes, or Dask workers (default 2)")
    ap.add_argument("--dask", action="store_true", help="run on a LocalCluster on 127.0.0.1; adds worker-kill")
    ap.add_argument("--suite", default="synthetic-intersections")
    ap.add_argument("--suite-seed", type=int, default=0, help="the benchmark's --seed (default 0)")
    ap.add_argument("--num-scenarios", type=int, default=6)
    ap.add_argument("--planners", default="idm")
    ap.add_argument("--max-iterations", type=int, default=20)
    ap.add_argument("--cold-cache-share", type=float, default=0.25, help="share of runs with an empty cache")
    ap.add_argument("--max-resumes", type=int, default=3, help="--resume attempts per run (default 3)")
    ap.add_argument("--timeout", type=float, default=300.0, help="[s] limit of each benchmark command")
    ap.add_argument("--grace", type=float, default=5.0, help="[s] processes may take this long to exit")
    ap.add_argument("--json", default=None, metavar="PATH", help="also write the rows as JSON")
    ap.add_argument("--keep", action="store_true", help="keep the temporary folder (its path is printed)")
    args = ap.parse_args(argv)
    if args.runs < 1 or args.workers < 1:
        ap.error("--runs and --workers must be >= 1")
    return args


def fmt_table(rows: list[Row]) -> str:
    head = (
        "run",
        "kill",
        "delay s",
        "at s",
        "cache",
        "exit",
        "state at kill",
        "saved",
        "resumes",
        "csv",
        "summary",
        "stray",
        "orphans",
    )
    lines = []
    for r in rows:
        lines.append(
            (
                str(r.run),
                r.kind,
                f"{r.delay_s:.2f}",
                "-" if r.kill_at_s is None else f"{r.kill_at_s:.2f}",
                "cold" if r.cold_cache else "warm",
                "-" if r.rc_at_kill is None else str(r.rc_at_kill),
                r.state_at_kill if r.killed else "not killed",
                str(r.saved_at_kill),
                f"{r.resumes}" + (f" (+{r.fresh_starts} fresh)" if r.fresh_starts else ""),
                "identical" if r.csv_identical else ("DIFFERENT" if r.completed else "INCOMPLETE"),
                "identical" if r.summary_identical else "different",
                str(len(r.stray_files)),
                str(len(r.orphans)),
            )
        )
    widths = [max(len(h), *(len(x[i]) for x in lines)) for i, h in enumerate(head)]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    text = [fmt.format(*head), fmt.format(*("-" * w for w in widths))] + [fmt.format(*x) for x in lines]
    for r in rows:
        for n in r.notes:
            text.append(f"  run {r.run}: {n}")
        for s in r.stray_files:
            text.append(f"  run {r.run}: stray file {s}")
        for o in r.orphans:
            text.append(f"  run {r.run}: orphan {o}")
    return "\n".join(text)


def _report(args: argparse.Namespace, rows: list[Row], kinds: list[str], failed_setup: list[str]) -> None:
    """The benchmark command, the table, the setup failures and the last line (and ``--json``)."""
    print()
    print(
        f"benchmark: --suite {args.suite} --num-scenarios {args.num_scenarios} --seed {args.suite_seed} "
        f"--planners {args.planners} --max-iterations {args.max_iterations} "
        + (f"--dask-scheduler (LocalCluster, {args.workers} workers)" if args.dask else f"--workers {args.workers}")
    )
    print(fmt_table(rows))
    ident = sum(r.csv_identical for r in rows)
    by_kind = ", ".join(f"{k} {sum(r.kind == k and r.killed for r in rows)}" for k in kinds)
    line = (
        f"{len(rows)} runs: {ident} identical, {sum(r.completed for r in rows)} completed, "
        f"{sum(r.killed for r in rows)} killed ({by_kind}), "
        f"{sum(r.resumes for r in rows)} resumes, {sum(r.fresh_starts for r in rows)} fresh starts, "
        f"{sum(len(r.stray_files) > 0 for r in rows)} with stray files, "
        f"{sum(len(r.orphans) > 0 for r in rows)} with orphans, "
        f"{sum(not r.summary_identical for r in rows)} with a different summary.json"
    )
    for f in failed_setup:
        print(f"setup: {f}")
    print(line)
    if args.json:
        Path(args.json).write_text(
            json.dumps(
                {"args": vars(args), "rows": [asdict(r) for r in rows], "setup_failures": failed_setup, "result": line},
                indent=1,
            )
            + "\n"
        )


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    rng = np.random.default_rng(args.seed)
    kinds = list(KINDS) + (["worker-kill"] if args.dask else [])
    plan = [
        (str(rng.choice(kinds)), float(rng.random()), bool(rng.random() < args.cold_cache_share))
        for _ in range(args.runs)
    ]
    root = Path(tempfile.mkdtemp(prefix="gcpgp-fault-"))
    sandbox = root / "sandbox"
    for d in ("work", "home", "tmp", "dask-tmp", "runs"):
        (sandbox / d).mkdir(parents=True)
    (root / "logs").mkdir()
    cluster = None
    try:
        if args.dask:
            cluster = Cluster(args.workers, root / "dask-scratch", sandbox / "dask-tmp")
            print(f"dask: LocalCluster {cluster.address}, {args.workers} worker processes", flush=True)
        scheduler = cluster.address if cluster is not None else None
        failed_setup: list[str] = []
        durations = []
        ref_out = sandbox / "reference" / "out"
        for name in ("reference", "warm"):
            out = sandbox / name / "out"
            before = snapshot(sandbox)
            t0 = time.monotonic()
            rc, text, pgid = run_to_end(
                benchmark_argv(args, out, sandbox / "cache", scheduler),
                sandbox,
                root / "logs" / f"{name}.log",
                args.timeout,
            )
            durations.append(time.monotonic() - t0)
            stray = changed(before, snapshot(sandbox), [str(out.relative_to(sandbox)), "cache"])
            left = wait_gone({pgid}, str(out), args.grace)
            print(
                f"{name} run: exit {rc}, {durations[-1]:.1f} s, {len(stray)} stray file(s), {len(left)} orphan(s)",
                flush=True,
            )
            for s in stray:
                print(f"  {name}: stray file {s}")
            if rc != 0:
                print(text[-2000:])
                failed_setup.append(f"{name} run failed")
            if stray or left:
                failed_setup.append(f"{name} run: stray files / orphans")
        ref_csv = read_bytes(ref_out / "scenarios.csv")
        if ref_csv is None:
            print("no reference scenarios.csv; giving up")
            return 1
        if read_bytes(sandbox / "warm" / "out" / "scenarios.csv") != ref_csv:
            failed_setup.append("the warm-cache run's scenarios.csv differs from the reference's")
        ref_summary = summary_view(ref_out)
        span = durations[1]
        try:  # worker-kill: the delay counts from the first task on a worker; the warm run's simulation time
            busy_span = float(json.loads((sandbox / "warm" / "out" / "timings.json").read_text())["wall_time_s"])
        except (OSError, ValueError, KeyError, TypeError):
            busy_span = span
        print(
            f"kill delays: u * {span:.2f} s (the warm run's duration; worker-kill: u * {busy_span:.2f} s, its "
            f"simulation time, after the first task reached a worker), u ~ U[0, 1) from default_rng({args.seed})",
            flush=True,
        )
        rows = []
        for i, (kind, u, cold) in enumerate(plan):
            row = Row(run=i, kind=kind, delay_s=u * (busy_span if kind == "worker-kill" else span), cold_cache=cold)
            inject(args, row, root, sandbox, ref_csv, ref_summary, cluster)
            rows.append(row)
            print(
                f"run {i}: {kind} after {row.delay_s:.2f} s -> "
                f"{'ok' if row.ok else 'FAILED'} ({row.saved_at_kill} saved at kill, {row.resumes} resume(s))",
                flush=True,
            )
    finally:
        if cluster is not None:
            cluster.close()
        if not args.keep:
            shutil.rmtree(root, ignore_errors=True)
        else:
            print(f"kept {root}")
    _report(args, rows, kinds, failed_setup)
    return 0 if all(r.ok for r in rows) and not failed_setup else 1


if __name__ == "__main__":
    raise SystemExit(main())
