"""Issue #18 cases 4 and 5 that need a signal or a second process; run from the scratch folder (run_all.sh)."""
import hashlib, os, signal, subprocess, sys, time
from pathlib import Path

ENV = {**os.environ, "PYTHONPATH": os.environ["R"]}
V = os.environ.get("V", "/work/main/.venv")
G = ["nice", "-n", "19", f"{V}/bin/gcpgp-opt"]


def bench(out, *extra, num=6, planners="pdm-closed", iters=30):
    return [*G, "benchmark", "--planners", planners, "--num-scenarios", str(num), "--max-iterations", str(iters),
            "--no-progress", "--out", str(out), *extra]


def show(name, cmd, rc, err):
    lines = [ln for ln in err.splitlines() if ln.strip()]
    print(f"=== {name}\n$ {' '.join(cmd[3:])}\nrc={rc}\nstderr ({len(lines)} line(s)):")
    print("\n".join(lines))


def run(name, cmd):
    p = subprocess.run(cmd, capture_output=True, text=True, env=ENV)
    show(name, cmd, p.returncode, p.stderr)
    return p


def start(cmd):
    return subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, env=ENV,
                            start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))


def wait_saved(proc, results, n=1):
    while proc.poll() is None:
        if results.exists() and results.read_text().count("\n") >= n:
            return
        time.sleep(0.05)
    raise SystemExit(f"finished early: {proc.communicate()}")


def group(pgid):
    out = subprocess.run(["ps", "-eo", "pid=,pgid=,stat=,rss=,args="], capture_output=True, text=True).stdout
    rows = [ln.split(None, 4) for ln in out.splitlines()]
    return [r for r in rows if len(r) >= 4 and r[1] == str(pgid) and not r[2].startswith("Z")]


def csv(p):
    return hashlib.sha256(Path(p, "scenarios.csv").read_bytes()).hexdigest()[:12]


which = sys.argv[1:] or ["4", "5"]
if "4" in which:
    Path("r.txt").write_text("precious\n")
    run("4-file", bench("r.txt", num=1, planners="idm", iters=10))
    print("r.txt:", Path("r.txt").read_text().strip())
    run("4-empty", bench("", num=1, planners="idm", iters=10))
    Path("ro").mkdir(exist_ok=True); os.chmod("ro", 0o555)
    # root is not held to file permissions: drop CAP_DAC_OVERRIDE / CAP_DAC_READ_SEARCH for the command
    held = ["setpriv", "--inh-caps=-all", "--bounding-set=-dac_override,-dac_read_search"]
    for out in ("ro/out", "ro"):
        cmd = [*G[:3], *held, G[3], *bench(out, num=1, planners="idm", iters=10)[4:]]
        run(f"4-readonly {out}", cmd)
    print("ro/ entries:", sorted(os.listdir("ro")))
    Path("mine").mkdir(exist_ok=True); Path("mine/paper.tex").write_text("x")
    run("4-foreign", bench("mine", num=1, planners="idm", iters=10))
    # reference run, uninterrupted
    ref = run("4-reference", bench("ref"))
    # Ctrl-C mid-run
    cmd = bench("o4c"); p = start(cmd); wait_saved(p, Path("o4c/results.jsonl"))
    p.send_signal(signal.SIGINT); _, err = p.communicate(); show("4-ctrl-c", cmd, p.returncode, err)
    run("4-ctrl-c again without --resume", bench("o4c"))
    run("4-ctrl-c --resume", bench("o4c", "--resume"))
    print("scenarios.csv equal to the uninterrupted run:", csv("o4c") == csv("ref"))
    # crash mid-run (SIGKILL of a serial run)
    cmd = bench("o4k"); p = start(cmd); wait_saved(p, Path("o4k/results.jsonl"), 2)
    p.kill(); p.communicate(); print(f"=== 4-crash\n$ {' '.join(cmd[3:])}  # SIGKILL after 2 saved\nrc={p.returncode}")
    print("saved lines:", Path("o4k/results.jsonl").read_text().count("\n"))
    run("4-crash --resume", bench("o4k", "--resume"))
    print("scenarios.csv equal to the uninterrupted run:", csv("o4k") == csv("ref"))
if "5" in which:
    t0 = time.monotonic()
    run("5-unreachable", bench("o5u", "--dask-scheduler", "tcp://127.0.0.1:9", num=1, planners="idm", iters=10))
    print(f"after {time.monotonic() - t0:.1f} s")
    # SIGKILL of a --workers 2 parent
    cmd = bench("o5k", "--workers", "2", num=8, iters=40); p = start(cmd); wait_saved(p, Path("o5k/results.jsonl"))
    before = group(p.pid); p.kill(); p.wait()
    deadline = time.monotonic() + 20
    while group(p.pid) and time.monotonic() < deadline:
        time.sleep(0.2)
    print(f"=== 5-sigkill-pool\n$ {' '.join(cmd[3:])}  # SIGKILL of the parent after 1 saved")
    print(f"processes in its group before: {len(before)} (rss kB {[r[3] for r in before]}), "
          f"{time.monotonic() - deadline + 20:.1f} s after: {len(group(p.pid))}")
    run("5-sigkill-pool --resume", bench("o5k", "--workers", "2", "--resume", num=8, iters=40))
    # lone Dask worker dies
    dask = f"{V}/bin/dask"
    sched = subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port", "8799", "--no-dashboard"],
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=ENV, start_new_session=True)
    time.sleep(4)
    worker = subprocess.Popen(["nice", "-n", "19", dask, "worker", "tcp://127.0.0.1:8799", "--nthreads", "1",
                               "--no-nanny", "--no-dashboard"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              env=ENV, start_new_session=True)
    try:
        time.sleep(6)
        cmd = bench("o5d", "--dask-scheduler", "tcp://127.0.0.1:8799", "--dask-worker-timeout", "5", num=4, iters=40)
        p = start(cmd); wait_saved(p, Path("o5d/results.jsonl"))
        worker.kill(); worker.wait(); t0 = time.monotonic()
        _, err = p.communicate(timeout=120)
        show("5-dask-lone-worker-killed", cmd, p.returncode, err)
        print(f"ended {time.monotonic() - t0:.1f} s after the worker was killed")
    finally:
        for q in (worker, sched):
            if q.poll() is None:
                q.kill(); q.wait()
