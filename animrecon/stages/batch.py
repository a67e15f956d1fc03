"""``animrecon batch``: one chain of stages over many project folders, on Dask distributed.

Each folder is one task: its stages run one after the other in an ``animrecon`` process of
their own (one start, one import of torch, for the chain), so a crash or an out-of-memory kill
in one folder cannot take a worker's other tasks down. The stage keys skip what is done, so a batch run again (after a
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
from pathlib import Path

from animrecon.cluster import Settings, client_for, jobqueue_cluster
from animrecon.errors import AnimreconError

KILLED = 128  # return codes above this (or negative): the process was killed by a signal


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


def commands_of(stages: str | None, make: str | None, known: list[str]) -> list[list[str]]:
    """The command lines a task runs: one per stage (of animrecon's commands ``known``), or the
    folder's Makefile target."""
    if bool(stages) == bool(make):
        raise AnimreconError("give --stages a,b,c or --make TARGET (one of them)")
    if make:
        return [["make", make]]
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


MARK = "\x1eanimrecon-batch "  # ends each stage's output in a chain process (cli.chain): MARK + JSON (exit, seconds)


def _stage_outputs(text: str) -> list[tuple[str, dict]]:
    """(output, {"exit", "seconds"}) of each stage a chain process ran, from its output."""
    out, rest = [], text
    while MARK in rest:
        head, rest = rest.split(MARK, 1)
        line, _, rest = rest.partition("\n")
        out.append((head, json.loads(line)))
    return out


def run_folder(folder: str, commands: list[list[str]], options: list[str], threads: int) -> dict:
    """Run ``commands`` in ``folder`` one after the other (a Dask task): animrecon's stages in
    one process of their own (:func:`animrecon.cli.chain`), a Makefile target with make. Returns per command
    its status (done, skipped: up to date, failed, not run) and seconds; raises RuntimeError
    when the process was killed (out of memory, a signal), so that Dask retries the task."""
    env = dict(os.environ, PYTHONUNBUFFERED="1",
               **{k: str(threads) for k in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")})
    env.pop("COLUMNS", None)
    log_path = Path(folder) / "reports" / "batch.log"
    log_path.parent.mkdir(parents=True, exist_ok=True)
    make = commands[0][0] == "make"
    argv = (["make", "-C", folder, *commands[0][1:]] if make else
            [sys.executable, "-m", "animrecon", "--batch-chain", json.dumps([folder, options, commands])])
    start = time.time()
    proc = subprocess.run(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env, stdin=subprocess.DEVNULL)
    parts = [(proc.stdout, {"exit": proc.returncode, "seconds": round(time.time() - start, 3)})] if make else \
        _stage_outputs(proc.stdout)
    with open(log_path, "a") as log:
        for cmd, (text, info) in zip(commands, parts):
            log.write(f"\n== {time.strftime('%Y-%m-%d %H:%M:%S')} animrecon -p {folder} {' '.join(options + cmd)} "
                      f"(exit {info['exit']}, {info['seconds']:.1f} s)\n{text}")
        if len(parts) < len(commands) and proc.returncode:
            log.write(f"\n== the chain process ended with exit {proc.returncode}\n{proc.stdout[-2000:]}")
    if proc.returncode < 0 or proc.returncode > KILLED:
        raise RuntimeError(f"{folder}: the stages' process was killed (exit {proc.returncode}): out of memory?")
    results = []
    for i, cmd in enumerate(commands):
        if i >= len(parts):
            results.append({"stage": " ".join(cmd), "status": "not run", "seconds": 0.0, "error": ""})
            continue
        text, info = parts[i]
        failed = info["exit"] != 0
        status = "failed" if failed else ("skipped" if "up to date" in text and "wrote" not in text else "done")
        results.append({"stage": " ".join(cmd), "status": status, "seconds": info["seconds"],
                        "error": _first_error(text) if failed else ""})
    return {"folder": folder, "stages": results, "seconds": round(time.time() - start, 3), "started": start}


def summary(results: list[dict]) -> tuple[list[str], list[list[str]], int]:
    """(columns, rows, failed folders) of the folder x stage table."""
    stages = list(dict.fromkeys(r["stage"] for res in results for r in res["stages"]))
    rows, failed = [], 0
    for res in results:
        by = {r["stage"]: r for r in res["stages"]}
        cells = []
        for st in stages:
            r = by.get(st)
            cells.append("-" if r is None else r["status"] + (f" ({r['parts']} parts)" if r.get("parts") else "")
                         + (f": {r['error']}" if r["error"] else ""))
        failed += any(r["status"] in ("failed", "lost") for r in res["stages"])
        rows.append([res["folder"], *cells])
    return ["folder", *stages], rows, failed


def _lost(commands: list[list[str]], exc: Exception) -> list[dict]:
    return [{"stage": " ".join(c), "status": "lost", "seconds": 0.0, "error": str(exc)[:300]} for c in commands[:1]]


def _drive(client, folders: list[Path], commands: list[list[str]], s: Settings, results: dict, on_folder) -> None:
    """Run every folder's steps (:func:`batch_chunks.steps`) on the client, each step's tasks
    side by side and the next submitted when they are done; fills ``results`` (folder -> its
    outcome) and calls ``on_folder()`` as each folder ends."""
    from itertools import count

    from distributed import as_completed

    from animrecon.stages.batch_chunks import steps

    plans = {str(f): steps(f, commands, s.chunk_frames, s.chunk_overlap) for f in folders}
    tasks: dict[str, list] = {}  # folder -> the current step's [commands, result or None]
    started: dict[str, float] = {}
    pending, serial = as_completed(), count()

    def advance(folder: str, sent) -> None:
        try:
            step = plans[folder].send(sent)
        except StopIteration as stop:
            t0 = started.get(folder, time.time())
            results[folder] = {"folder": folder, "stages": stop.value, "started": t0, "seconds": round(time.time() - t0, 3)}
            on_folder()
            return
        tasks[folder] = [[chain, None] for chain in step]
        for k, chain in enumerate(step):
            fut = client.submit(run_folder, folder, chain, s.options, s.threads, retries=s.retries, pure=False,
                                key=f"animrecon-{next(serial)}-{Path(folder).name}")
            fut.animrecon = (folder, k)
            pending.add(fut)

    for f in folders:
        advance(str(f), None)
    for fut in pending:
        folder, k = fut.animrecon
        try:
            res = fut.result()
            started.setdefault(folder, res["started"])
        except Exception as exc:  # the task itself failed (killed, a lost worker) after its retries
            res = {"stages": _lost(tasks[folder][k][0], exc)}
        tasks[folder][k][1] = res
        if all(r is not None for _, r in tasks[folder]):
            advance(folder, [r["stages"] for _, r in tasks[folder]])


def run(patterns: list[str], stages: str | None, make: str | None, s: Settings, known: list[str],
        out: Path = Path("batch.json"), report: Path | None = Path("report.html")) -> int:
    """Run the chain over the folders; write ``out`` (and the HTML ``report``); return the
    number of folders where something failed."""
    from rich.table import Table

    from animrecon.console import note, out as stdout, progress
    from animrecon.io.artifact import atomic_path

    commands = commands_of(stages, make, known)
    if s.threads < 1 or s.workers < 0 or s.retries < 0 or s.chunk_frames < 0 or s.chunk_overlap < 0:
        raise AnimreconError("--threads must be at least 1; --workers, --retries, --chunk-frames and --chunk-overlap "
                             "at least 0")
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
        with progress() as bar:
            task = bar.add_task("batch", total=len(folders))
            _drive(client, folders, commands, s, results, lambda: bar.advance(task))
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
