"""``animrecon batch``: one chain of stages over many project folders, on Dask distributed.

Each folder is one task: its stages run one after the other, each as its own ``animrecon``
process (``-p FOLDER STAGE``), so a crash or an out-of-memory kill in one folder cannot take a
worker's other tasks down. The stage keys skip what is done, so a batch run again (after a
failure, an edit, or a ``kill -9``) does only what is left; every artifact is written
atomically, so nothing half-written is ever there to be mistaken for a result. A folder's
output goes to its ``reports/batch.log``.

Where the tasks run: a ``LocalCluster`` sized to the machine (workers x threads = cores, each
stage told its thread count through OMP_NUM_THREADS), a running Dask scheduler
(``--scheduler tcp://HOST:PORT``), or a SLURM / PBS / SGE cluster started by dask-jobqueue
(``--cluster``; ``--dry-run`` prints its job script). See docs/batch.md.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from animrecon.errors import AnimreconError

KILLED = 128  # return codes above this (or negative): the process was killed by a signal


@dataclass
class Settings:
    """How and where a batch runs."""

    workers: int = 0  # 0: cores // threads
    threads: int = 1
    scheduler: str = ""
    cluster: str = ""  # slurm, pbs, sge
    cores: int = 1
    memory: str = "4GB"
    walltime: str = "01:00:00"
    queue: str = ""
    retries: int = 0
    dry_run: bool = False
    options: list[str] = field(default_factory=list)  # global options passed on to each stage (--force, --set ...)


def folders_of(patterns: list[str]) -> list[Path]:
    """The project folders the patterns (globs, or folders) name, in natural order; an error
    for a pattern that names none."""
    import glob

    from animrecon.io.keypoints2d import natural_key

    found: dict[Path, None] = {}
    for pattern in patterns:
        hits = [Path(p) for p in sorted(glob.glob(pattern))] if glob.has_magic(pattern) else [Path(pattern)]
        hits = [p for p in hits if p.is_dir()]
        if not hits:
            raise AnimreconError(f"{pattern}: no project folder matches")
        found.update((p.resolve(), None) for p in hits)
    return sorted(found, key=lambda p: natural_key(str(p)))


def commands_of(stages: str | None, make: str | None) -> list[list[str]]:
    """The command lines a task runs: one per stage (animrecon's own command names), or the
    folder's Makefile target."""
    from animrecon.cli import app

    if bool(stages) == bool(make):
        raise AnimreconError("give --stages a,b,c or --make TARGET (one of them)")
    if make:
        return [["make", make]]
    known = [c.name or c.callback.__name__.replace("_", "-") for c in app.registered_commands]
    chain = [s.strip() for s in stages.split(",") if s.strip()]  # a stage may carry its options: "fit --points cloud.ply"
    unknown = [s for s in chain if s.split()[0] not in known or s.split()[0] in ("batch", "report", "init")]
    if unknown or not chain:
        raise AnimreconError(f"--stages: {', '.join(unknown) or 'none given'} is not a stage; known: "
                             f"{', '.join(k for k in known if k not in ('batch', 'report', 'init'))}")
    return [s.split() for s in chain]


def _first_error(text: str) -> str:
    lines = [ln.strip() for ln in text.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("error:") or "Error" in ln.split(":")[0]]
    return (errors or lines[-1:] or ["(no output)"])[0][:300]


def run_folder(folder: str, commands: list[list[str]], options: list[str], threads: int) -> dict:
    """Run ``commands`` in ``folder`` one after the other (a Dask task). Returns per command its
    status (done, skipped: up to date, failed, not run) and seconds; raises RuntimeError when a
    command was killed (out of memory, a signal), so that Dask retries the task."""
    env = dict(os.environ, **{k: str(threads) for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")})
    env.pop("COLUMNS", None)
    log_path = Path(folder) / "reports" / "batch.log"
    log_path.parent.mkdir(parents=True, exist_ok=True)
    results, failed = [], False
    for cmd in commands:
        name = " ".join(cmd)
        if failed:
            results.append({"stage": name, "status": "not run", "seconds": 0.0, "error": ""})
            continue
        argv = ["make", "-C", folder, *cmd[1:]] if cmd[0] == "make" else [sys.executable, "-m", "animrecon", "-p", folder,
                                                                          *options, *cmd]
        start = time.time()
        proc = subprocess.run(argv, capture_output=True, text=True, env=env, stdin=subprocess.DEVNULL)
        seconds = time.time() - start
        text = proc.stdout + proc.stderr
        with open(log_path, "a") as log:
            log.write(f"\n== {time.strftime('%Y-%m-%d %H:%M:%S')} {' '.join(argv)} (exit {proc.returncode}, "
                      f"{seconds:.1f} s)\n{text}")
        if proc.returncode < 0 or proc.returncode > KILLED:
            raise RuntimeError(f"{folder}: {name} was killed (exit {proc.returncode}): out of memory?")
        failed = proc.returncode != 0
        status = "failed" if failed else ("skipped" if "up to date" in text and "wrote" not in text else "done")
        results.append({"stage": name, "status": status, "seconds": round(seconds, 3),
                        "error": _first_error(text) if failed else ""})
    return {"folder": folder, "stages": results}


def client_for(s: Settings):
    """(a Dask Client, a function that closes what was started) for the settings."""
    from distributed import Client, LocalCluster

    if s.scheduler:
        try:
            client = Client(s.scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise AnimreconError(f"--scheduler {s.scheduler}: cannot connect ({exc})") from None
        return client, client.close
    if s.cluster:
        cluster = jobqueue_cluster(s)
        cluster.scale(jobs=max(1, s.workers or 1))
    else:
        cores = os.cpu_count() or 1
        workers = s.workers or max(1, cores // s.threads)
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None,
                               silence_logs=40)
    client = Client(cluster)

    def close():
        client.close()
        cluster.close()

    return client, close


def jobqueue_cluster(s: Settings):
    """The dask-jobqueue cluster of ``--cluster`` (not yet scaled: no job submitted)."""
    try:
        import dask_jobqueue
    except ImportError:
        raise AnimreconError("--cluster needs dask-jobqueue: pip install dask-jobqueue") from None
    kinds = {"slurm": "SLURMCluster", "pbs": "PBSCluster", "sge": "SGECluster"}
    if s.cluster not in kinds:
        raise AnimreconError(f"--cluster {s.cluster}: expected one of {', '.join(kinds)}")
    if s.cores < s.threads:
        raise AnimreconError(f"--cores {s.cores}: a job needs at least --threads ({s.threads}) cores")
    extra = {"queue": s.queue} if s.queue else {}
    if s.cluster == "slurm":  # book every core; the worker runs cores // threads tasks at once
        extra["job_cpu"] = s.cores
    elif s.cluster == "pbs":
        extra["resource_spec"] = f"select=1:ncpus={s.cores}:mem={s.memory}"
    env = [f"export OMP_NUM_THREADS={s.threads}"]
    return getattr(dask_jobqueue, kinds[s.cluster])(cores=s.cores // s.threads, processes=1, memory=s.memory,
                                                    walltime=s.walltime, job_script_prologue=env, **extra)


def summary(results: list[dict]) -> tuple[list[str], list[list[str]], int]:
    """(columns, rows, failed folders) of the folder x stage table."""
    stages = list(dict.fromkeys(r["stage"] for res in results for r in res["stages"]))
    rows, failed = [], 0
    for res in results:
        by = {r["stage"]: r for r in res["stages"]}
        cells = []
        for st in stages:
            r = by.get(st)
            cells.append("-" if r is None else r["status"] + (f": {r['error']}" if r["error"] else ""))
        failed += any(r["status"] in ("failed", "lost") for r in res["stages"])
        rows.append([res["folder"], *cells])
    return ["folder", *stages], rows, failed


def run(patterns: list[str], stages: str | None, make: str | None, s: Settings, out: Path = Path("batch.json"),
        report: Path | None = Path("report.html")) -> int:
    """Run the chain over the folders; write ``out`` (and the HTML ``report``); return the
    number of folders where something failed."""
    from rich.table import Table

    from animrecon.console import note, out as stdout, progress
    from animrecon.io.artifact import atomic_path

    commands = commands_of(stages, make)
    if s.threads < 1 or s.workers < 0 or s.retries < 0:
        raise AnimreconError("--threads must be at least 1, --workers and --retries at least 0")
    if s.dry_run:
        if not s.cluster:
            raise AnimreconError("--dry-run prints a cluster's job script: give --cluster slurm, pbs or sge")
        cluster = jobqueue_cluster(s)
        stdout.print(cluster.job_script(), markup=False, highlight=False)
        cluster.close()
        return 0
    folders = folders_of(patterns)
    started = time.time()
    client, close = client_for(s)
    note(f"batch: {len(folders)} folders x {len(commands)} stages on {client.scheduler_info().get('address', 'dask')}, "
         f"{len(client.scheduler_info().get('workers', {}))} workers")
    results: dict[str, dict] = {}
    try:
        from distributed import as_completed

        futures = {client.submit(run_folder, str(f), commands, s.options, s.threads, key=f"animrecon-{i}-{f.name}",
                                 retries=s.retries, pure=False): str(f) for i, f in enumerate(folders)}
        with progress() as bar:
            task = bar.add_task("batch", total=len(futures))
            for fut in as_completed(futures):
                try:
                    results[futures[fut]] = fut.result()
                except Exception as exc:  # the task itself failed (killed, a lost worker) after its retries
                    results[futures[fut]] = {"folder": futures[fut], "stages": [{"stage": " ".join(c), "status": "lost",
                                                                                "seconds": 0.0, "error": str(exc)[:300]}
                                                                               for c in commands[:1]]}
                bar.advance(task)
    finally:
        close()
    ordered = [results[str(f)] for f in folders]
    columns, rows, failed = summary(ordered)
    table = Table(title=f"animrecon batch: {len(folders) - failed} of {len(folders)} folders complete")
    for c in columns:
        table.add_column(c, overflow="fold")
    for row in rows:
        table.add_row(*row)
    stdout.print(table)
    record = {"stages": [" ".join(c) for c in commands], "settings": vars(s) | {"options": s.options},
              "seconds": round(time.time() - started, 2), "failed": failed, "results": ordered}
    with atomic_path(out, defer=False) as tmp:
        tmp.write_text(json.dumps(record, indent=1) + "\n")
    if report is not None:
        from animrecon.reports.html import write_report

        write_report([Path(r["folder"]) for r in ordered], report, batch=record)
    note(f"[green]wrote[/] {out}" + (f", {report}" if report is not None else ""))
    return failed
